"""The exported C99 header: compiles strict as C99 and C++, and is bit-exact with star._core."""

import shutil
import subprocess

import numpy as np
import pytest

from star import _core
from star.hardware.export import (
    ENGINE_SECTIONS,
    engine_path,
    engine_sections,
    export_header,
    render_header,
)
from star.hardware.network_file import save_network
from star.hardware.quantize import forward_q_reference, quantize

CC = shutil.which("cc")
CXX = shutil.which("c++")
needs_cc = pytest.mark.skipif(CC is None or CXX is None, reason="needs cc and c++")

HARNESS = r"""
#include "net.h"
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* usage: harness MODE IN OUT N [K]
 *   q: int16 rows -> int16 rows (network K, default 0)
 *   f: float rows -> float rows, 0 / -1 status per row in a trailing int32
 *   s: (x, y, z) doubles -> int32 partition (pool headers)
 *   n: (x, y, z) doubles -> int32 network (pool headers) */
int main(int argc, char **argv) {
    FILE *fi, *fo;
    long n, r;
    int k = 0;
    if (argc < 5) return 2;
    fi = fopen(argv[2], "rb");
    fo = fopen(argv[3], "wb");
    if (!fi || !fo) return 3;
    n = atol(argv[4]);
    if (argc > 5) k = atoi(argv[5]);
    for (r = 0; r < n; ++r) {
        if (argv[1][0] == 'q') {
            int16_t x[STAR_INPUT_DIM], y[STAR_OUTPUT_DIM];
            if (fread(x, sizeof x[0], STAR_INPUT_DIM, fi) != STAR_INPUT_DIM) return 4;
            if (star_infer_q_net(k, x, y) != 0) return 5;
            fwrite(y, sizeof y[0], STAR_OUTPUT_DIM, fo);
        } else if (argv[1][0] == 'f') {
            float x[STAR_INPUT_DIM], y[STAR_OUTPUT_DIM];
            int32_t rc;
            memset(y, 0, sizeof y);
            if (fread(x, sizeof x[0], STAR_INPUT_DIM, fi) != STAR_INPUT_DIM) return 4;
            rc = star_infer_net(k, x, y);
            fwrite(y, sizeof y[0], STAR_OUTPUT_DIM, fo);
            fwrite(&rc, sizeof rc, 1, fo);
        } else {
#ifdef STAR_NUM_PARTITIONS
            double p[3];
            int32_t s;
            if (fread(p, sizeof p[0], 3, fi) != 3) return 4;
            s = argv[1][0] == 'n' ? star_select_network(p[0], p[1], p[2])
                                  : star_select_partition(p[0], p[1], p[2]);
            fwrite(&s, sizeof s, 1, fo);
#else
            return 6;
#endif
        }
    }
    fclose(fi);
    fclose(fo);
    return 0;
}
"""


