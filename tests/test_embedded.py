"""The exported header as an embedded program uses it: the streamed form (weights in a blob,
one network loaded per task) on every network of a shipped pool, the blob's checks, strict
warnings and -ffast-math, one copy of the data across files, the weights' placement.
The cross-compiled runs (Cortex-M4 under QEMU, aarch64) are cpp/embedded/ci_cross.sh's."""

import importlib.util
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from star import _core
from star.hardware.export import render_header, render_streamed
from star.hardware.quantize import quantize

CC = shutil.which("cc")
CXX = shutil.which("c++")
needs_cc = pytest.mark.skipif(CC is None or CXX is None, reason="needs cc and c++")
EMBEDDED = Path(__file__).resolve().parents[1] / "cpp" / "embedded"
STRICT = ["-Wall", "-Wextra", "-Wpedantic", "-Wfloat-equal", "-Wconversion", "-Werror"]


def cross_cases():
    spec = importlib.util.spec_from_file_location("cross_cases", EMBEDDED / "cross_cases.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def make_net(rng, dims, scale=2.0):
    layers = [
        (
            rng.normal(0, scale / np.sqrt(i), (o, i)).astype(np.float32),
            rng.normal(0, 0.3, o).astype(np.float32),
        )
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]
    return quantize(layers, rng.normal(0, 1, (1000, dims[0])))


def compile_c(srcs, exe, lang="c", flags=(), inc=None):
    if lang == "c":
        cmd = [CC, "-std=c99", *STRICT, *flags]
    else:
        cmd = [CXX, "-x", "c++", "-std=c++17", *STRICT, *flags]
    cmd += [f"-I{inc}"] if inc else []
    res = subprocess.run([*cmd, *map(str, srcs), "-o", str(exe)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return exe


@needs_cc
@pytest.mark.parametrize(
    "lang, flags",
    [("c", ["-O2"]), ("c++", ["-O3", "-ffast-math"])],
    ids=["c99-O2", "c++17-fast-math"],
)
def test_streamed_pool_is_the_core_on_every_network(tmp_path, lang, flags):
    """star export --pool drv90l-8KiB-fp32-ppo-P512 --blob: all 528 networks (512
    partitions, 16 inner actors), each loaded from the blob through the read callback into
    one buffer of the actor's size and run: every output is star._core's; every selection
    (random, evaluation-style and boundary targets) is the pool's and the core's."""
    cc = cross_cases()
    cc.make("drv90l-8KiB-fp32-ppo-P512", tmp_path, per_key=4, n_targets=3000)
    text = (tmp_path / "star_stream.h").read_text()
    assert "star_n0_w0" not in text  # no weights in the streamed header
    assert len(text) < 80_000 and (tmp_path / "pool.bin").stat().st_size > 2_000_000
    exe = compile_c([EMBEDDED / "stream_driver.c"], tmp_path / "drv", lang, flags, tmp_path)
    out = tmp_path / "out.bin"
    res = subprocess.run(
        [str(exe), str(tmp_path / "pool.bin"), str(tmp_path / "cases.bin"), str(out)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res
    assert "528 loads, buffer 3976 bytes" in res.stdout
    assert cc.check(tmp_path, out) == 0


LOADER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "net.h"
static unsigned char blob[1 << 16];
static unsigned long blob_len;
static int fail_reads;
static int rd(void *ctx, uint32_t off, void *dst, uint32_t n) {
    (void)ctx;
    if (fail_reads || (unsigned long)off + n > blob_len) return -1;
    memcpy(dst, blob + off, n);
    return 0;
}
static int16_t buf[STAR_NET_BUF_SIZE / 2];
int main(int argc, char **argv) {
    FILE *f = fopen(argv[1], "rb");
    star_loaded_t net;
    int key = atoi(argv[2]);
    uint32_t size = (uint32_t)sizeof buf;
    int16_t x[STAR_INPUT_DIM], y[STAR_OUTPUT_DIM];
    int i, rc;
    if (!f || argc < 4) return 9;
    blob_len = (unsigned long)fread(blob, 1, sizeof blob, f);
    fclose(f);
    if (argv[3][0] == 's') size = 16; /* a buffer too small */
    if (argv[3][0] == 'r') fail_reads = 1;
    rc = star_load_net(key, rd, NULL, buf, size, &net);
    printf("%d", rc);
    if (rc == 0) {
        for (i = 0; i < STAR_INPUT_DIM; ++i) x[i] = (int16_t)(1000 * i - 3000);
        star_infer_q_loaded(&net, x, y);
        for (i = 0; i < STAR_OUTPUT_DIM; ++i) printf(" %d", y[i]);
    }
    printf("\n");
    return 0;
}
"""


@needs_cc
def test_the_loader_checks_the_blob(tmp_path):
    """star_load_net refuses an unknown key, a failing read, a small buffer, a flipped
    byte (CRC-32), a blob of other networks (its id) and a bad magic, each with its code."""
    rng = np.random.default_rng(4)
    P, inner = 3, [(1, 0.3)]
    nets = [make_net(rng, [9, 12, 12, 4]) for _ in range(P + 1)]
    text, blob = render_streamed(nets, partitions=P, inner=inner)
    (tmp_path / "net.h").write_text(text)
    src = tmp_path / "loader.c"
    src.write_text(LOADER)
    exe = compile_c([src], tmp_path / "loader", "c", ["-O1"])

    def load(data: bytes, key: int, mode: str = "-") -> list[int]:
        (tmp_path / "b.bin").write_bytes(data)
        res = subprocess.run(
            [str(exe), str(tmp_path / "b.bin"), str(key), mode], capture_output=True, text=True
        )
        assert res.returncode == 0, res
        return [int(v) for v in res.stdout.split()]

    x = (1000 * np.arange(9) - 3000).astype(np.int16)[None]
    for key, net in ((0, nets[0]), (2, nets[2]), (P + 1, nets[P])):
        got = load(blob, key)
        assert got[0] == 0 and got[1:] == net.to_core().forward_q(x)[0].tolist()
    assert load(blob, P)[0] == -1  # no inner actor of partition 0
    assert load(blob, 7)[0] == -1
    assert load(blob, 0, "r")[0] == -2
    assert load(blob, 0, "s")[0] == -4
    table_end = 32 + 16 * (P + 1)
    flipped = bytearray(blob)
    flipped[table_end + 100] ^= 1  # inside network 0's record
    assert load(bytes(flipped), 0)[0] == -5
    assert load(bytes(flipped), 1)[0] == 0  # the others still load
    _, other = render_streamed(
        [make_net(rng, [9, 12, 12, 4]) for _ in range(P + 1)], partitions=P, inner=inner
    )
    assert load(other, 0)[0] == -3
    assert load(b"STARBLOX" + blob[8:], 0)[0] == -3


HARNESS = r"""
#include <stdio.h>
#include <string.h>
#include "net.h"
static float xs[64][STAR_INPUT_DIM], ys[64][STAR_OUTPUT_DIM];
/* NaN and inf from their bits: -ffast-math may fold 0.0 / 0.0 */
static double from_bits(uint64_t u) {
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}
int main(void) {
    const double nan = from_bits(0x7ff8000000000000u), inf = from_bits(0x7ff0000000000000u);
    int i, j, rc = 0;
    for (i = 0; i < 64; ++i)
        for (j = 0; j < STAR_INPUT_DIM; ++j) xs[i][j] = (float)((i * 7 + j * 3) % 23 - 11) / 4.0f;
    for (i = 0; i < 64; ++i) rc |= star_infer_net(0, xs[i], ys[i]);
    for (i = 0; i < 64; ++i)
        for (j = 0; j < STAR_OUTPUT_DIM; ++j) printf("%.9g ", (double)ys[i][j]);
    xs[0][1] = (float)nan;
    printf("\n%d %d %d %d %d %d\n", rc, star_infer_net(0, xs[0], ys[0]),
           star_select_partition(nan, 0.1, 0.1), star_select_network(0.1, inf, 0.1),
           star_select_partition(0.3, -0.2, 0.0), star_select_network(0.01, 0.02, 0.0));
    return 0;
}
"""


@needs_cc
@pytest.mark.parametrize("lang", ["c", "c++"])
@pytest.mark.parametrize(
    "flags",
    [["-O2"], ["-Ofast", "-ffast-math"], ["-Os", "-fsingle-precision-constant"], ["-O1"]],
    ids=lambda f: " ".join(f),
)
def test_strict_flags_fast_math_and_the_stated_stack(tmp_path, lang, flags):
    """A pool header builds with -Wall -Wextra -Wpedantic -Wfloat-equal -Wconversion
    -Werror and -Wstack-usage at its stated STAR_STACK_F, and under -ffast-math /
    -fsingle-precision-constant still refuses NaN / inf (float inference and both selectors)
    and computes what star._core computes."""
    rng = np.random.default_rng(12)
    P = 8
    nets = [make_net(rng, [14, 48, 48, 48, 48, 7]) for _ in range(P + 1)]
    text = render_header(nets, partitions=P, inner=[(0, 0.05)])
    stack = int(text.split("#define STAR_STACK_F ", 1)[1].split()[0])
    (tmp_path / "net.h").write_text(text)
    src = tmp_path / "h.c"
    src.write_text(HARNESS)
    # main's own frame is small: the arrays are static
    exe = compile_c([src], tmp_path / "h", lang, [*flags, f"-Wstack-usage={stack}"])
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    vals, codes = out.split("\n")[0], out.split("\n")[1]
    y = np.array(vals.split(), dtype=np.float32).reshape(64, 7)
    xs = np.array(
        [[((i * 7 + j * 3) % 23 - 11) / 4.0 for j in range(14)] for i in range(64)], np.float32
    )
    assert np.array_equal(y, nets[0].to_core().forward(xs))
    want_part = int(_core.partition_of(np.array([[0.3, -0.2, 0.0]]), P)[0])
    assert codes.split() == ["0", "-1", "-1", "-1", str(want_part), str(P + 0)]


TU = r"""
#include "net.h"
#ifdef __cplusplus
extern "C" int FN(const int16_t *x, int16_t *y);
#endif
int FN(const int16_t *x, int16_t *y) { return star_infer_q_net(1, x, y); }
"""


@needs_cc
@pytest.mark.parametrize("lang", ["c", "c++"])
def test_two_files_share_one_copy_of_the_weights(tmp_path, lang):
    """With STAR_SHARED_DATA in both files and STAR_IMPLEMENTATION in one, the weights,
    the network table, the tanh table and the sector boundaries are in the program once
    (static by default: once per file)."""
    rng = np.random.default_rng(13)
    nets = [make_net(rng, [14, 40, 40, 7]) for _ in range(4)]
    (tmp_path / "net.h").write_text(render_header(nets, partitions=4))
    (tmp_path / "a.c").write_text(TU.replace("FN", "fa"))
    (tmp_path / "b.c").write_text(TU.replace("FN", "fb"))
    (tmp_path / "m.c").write_text(
        "#include <stdint.h>\n#include <stdio.h>\n"
        "int fa(const int16_t *x, int16_t *y);\nint fb(const int16_t *x, int16_t *y);\n"
        "int main(void) {\n    int16_t x[14] = {100, -200, 300}, y[7], z[7];\n"
        "    int i, same = fa(x, y) == 0 && fb(x, z) == 0;\n"
        "    for (i = 0; i < 7; ++i) same = same && y[i] == z[i];\n"
        '    printf("%d\\n", same);\n    return 0;\n}\n'
    )
    sizes = {}
    for mode, defs in (
        ("static", ([], [])),
        ("shared", (["-DSTAR_SHARED_DATA", "-DSTAR_IMPLEMENTATION"], ["-DSTAR_SHARED_DATA"])),
    ):
        objs = []
        for name, d in (("a", defs[0]), ("b", defs[1])):
            obj = tmp_path / f"{name}_{mode}.o"
            compile_c([tmp_path / f"{name}.c"], obj, lang, ["-O2", "-c", *d])
            objs.append(obj)
        exe = tmp_path / f"m_{mode}"
        res = subprocess.run(
            [
                CC,
                "-O2",
                str(tmp_path / "m.c"),
                *map(str, objs),
                "-o",
                str(exe),
                *(["-lstdc++"] if lang == "c++" else []),
            ],
            capture_output=True,
            text=True,
        )
        assert res.returncode == 0, res.stderr
        assert subprocess.run([str(exe)], capture_output=True, text=True).stdout == "1\n"
        nm = subprocess.run(["nm", "-S", "-C", str(exe)], capture_output=True, text=True).stdout
        sizes[mode] = [ln for ln in nm.splitlines() if ln.endswith(" star_n1_w0")]
        nets_sym = [ln for ln in nm.splitlines() if ln.endswith(" star_networks")]
        if mode == "shared":  # (static ones may be folded away)
            assert len(nets_sym) == 1, nm
    assert len(sizes["static"]) == 2 and len(sizes["shared"]) == 1


@needs_cc
def test_weights_go_to_the_named_section(tmp_path):
    """STAR_WEIGHTS_ATTR puts every weight, bias and the tanh table in one linker section
    (here .star_weights), the size of the parameters."""
    rng = np.random.default_rng(14)
    net = make_net(rng, [14, 22, 22, 22, 22, 7])
    (tmp_path / "net.h").write_text(render_header(net))
    (tmp_path / "a.c").write_text(TU.replace("FN", "fa").replace("_net(1,", "_net(0,"))
    attr = '-DSTAR_WEIGHTS_ATTR=__attribute__((section(".star_weights")))'
    obj = compile_c([tmp_path / "a.c"], tmp_path / "a.o", "c", ["-O2", "-c", attr])
    out = subprocess.run(["objdump", "-h", str(obj)], capture_output=True, text=True).stdout
    line = next(ln for ln in out.splitlines() if ".star_weights" in ln)
    size = int(line.split()[2], 16)  # the parameters, the tanh table, the arrays' alignment
    assert net.param_bytes + 5 * 16 * 2 <= size < net.param_bytes + 5 * 16 * 2 + 32 * 12


AVR = shutil.which("avr-gcc")


@pytest.mark.skipif(AVR is None, reason="needs avr-gcc (gcc-avr, avr-libc)")
def test_avr_progmem_keeps_the_weights_out_of_sram(tmp_path):
    """On an ATmega2560 (8 KiB SRAM) the 16 KiB Panda-sized actor links with
    STAR_AVR_PROGMEM: the weights in flash, little data in SRAM."""
    rng = np.random.default_rng(15)
    net = make_net(rng, [16, 48, 48, 48, 48, 7])
    (tmp_path / "net.h").write_text(render_header(net))
    (tmp_path / "m.c").write_text(
        '#include "net.h"\nint16_t x[STAR_INPUT_DIM], y[STAR_OUTPUT_DIM];\n'
        "int main(void) {\n    star_infer_q(x, y);\n    return y[0];\n}\n"
    )
    elf = tmp_path / "m.elf"
    cmd = [
        AVR,
        "-mmcu=atmega2560",
        "-std=gnu99",
        "-Os",
        *STRICT,
        "-Wno-pedantic",
        "-DSTAR_AVR_PROGMEM",
        str(tmp_path / "m.c"),
        "-o",
        str(elf),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    size = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True).stdout
    sec = {ln.split()[0]: int(ln.split()[1]) for ln in size.splitlines()[2:] if ln.split()[1:]}
    assert sec[".text"] > net.param_bytes and sec.get(".data", 0) + sec.get(".bss", 0) < 1024


ARM_CC = shutil.which("arm-none-eabi-gcc")
ARM_CXX = shutil.which("arm-none-eabi-g++")
ARM_TU = r"""
#include "net.h"
#ifdef __cplusplus
extern "C" int infer(const int16_t *x, int16_t *y);
#endif
int infer(const int16_t *x, int16_t *y) { return star_infer_q_net(0, x, y); }
"""


@pytest.mark.skipif(ARM_CC is None, reason="needs arm-none-eabi-gcc")
@pytest.mark.parametrize("opt", ["-O0", "-O1", "-O2", "-Os", "-O3"])
def test_dual_mac_loop_builds_strict_on_cortex_m4(tmp_path, opt):
    """The dual-MAC (SMLALD) inner loop, which a DSP core (Cortex-M4) gets by default, is
    clean under the strict flags at every -O, in C99 and C++, and it is really used;
    STAR_NO_DSP gives the plain loop (no SMLALD). Odd widths (13 in, 7 out) take the
    tail paths. Its results: cpp/embedded/ci_cross.sh (on the M4 under QEMU)."""
    rng = np.random.default_rng(14)
    (tmp_path / "net.h").write_text(render_header([make_net(rng, [13, 22, 22, 7])]))
    src = tmp_path / "tu.c"
    src.write_text(ARM_TU)
    m4 = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
    builds = [(ARM_CC, ["-std=c99"], [], True), (ARM_CC, ["-std=c99"], ["-DSTAR_NO_DSP"], False)]
    if ARM_CXX is not None:
        builds.append((ARM_CXX, ["-x", "c++", "-std=c++17"], [], True))
    for cc, lang, extra, dual in builds:
        obj = tmp_path / "tu.o"
        cmd = [cc, *lang, *m4, opt, *STRICT, *extra, f"-I{tmp_path}", "-c", str(src)]
        res = subprocess.run([*cmd, "-o", str(obj)], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        dis = subprocess.run(
            ["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True, text=True, check=True
        ).stdout
        assert ("smlald" in dis) == dual, (cc, extra)
