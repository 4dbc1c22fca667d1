"""Flash, SRAM and stack of one task of a streamed pool on Cortex-M4F (docs/embedded.md,
"Footprint").

    python cpp/embedded/footprint.py [--pool P ...] [--opt Os O2] [--dir build/footprint]

For each pool it writes the streamed header (star export --pool P --header star_stream.h
--blob pool.bin) and one task in one function, star_task (select the network of a target,
load it through an external read callback into a static buffer, run the int16
inference), and compiles it with arm-none-eabi-gcc for Cortex-M4F (-mcpu=cortex-m4 -mthumb
-mfpu=fpv4-sp-d16 -mfloat-abi=hard -std=c99 -ffunction-sections -fdata-sections
-fstack-usage -fcallgraph-info=su), at each optimisation level, with the dual-MAC (SMLALD)
inner loop the M4 gets by default and with the plain C loop (-DSTAR_NO_DSP). From the
object file (nothing is linked):

    code     the .text* sections (arm-none-eabi-size -A): star_task and what the compiler
             kept out of line
    tables   the .rodata* sections: sector boundaries, tanh, inner actors, CRC table, the
             blob's magic
    buffer   the .bss* sections: the network buffer (STAR_NET_BUF_SIZE bytes)
    stack    star_task's frame plus its deepest chain of out-of-line callees (-fstack-usage
             sizes on the -fcallgraph-info graph); the read callback and newlib's memcmp,
             not in the object, are not counted. star_task's own frame is printed beside it.

Prints a markdown table; the object files, .su and .ci files stay in DIR.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

POOLS = ["drv90l-8KiB-fp32-ppo-P512", "panda-32KiB-fp32-ppo-P128"]
M4 = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
TASK_C = """\
/* One task of a streamed pool (cpp/embedded/footprint.py): select, load, int16 inference. */
#include "star_stream.h"

/* The external flash (not in this object): 0 on success, as star_read_fn. */
int star_read_flash(void *ctx, uint32_t offset, void *dst, uint32_t size);

static int16_t star_buf[(STAR_NET_BUF_SIZE + 1u) / 2u];

int star_task(double x, double y, double z, const int16_t *obs, int16_t *act) {
    star_loaded_t net;
    const int s = star_load_net(star_select_network(x, y, z), star_read_flash, 0, star_buf,
                                (uint32_t)sizeof star_buf, &net);
    if (s == 0) star_infer_q_loaded(&net, obs, act);
    return s;
}
"""


def sections(obj: Path) -> dict[str, int]:
    """Section name -> size of an object file (arm-none-eabi-size -A)."""
    out = subprocess.run(
        ["arm-none-eabi-size", "-A", str(obj)], check=True, capture_output=True, text=True
    ).stdout
    secs = {}
    for line in out.splitlines():
        f = line.split()
        if len(f) == 3 and f[0].startswith(".") and f[1].isdigit():
            secs[f[0]] = int(f[1])
    return secs


def stack(ci: Path, root: str = "star_task") -> tuple[int, int]:
    """(worst-case stack of root and its out-of-line callees, root's own frame) from a
    -fcallgraph-info=su file. Nodes without a size (outside the object) count 0."""
    size: dict[str, int] = {}
    edges: dict[str, set[str]] = {}
    for line in ci.read_text().splitlines():
        m = re.match(r'node: \{ title: "([^"]+)" label: "[^"]*\\n(\d+) bytes', line)
        if m:
            size[m.group(1)] = int(m.group(2))
        m = re.match(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', line)
        if m:
            edges.setdefault(m.group(1), set()).add(m.group(2))

    def worst(n: str, seen: frozenset[str]) -> int:
        if n in seen:
            raise SystemExit(f"{ci}: recursion through {n}: no stack bound")
        below = [worst(c, seen | {n}) for c in edges.get(n, ())]
        return size.get(n, 0) + max(below, default=0)

    return worst(root, frozenset()), size[root]


def measure(header_dir: Path, opt: str, dsp: bool) -> dict[str, int]:
    tag = f"task-{opt}-{'dsp' if dsp else 'plain'}"
    obj = header_dir / f"{tag}.o"
    cmd = ["arm-none-eabi-gcc", *M4, "-std=c99", f"-{opt}", "-ffunction-sections"]
    cmd += ["-fdata-sections", "-fstack-usage", "-fcallgraph-info=su", f"-I{header_dir}"]
    cmd += [] if dsp else ["-DSTAR_NO_DSP"]
    subprocess.run([*cmd, "-c", str(header_dir / "task.c"), "-o", str(obj)], check=True)
    dis = subprocess.run(
        ["arm-none-eabi-objdump", "-d", str(obj)], check=True, capture_output=True, text=True
    ).stdout
    if dsp != ("smlald" in dis):
        raise SystemExit(f"{obj}: SMLALD {'missing' if dsp else 'present'}")
    secs = sections(obj)
    worst, own = stack(obj.with_suffix(".ci"))
    pick = lambda p: sum(v for k, v in secs.items() if k.startswith(p))  # noqa: E731
    return {
        "code": pick(".text"),
        "tables": pick(".rodata"),
        "buffer": pick(".bss"),
        "stack": worst,
        "frame": own,
    }


def _same(r: list[dict[str, int]], key: str) -> str:
    """One number where every optimisation level gives the same, else them all."""
    vals = sorted({m[key] for m in r})
    return " / ".join(f"{v:,}" for v in vals)


def _define(header: Path, name: str) -> str:
    m = re.search(rf"^#define {name} (\S+)", header.read_text(), re.M)
    return m.group(1) if m else "?"


def _main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pool", nargs="+", default=POOLS)
    ap.add_argument("--opt", nargs="+", default=["Os", "O2"])
    ap.add_argument("--dir", type=Path, default=Path("build/footprint"))
    a = ap.parse_args(argv)
    from star.cli import main

    ver = subprocess.run(
        ["arm-none-eabi-gcc", "-dumpversion"], check=True, capture_output=True, text=True
    ).stdout.strip()
    opts = " / ".join(f"-{o}" for o in a.opt)
    print(f"arm-none-eabi-gcc {ver}, {' '.join(M4)}; bytes of the object file")
    print(
        f"| pool (streamed) | inner loop | code {opts} | tables in flash | SRAM buffer "
        f"| stack of a task {opts} (star_task's own frame) |"
    )
    print("|---|---|---|---|---|---|")
    for pool in a.pool:
        d = a.dir / pool
        d.mkdir(parents=True, exist_ok=True)
        header = d / "star_stream.h"
        argv_e = ["export", "--pool", pool, "--header", str(header), "--blob", str(d / "pool.bin")]
        if main(argv_e) != 0:
            raise SystemExit(f"star export --pool {pool} failed")
        (d / "task.c").write_text(TASK_C)
        k, p = _define(header, "STAR_MAX_WIDTH"), _define(header, "STAR_NUM_PARTITIONS")
        n = _define(header, "STAR_NUM_NETWORKS")
        for dsp in (True, False):
            r = [measure(d, o, dsp) for o in a.opt]
            code = " / ".join(f"{m['code']:,}" for m in r)
            stk = " / ".join(f"{m['stack']}" for m in r)
            frame = " / ".join(f"{m['frame']}" for m in r)
            loop = "dual-MAC (SMLALD)" if dsp else "plain (-DSTAR_NO_DSP)"
            print(
                f"| {pool}: K = {k}, P = {p}, {n} networks | {loop} | {code} B "
                f"| {_same(r, 'tables')} B | {_same(r, 'buffer')} B | {stk} B ({frame}) |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