def build(tmp_path, header_text, lang, libm=False):
    (tmp_path / "net.h").write_text(header_text)
    src = tmp_path / ("harness.c" if lang == "c" else "harness.cpp")
    src.write_text(HARNESS)
    exe = tmp_path / f"harness_{lang}"
    if lang == "c":
        cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
    else:
        cmd = [CXX, "-std=c++17", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
    cmd += [str(src), "-o", str(exe)] + (["-lm"] if libm else [])
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return exe


def run(tmp_path, exe, mode, data: np.ndarray, n, k=0):
    fin, fout = tmp_path / "in.bin", tmp_path / "out.bin"
    fin.write_bytes(np.ascontiguousarray(data).tobytes())
    res = subprocess.run([str(exe), mode, str(fin), str(fout), str(n), str(k)], capture_output=True)
    assert res.returncode == 0, res
    return fout.read_bytes()


def make_net(rng, dims, scale=2.0):
    layers = [
        (
            rng.normal(0, scale / np.sqrt(i), (o, i)).astype(np.float32),
            rng.normal(0, 0.3, o).astype(np.float32),
        )
        for i, o in zip(dims[:-1], dims[1:], strict=True)
    ]
    return quantize(layers, rng.normal(0, 1, (1000, dims[0])))


@needs_cc
@pytest.mark.parametrize("lang", ["c", "c++"])
@pytest.mark.parametrize("dims", [[14, 48, 48, 48, 48, 7], [3, 7, 1], [9, 300, 2]], ids=str)
def test_header_is_bit_exact_with_the_core(tmp_path, lang, dims):
    rng = np.random.default_rng(len(dims) + dims[1])
    qnet = make_net(rng, dims)
    core = qnet.to_core()
    exe = build(tmp_path, render_header(qnet, source="test"), lang)
    n = 20000
    xq = rng.integers(-32768, 32768, (n, dims[0])).astype(np.int16)
    xq[:3] = [[-32768], [32767], [0]]
    got = np.frombuffer(run(tmp_path, exe, "q", xq, n), np.int16).reshape(n, dims[-1])
    assert np.array_equal(got, core.forward_q(xq))
    assert np.array_equal(got, forward_q_reference(qnet, xq))
    # float path: quantisation (ties, saturation) and dequantisation are exact too
    x = rng.normal(0, 1, (n, dims[0])).astype(np.float32)
    x[: n // 10] *= 100.0
    x[-1] = (np.arange(dims[0]) + 0.5) / 2.0**qnet.input_frac  # exact ties
    x[-2, 0] = np.nan
    raw = np.frombuffer(run(tmp_path, exe, "f", x, n), np.uint8).reshape(n, 4 * (dims[-1] + 1))
    y = raw[:, : 4 * dims[-1]].copy().view(np.float32)
    rc = raw[:, 4 * dims[-1] :].copy().view(np.int32)[:, 0]
    assert rc[-2] == -1 and np.all(np.delete(rc, n - 2) == 0)
    ok = np.delete(np.arange(n), n - 2)
    assert np.array_equal(y[ok], core.forward(x[ok]))


@needs_cc
def test_pool_header_selector_and_networks(tmp_path):
    rng = np.random.default_rng(5)
    P = 4
    nets = [make_net(rng, [14, 24, 24, 7]) for _ in range(P)]
    text = render_header(nets, partitions=P, source="pool")
    assert "math.h" not in text  # the exact selector needs no libm
    for lang in ("c", "c++"):
        exe = build(tmp_path, text, lang)
        n = 3000
        xq = rng.integers(-32768, 32768, (n, 14)).astype(np.int16)
        for k in range(P):
            got = np.frombuffer(run(tmp_path, exe, "q", xq, n, k), np.int16).reshape(n, 7)
            assert np.array_equal(got, nets[k].to_core().forward_q(xq)), (lang, k)
        # the selector agrees with the C++ one, boundaries and the z axis included
        m = 200000
        xyz = rng.uniform(-1, 1, (m, 3)) * rng.choice([1.0, 1e-9, 1e6], (m, 1))
        ang = np.arange(P) * 2 * np.pi / P
        edges = np.stack([np.sin(ang), np.cos(ang), np.zeros(P)], 1)
        xyz[:P] = edges
        xyz[P : P + 4] = [[0, 0, 1], [0, 0, 0], [-0.0, -0.0, 1], [-1e-300, 1, 0]]
        sel = np.frombuffer(run(tmp_path, exe, "s", xyz, m), np.int32)
        assert np.array_equal(sel, _core.partition_of(xyz, P))
        # without inner actors the network is the partition
        net = np.frombuffer(run(tmp_path, exe, "n", xyz, m), np.int32)
        assert np.array_equal(net, sel)


@needs_cc
def test_pool_header_selects_inner_actors_like_the_pool(tmp_path):
    """Partitions 1 and 2 of 4 with inner actors: star_select_network sends their targets
    nearer than the radius to the z axis to keys P + 1 and P + 2, as WeightPool.select
    does (x^2 + y^2 < r^2, exact: task_space.inside_radius); star_infer_q_net takes the
    same keys."""
    from star.kinematics.task_space import inside_radius

    rng = np.random.default_rng(6)
    P, inner = 4, [(2, 0.35), (1, 0.2)]
    nets = [make_net(rng, [14, 24, 7]) for _ in range(P + len(inner))]
    with pytest.raises(ValueError, match="6 networks"):
        render_header(nets[:5], partitions=P, inner=inner)
    with pytest.raises(ValueError, match="distinct partitions"):
        render_header(nets, partitions=P, inner=[(2, 0.35), (2, 0.2)])
    text = render_header(nets, partitions=P, inner=inner)
    exe = build(tmp_path, text, "c")
    m = 100000
    xyz = rng.uniform(-0.6, 0.6, (m, 3))
    u = rng.normal(size=(50, 2))
    xyz[:50, :2] = 0.35 * u / np.hypot(u[:, :1], u[:, 1:])  # on the circle (to rounding)
    xyz[50] = [np.nan, 0.1, 0.1]
    part = _core.partition_of(np.nan_to_num(xyz), P).astype(np.int64)
    part[50] = -1
    fin = np.nan_to_num(xyz)
    want = part.copy()
    want[(part == 1) & inside_radius(fin, 0.2)] = P + 1  # key P + partition
    want[(part == 2) & inside_radius(fin, 0.35)] = P + 2
    got = np.frombuffer(run(tmp_path, exe, "n", xyz, m), np.int32)
    assert np.array_equal(got, want)
    assert got[50] == -1 and set(got[:50]) >= {2, P + 2}  # both sides of the circle
    zero = np.zeros((1, 14), np.int16)
    for key, net in ((P + 1, nets[P]), (P + 2, nets[P + 1])):  # the places: by partition
        k = np.frombuffer(run(tmp_path, exe, "q", zero, 1, key), np.int16)
        assert np.array_equal(k, net.to_core().forward_q(zero)[0])
    with pytest.raises(AssertionError):  # no inner actor in partition 0: no key P + 0
        run(tmp_path, exe, "q", zero, 1, P)


def test_header_contents():
    rng = np.random.default_rng(1)
    qnet = make_net(rng, [14, 20, 7])
    text = render_header(qnet, prefix="arm0", source="actor.npz (sha256 abc)")
    assert text.startswith("/*\n * Auto-generated by STAR")
    assert "Made from: actor.npz (sha256 abc)" in text
    assert "static const int16_t arm0_n0_w0[280] ARM0_WEIGHTS_ATTR" in text
    assert "#define ARM0_INPUT_FRAC" in text and "#define ARM0_N0_L1_SHIFT" in text
    assert 'extern "C"' in text and "#ifndef ARM0_GENERATED_H_" in text
    code = text.split("*/", 1)[1]  # after the banner
    for banned in ("malloc", "math.h", "Eigen", "tanh(", "exp("):
        assert banned not in code
    with pytest.raises(ValueError, match="C identifier"):
        render_header(qnet, prefix="1bad")
    with pytest.raises(ValueError, match="int16"):
        render_header([object()])
    with pytest.raises(ValueError, match="needs 2 networks"):
        render_header([qnet], partitions=2)


def test_export_header_from_files_and_cli(tmp_path, capsys):
    rng = np.random.default_rng(2)
    qnet = make_net(rng, [5, 6, 2])
    npz = save_network(tmp_path / "q.npz", qnet)
    h = export_header(npz, tmp_path / "out" / "q.h")
    assert "Made from: q.npz (sha256 " in h.read_text()
    # an fp32 file needs calibration inputs
    fnpz = save_network(
        tmp_path / "f.npz", [(np.ones((3, 5), np.float32), np.zeros(3, np.float32))]
    )
    with pytest.raises(ValueError, match="calibration"):
        export_header(fnpz, tmp_path / "f.h")
    np.save(tmp_path / "calib.npy", rng.normal(0, 1, (50, 5)))
    from star.cli import main

    assert main(["export", "--network", str(npz), "--header", str(tmp_path / "cli.h")]) == 0
    assert "wrote" in capsys.readouterr().out
    assert (tmp_path / "cli.h").read_text() == h.read_text()
    rc = main(
        [
            "export",
            "--network",
            str(fnpz),
            "--header",
            str(tmp_path / "f.h"),
            "--calibration",
            str(tmp_path / "calib.npy"),
        ]
    )
    assert rc == 0 and "star_infer" in (tmp_path / "f.h").read_text()
    assert main(["export", "--network", str(tmp_path / "nope.npz"), "--header", "x.h"]) == 2


@needs_cc
def test_export_from_a_shipped_pool_partition_matches_the_runtime(tmp_path):
    from star.cli import main
    from star.kinematics.robots import load_robot
    from star.learning.envs import calibration_observations
    from star.paths import models_dir
    from star.pool import WeightPool

    pool_dir = models_dir() / "pools" / "panda-32KiB-fp32-ppo-P128"
    header = tmp_path / "p5.h"
    assert (
        main(["export", "--pool", str(pool_dir), "--partition", "5", "--header", str(header)]) == 0
    )
    text = header.read_text()
    assert "weight pool panda-32KiB-fp32-ppo-P128" in text
    robot = load_robot("panda")
    pool = WeightPool.load(pool_dir, robot)
    # The runtime quantises the same actor on the same calibration observations.
    core = quantize(pool.actor(5), calibration_observations(robot)).to_core()
    exe = build(tmp_path, text, "c")
    obs = calibration_observations(robot, n=2000, seed=7)
    raw = np.frombuffer(run(tmp_path, exe, "f", obs, len(obs)), np.uint8).reshape(len(obs), -1)
    y = raw[:, : 4 * robot.dof].copy().view(np.float32)
    assert np.array_equal(y, core.forward(obs))
    # A partial pool cannot make a pool header (its selector would point at nothing).
    partial = models_dir() / "pools" / "panda-32KiB-fp32-fk-search"  # 1 of 8 trained
    assert main(["export", "--pool", str(partial), "--header", str(tmp_path / "all.h")]) == 2
    assert (
        main(
            [
                "export",
                "--network",
                str(pool_dir / "partition_0000.npz"),
                "--partition",
                "0",
                "--header",
                str(tmp_path / "bad.h"),
            ]
        )
        == 2
    )


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--prefix", "ab\n"], "is not a C identifier"),
        (["--prefix", "9lives"], "is not a C identifier"),
        (["--header-dir"], "is a directory"),
    ],
)
def test_export_bad_prefix_or_header_is_one_line(tmp_path, capsys, extra, message):
    from star.cli import main
    from star.paths import models_dir

    pool = models_dir() / "pools" / "panda-32KiB-fp32-ppo-P128"
    header = str(tmp_path) if extra == ["--header-dir"] else str(tmp_path / "x.h")
    extra = [] if extra == ["--header-dir"] else extra
    args = ["export", "--pool", str(pool), "--partition", "0", "--header", header, *extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x.h").exists()


def example_path():
    from pathlib import Path

    return Path(__file__).resolve().parents[1] / "cpp" / "examples" / "pool_example.c"


def pool_tasks(pol, per_network, rng):
    """Targets in every partition's sector and every inner actor's band (per_network of
    each, in the pool's task space), and random current joints (rad)."""
    from star.kinematics.task_space import sample_targets

    robot, P, radii = pol.robot, pol.pool.P, pol.pool.inner_radii()
    tar = []
    for i, inner in [(i, False) for i in range(P)] + [(i, True) for i in sorted(radii)]:
        t = np.empty((0, 3))
        while len(t) < per_network:  # a few lie below the floor, outside the task space
            more, _ = sample_targets(robot, P, i, 8 * per_network, rng, radii[i] if inner else None)
            ok = pol.in_task_space(more)
            if i in radii and not inner:  # the partition's own actor: outside the band
                ok &= np.hypot(more[:, 0], more[:, 1]) >= radii[i]
            t = np.concatenate([t, more[ok]])
        tar.append(t[:per_network])
    tar = np.concatenate(tar)
    return tar, robot.sample_q(len(tar), rng)


@needs_cc
@pytest.mark.parametrize(
    "name, clips",  # clips: some DRV90L outputs lie past the joint limits (no Panda one does)
    [("drv90l-8KiB-fp32-ppo-P512", True), ("panda-32KiB-fp32-ppo-P128", False)],
)
def test_pool_example_computes_what_pool_policy_predicts(tmp_path, name, clips):
    """cpp/examples/pool_example.c on a shipped pool's header (star export --pool), for
    targets in every partition and every inner actor's band, each from its own current
    joints, prints the network the pool's selector picks, the joints
    star.PoolPolicy(pool, "int16").predict gives, bit for bit (as float), and the
    distance its kinematics put the end effector at: the example builds the state
    [q_cur, p_cur, p_tar, d] from the joints with the header's star_fk as PoolPolicy does
    with robot.fk (for P = 128 partitions the first layer reads all of it)."""
    from star.cli import main
    from star.deploy.policy import PoolPolicy

    pol = PoolPolicy.load(name, "int16")
    robot, pool = pol.robot, pol.pool
    # what a pip user runs: the example and the pool's header into one folder
    assert main(["example", "c", "--pool", name, "-o", str(tmp_path)]) == 0
    src, exe = tmp_path / "pool_example.c", tmp_path / "pool_example"
    assert src.read_bytes() == example_path().read_bytes()
    assert f"weight pool {name}" in (tmp_path / "star_pool.h").read_text()
    cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
    res = subprocess.run(cmd + [str(src), "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    tar, q_cur = pool_tasks(pol, 2, np.random.default_rng(31))
    lines = "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in np.c_[tar, q_cur])
    out = subprocess.run([str(exe)], input=lines, capture_output=True, text=True, check=True)
    got = np.array([row.split() for row in out.stdout.splitlines()], dtype=np.float64)
    assert got.shape == (len(tar), 1 + robot.dof + 1)
    k, d = got[:, 0].astype(np.int64), got[:, -1]
    q = got[:, 1:-1].astype(np.float32).astype(np.float64)  # the floats printed (%.9g)
    # the network: the pool's key, partition i or P + i for its inner actor
    key = np.atleast_1d(pool.select(tar))
    assert np.array_equal(k, key)
    assert set(k) == set(pool.finished_keys())  # every network of the pool
    want = pol.predict(tar, q_cur)
    assert np.array_equal(q.astype(np.float32), want.astype(np.float32))  # bit for bit
    assert np.abs(q - want).max() < 2e-7  # float32 rounding of the clipped joint limits
    lo, hi = robot.joint_limits
    assert np.any((want == lo) | (want == hi)) == clips  # the clipping exercised
    # the distance: the kinematics of the joints printed, and PoolPolicy.reach's first
    dist = np.linalg.norm(robot.fk(q) - tar, axis=1)
    np.testing.assert_allclose(d, dist, rtol=1e-8, atol=1e-12)
    _, d1, _ = pol.reach(tar, q_cur, max_inferences=1)
    assert np.abs(d - d1).max() < 1e-6
    # one task from the arguments prints its line; bad input is refused
    args = lines.splitlines()[0].split()
    one = subprocess.run([str(exe), *args], capture_output=True, text=True, check=True)
    assert one.stdout == out.stdout.splitlines(keepends=True)[0]
    for bad, rc in ((args[:-1], 2), (["nan", *args[1:]], 1), ([*args[:-1], "x"], 2)):
        assert subprocess.run([str(exe), *bad], capture_output=True).returncode == rc
    bad_line = subprocess.run([str(exe)], input="1 2 3\n", capture_output=True, text=True)
    assert bad_line.returncode == 2 and "line 1" in bad_line.stderr


def test_star_example_writes_the_c_example(tmp_path, capsys):
    """`star example c -o DIR` writes the shipped example (star/examples/, or the source
    tree's cpp/examples/) and says how to build it; a file as DIR is one line."""
    from star.cli import main

    assert main(["example", "c", "-o", str(tmp_path / "app")]) == 0
    assert (tmp_path / "app" / "pool_example.c").read_bytes() == example_path().read_bytes()
    assert not (tmp_path / "app" / "star_pool.h").exists()  # no --pool: no header
    out = capsys.readouterr().out
    assert "cc -std=c99" in out and "star export --pool" in out
    (tmp_path / "f").write_text("")
    assert main(["example", "c", "-o", str(tmp_path / "f")]) == 2
    assert "not a folder" in capsys.readouterr().err


@needs_cc
@pytest.mark.parametrize("arm", ["panda", "drv90l", "ur5e"])
def test_header_kinematics_are_the_robots(tmp_path, arm):
    """A pool header's star_fk is robot.fk (double, to rounding) over the joint space."""
    from star.kinematics.robots import load_robot

    robot = load_robot(arm)
    rng = np.random.default_rng(8)
    c = robot._chain
    net = make_net(rng, [robot.dof + 7, 4, robot.dof])
    text = render_header(net, kinematics=(c.rot, c.trans, c.tip), joint_limits=robot.joint_limits)
    assert "#include <math.h> /* cos, sin: star_fk */" in text
    with pytest.raises(ValueError, match="kinematics must be"):
        render_header(net, kinematics=(c.rot[1:], c.trans, c.tip))
    (tmp_path / "net.h").write_text(text)
    (tmp_path / "fk.c").write_text(
        '#include <stdio.h>\n#include "net.h"\nint main(void) {\n'
        "    double q[STAR_OUTPUT_DIM], p[3];\n"
        "    while (fread(q, sizeof q[0], STAR_OUTPUT_DIM, stdin) == STAR_OUTPUT_DIM) {\n"
        "        star_fk(q, p);\n        fwrite(p, sizeof p[0], 3, stdout);\n    }\n"
        "    return 0;\n}\n"
    )
    cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
    res = subprocess.run(cmd + [str(tmp_path / "fk.c"), "-o", str(tmp_path / "fk"), "-lm"])
    assert res.returncode == 0
    q = np.concatenate([robot.sample_q(20000, rng), rng.uniform(-7, 7, (1000, robot.dof))])
    out = subprocess.run([str(tmp_path / "fk")], input=q.tobytes(), capture_output=True)
    p = np.frombuffer(out.stdout, np.float64).reshape(len(q), 3)
    assert np.abs(p - robot.fk(q)).max() < 1e-14  # m


@needs_cc
@pytest.mark.parametrize("lang", ["c", "c++"])
def test_engine_file_compiles_on_its_own(tmp_path, lang):
    """cpp/embedded/star_engine.c, the code of every header, with its stand-in data:
    strict C99 (and C++) with -Werror."""
    path = engine_path()
    assert path.name == "star_engine.c" and path.parent.name == "embedded"
    if lang == "c":
        cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
    else:
        cmd = [CXX, "-x", "c++", "-std=c++17", "-Wall", "-Wextra", "-Werror", "-pedantic"]
    res = subprocess.run(
        cmd + ["-c", str(path), "-o", str(tmp_path / "engine.o")], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr


def test_header_is_the_engine_file_with_the_data(tmp_path):
    """Every section of the engine file is in a pool header, verbatim but for the prefix;
    no star_ / STAR_ symbol is left under another prefix; a broken file is refused."""
    import re

    rng = np.random.default_rng(3)
    nets = [make_net(rng, [14, 6, 7]) for _ in range(3)]
    chain = (np.tile(np.eye(3), (7, 1, 1)), np.zeros((7, 3)), np.ones(3))
    text = render_header(
        nets,
        prefix="Arm1",
        partitions=2,
        inner=[(0, 0.2)],
        joint_limits=([-1] * 7, [1] * 7),
        kinematics=chain,
    )
    sections = engine_sections()
    assert set(sections) == set(ENGINE_SECTIONS)
    for name in ENGINE_SECTIONS:
        if name in ("single", "stream"):
            continue  # a single-network header's, a streamed header's
        code = re.sub(r"\bstar_", "arm1_", re.sub(r"\bSTAR_", "ARM1_", sections[name]))
        assert code in text, name
    assert re.search(r"\b(star|STAR)_", text.split("*/", 1)[1]) is None  # after the banner
    single = render_header(nets[0], prefix="Arm1")
    assert sections["single"].replace("star_", "arm1_") in single
    bad = tmp_path / "engine.c"
    bad.write_text(engine_path().read_text().replace("// export: end\n", "", 1))
    with pytest.raises(ValueError, match="no end|missing"):
        engine_sections(bad)


@needs_cc
def test_tanh_coefficients_have_one_source(tmp_path):
    """The header's tanh table is the C++ core's (the one literal, which the NumPy
    reference reads too), the engine file types none, and the header's tanh unit is the
    core's on all 65536 inputs."""
    text = render_header(make_net(np.random.default_rng(4), [3, 5, 1]))
    table = text.split("star_tanh_coef[5][16] STAR_WEIGHTS_ATTR = {", 1)[1].split("};", 1)[0]
    got = np.array([int(v) for v in table.replace("{", " ").replace("}", " ").split(",")])
    assert np.array_equal(got.reshape(5, 16), _core.tanh_coefficients())
    assert "30799" not in engine_path().read_text()  # C1 of segment 0: no copy there
    (tmp_path / "net.h").write_text(text)
    src = tmp_path / "tanh.c"
    src.write_text(
        '#include "net.h"\n#include <stdio.h>\n'
        "int main(void) {\n    int32_t z;\n"
        "    for (z = -32768; z <= 32767; ++z) {\n"
        "        const int16_t y = star_tanh_q15((int16_t)z);\n"
        "        fwrite(&y, sizeof y, 1, stdout);\n    }\n    return 0;\n}\n"
    )
    cmd = [CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
    res = subprocess.run(cmd + [str(src), "-o", str(tmp_path / "tanh")], capture_output=True)
    assert res.returncode == 0, res.stderr
    out = subprocess.run([str(tmp_path / "tanh")], capture_output=True, check=True).stdout
    z = np.arange(-32768, 32768).astype(np.int16)
    assert np.array_equal(np.frombuffer(out, np.int16), _core.tanh_q15(z))


@pytest.mark.parametrize("partition", ["999", "-1", "512"])
def test_export_names_the_partition_range(partition, tmp_path, capsys):
    from star.cli import main

    out = tmp_path / "x.h"
    args = ["export", "--pool", "drv90l-8KiB-fp32-ppo-P512", "--partition", partition]
    assert main([*args, "--header", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--partition {partition}: the pool has partitions 0 to 511" in err
    assert "inner actor for" not in err and not out.exists()
