"""Instructions per int16 inference on Cortex-M, counted exactly under QEMU.

    python cpp/embedded/count_insns.py [--pool P ...] [--cpu m4 m7] [--opt O2 Os]
        [--dir build/count]

For each pool (its partition 0's actor), core (m4: QEMU mps2-an386, Cortex-M4F; m7:
mps2-an500, Cortex-M7; m3: mps2-an385, no DSP), optimisation level and inner loop (the
dual-MAC SMLALD loop, and the plain C loop forced with -DSTAR_NO_DSP), it exports the actor
as a single header, builds cpp/embedded/count_driver.c with arm-none-eabi-gcc, runs it under
qemu-system-arm with one instruction per translation block (-singlestep) and every
executed block logged (-d exec,nochain), and counts the log's lines from the entry of
star_bench to the first line back in its caller: every instruction of one
star_infer_q_net call, everything it calls included. The driver's star_calib, a loop of
202 instructions, is counted the same way first; a wrong count stops the script. The
outputs are checked against star._core. Counts are QEMU's executed instructions, not
cycles (QEMU models no pipeline, cache or wait state).

Also used by experiments/cmsis_nn/measure.py (trace_count, build_elf).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: core -> (QEMU machine, arm-none-eabi-gcc flags)
CORES: dict[str, tuple[str, list[str]]] = {
    "m4": ("mps2-an386", ["-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]),
    "m7": ("mps2-an500", ["-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard"]),
    "m3": ("mps2-an385", ["-mcpu=cortex-m3", "-mfloat-abi=soft"]),
}
POOLS = ["drv90l-8KiB-fp32-ppo-P512", "panda-32KiB-fp32-ppo-P128"]
_TRACE = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")


def symbols(elf: Path) -> dict[str, tuple[int, int]]:
    """name -> (address without the Thumb bit, size) of the ELF's sized symbols."""
    out = subprocess.run(
        ["arm-none-eabi-nm", "-S", "--defined-only", str(elf)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    syms = {}
    for line in out.splitlines():
        f = line.split()
        if len(f) == 4:
            syms[f[3]] = (int(f[0], 16) & ~1, int(f[1], 16))
    return syms


def build_elf(
    core: str, opt: str, sources: list[Path], elf: Path, extra: list[str] | None = None
) -> None:
    """Link sources with board_m4.c (the start-up) and newlib's semihosting for `core`."""
    flags = ["-mthumb", *CORES[core][1], f"-{opt}", "-std=c99", "-ffunction-sections"]
    board = [
        str(HERE / "board_m4.c"),
        '-DSTAR_BLOB="-"',
        '-DSTAR_CASES="-"',
        '-DSTAR_OUT="-"',
    ]
    cmd = ["arm-none-eabi-gcc", *flags, *(extra or []), *board, *map(str, sources)]
    cmd += ["--specs=rdimon.specs", "-nostartfiles", "-T", str(HERE / "mps2_an386.ld")]
    subprocess.run([*cmd, "-Wl,--gc-sections", "-o", str(elf)], check=True)


def trace_count(
    elf: Path, core: str, fns: list[str], caller: str = "star_driver_main"
) -> tuple[list[int], str]:
    """Instructions executed by the first call of each function in fns (its entry up to
    the first instruction back in `caller`), and the program's console output."""
    syms = symbols(elf)
    lo, size = syms[caller]
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "exec.log"
        run = subprocess.run(
            ["qemu-system-arm", "-M", CORES[core][0], "-nographic", "-singlestep"]
            + ["-d", "exec,nochain", "-D", str(log)]
            + ["-semihosting-config", "enable=on,target=native", "-kernel", str(elf)],
            check=True,
            capture_output=True,
            text=True,
            timeout=300,
        )
        pcs = [int(m.group(1), 16) for m in map(_TRACE.match, log.open()) if m]
    counts = []
    for fn in fns:
        start = syms[fn][0]
        i = pcs.index(start)
        n = 0
        while not lo <= pcs[i + n] < lo + size:
            n += 1
        counts.append(n)
    return counts, run.stdout


def export_actor(pool: str, header: Path) -> None:
    from star.cli import main

    if main(["export", "--pool", pool, "--partition", "0", "--header", str(header)]) != 0:
        raise SystemExit(f"star export --pool {pool} failed")


def actor_input(pool: str) -> tuple[np.ndarray, np.ndarray]:
    """A real int16 observation of partition 0's actor (the home pose, a target in its
    sector) and star._core's int16 output for it."""
    from star.catalog import resolve_pool
    from star.cli.export import _pool_networks
    from star.kinematics.task_space import sample_targets
    from star.learning.envs import observation

    nets, P, _, robot, _ = _pool_networks(resolve_pool(pool), None, None)
    assert P is not None
    tar = sample_targets(robot, P, 0, 1, np.random.default_rng(0))[0]
    q0 = robot.q_home[None, :].astype(np.float64)
    obs = observation(q0, robot.fk(q0), tar)
    core = nets[0].to_core()
    frac = nets[0].formats()[0].in_frac
    from star.hardware.quantize import quantize_input_reference

    x = quantize_input_reference(np.asarray(obs, np.float64), frac).astype(np.int16)
    return x[0], np.asarray(core.forward_q(x))[0]


def count_star(pool: str, core: str, opt: str, dsp: bool, out: Path) -> int:
    """Instructions of one star_infer_q_net of `pool`'s partition 0 actor."""
    out.mkdir(parents=True, exist_ok=True)
    header = out / "star_count.h"
    if not header.exists() or header.stat().st_mtime < (HERE / "star_engine.c").stat().st_mtime:
        export_actor(pool, header)
    x, want = actor_input(pool)
    tag = f"{core}-{opt}-{'dsp' if dsp else 'plain'}"
    elf = out / f"count-{tag}.elf"
    extra = [f"-I{out}", "-DSTAR_COUNT_X=" + ",".join(str(int(v)) for v in x)]
    build_elf(core, opt, [HERE / "count_driver.c"], elf, extra + ([] if dsp else ["-DSTAR_NO_DSP"]))
    (calib, n), text = trace_count(elf, core, ["star_calib", "star_bench"])
    if calib != 202:
        raise SystemExit(f"{elf}: the 202-instruction loop counted {calib}: the method is off")
    got = [int(v) for v in text.split("y", 1)[1].split()]
    if got != [int(v) for v in want]:
        raise SystemExit(f"{elf}: outputs {got} differ from star._core's {list(want)}")
    return n


def _main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pool", nargs="+", default=POOLS)
    ap.add_argument("--cpu", nargs="+", default=["m4", "m7"], choices=sorted(CORES))
    ap.add_argument("--opt", nargs="+", default=["O2", "Os"])
    ap.add_argument("--dir", type=Path, default=Path("build/count"))
    a = ap.parse_args(argv)
    print("| actor | core | opt | plain C loop | dual-MAC (SMLALD) |")
    print("|---|---|---|---|---|")
    for pool in a.pool:
        for core in a.cpu:
            for opt in a.opt:
                d = a.dir / pool
                plain = count_star(pool, core, opt, False, d)
                dual = count_star(pool, core, opt, True, d) if core != "m3" else None
                cell = f"{dual:,}" if dual is not None else "(no DSP)"
                print(f"| {pool} | {core} | -{opt} | {plain:,} | {cell} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
