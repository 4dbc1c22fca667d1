"""Cases for stream_driver.c and the check of its answers against star._core.

    python cpp/embedded/cross_cases.py make POOL DIR [--per-key N] [--targets N]
        writes DIR/star_stream.h and DIR/pool.bin (star export --pool POOL --blob), the
        cases DIR/cases.bin and what star._core and the pool's selector answer for them
        (DIR/expect.npz)
    python cpp/embedded/cross_cases.py check DIR OUT
        compares a driver's answers (OUT) with DIR/expect.npz: exit 1 on any difference

The targets: uniform in a box around the arm (m), the pool's own evaluation-style
targets (every partition's sector and every inner actor's band), points exactly on every
sector boundary and one ulp either side, points on every inner actor's circle, the z
axis, signed zeros, tiny and huge coordinates. The inferences: every network of the pool
(keys sorted: one load per key), on random int16 inputs and the extremes.
Used by tests/test_embedded.py and cpp/embedded/ci_cross.sh.
"""

from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path

import numpy as np


def boundary_targets(P: int, radii: dict[int, float], rng: np.random.Generator) -> np.ndarray:
    """Points on every sector boundary (exactly, and one ulp either side) and on every inner
    actor's circle, the z axis and other edge cases."""
    from star.kinematics.task_space import sector_directions

    d = sector_directions(P).astype(np.float64) / 2.0**52  # exact: |s|, |c| <= 2^52
    pts = []
    for r in (0.3, 1e-7, 1.0):
        b = np.c_[d * r, np.full(P, 0.2)]
        pts += [b, np.nextafter(b, np.inf), np.nextafter(b, -np.inf)]
    for i, r in radii.items():  # on the circle (to rounding) inside partition i
        a = 2 * np.pi * (i + rng.uniform(0.05, 0.95, 64)) / P
        c = np.c_[r * np.sin(a), r * np.cos(a), np.full(64, 0.1)]
        pts += [c, np.nextafter(c, 0), np.nextafter(c, 1)]
    pts.append(
        np.array(
            [
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 0.5],
                [-0.0, -0.0, 0.5],
                [-1e-300, 1.0, 0.0],
                [1e-300, -1.0, 0.0],
                [5e-324, 5e-324, 0.0],
                [-1e300, 1e300, 0.0],
                [0.0, -1.0, 0.0],
            ]
        )
    )
    return np.concatenate(pts)


def make(pool_name: str, out: Path, per_key: int, n_targets: int, seed: int = 0) -> None:
    from star.catalog import resolve_pool
    from star.cli import main
    from star.kinematics.task_space import sample_targets
    from star.pool import WeightPool

    out.mkdir(parents=True, exist_ok=True)
    header, blob = out / "star_stream.h", out / "pool.bin"
    if main(["export", "--pool", pool_name, "--header", str(header), "--blob", str(blob)]) != 0:
        raise SystemExit(f"star export --pool {pool_name} failed")
    from star.cli.export import _pool_networks

    path = resolve_pool(pool_name)
    nets, P, _, robot, inner = _pool_networks(path, None, None)
    assert P is not None
    pool = WeightPool.load(path, check_model=False)
    keys = pool.finished_keys()
    radii = dict(inner)
    rng = np.random.default_rng(seed)
    tar = [rng.uniform(-1.2, 1.2, (n_targets, 3))]
    for i in rng.choice(P, size=min(P, 64), replace=False):  # evaluation-style targets
        tar.append(sample_targets(robot, P, int(i), 4, rng)[0])
    for i, r in radii.items():
        tar.append(sample_targets(robot, P, i, 4, rng, r)[0])
    tar.append(boundary_targets(P, radii, rng))
    xyz = np.ascontiguousarray(np.concatenate(tar), dtype=np.float64)
    want_key = np.atleast_1d(pool.select(xyz)).astype(np.int32)
    from star import _core

    want_part = _core.partition_of(xyz, P).astype(np.int32)
    dim = nets[0].input_dim
    xs, ks, ys = [], [], []
    for key, net in zip(keys, nets, strict=True):
        x = rng.integers(-32768, 32768, (per_key, dim)).astype(np.int16)
        x[0], x[-1] = 32767, -32768
        xs.append(x)
        ks.append(np.full(per_key, key, np.int32))
        ys.append(net.to_core().forward_q(x))
    x, k, y = np.concatenate(xs), np.concatenate(ks), np.concatenate(ys)
    with open(out / "cases.bin", "wb") as f:
        f.write(struct.pack("<I", len(xyz)) + xyz.astype("<f8").tobytes())
        f.write(struct.pack("<I", len(k)))
        rec = np.zeros(len(k), dtype=[("k", "<i4"), ("x", "<i2", (dim,))])
        rec["k"], rec["x"] = k, x
        f.write(rec.tobytes())
    np.savez(out / "expect.npz", key=want_key, part=want_part, y=y, dim_out=y.shape[1])
    print(
        f"{pool_name}: {len(xyz)} targets, {len(k)} inferences over {len(keys)} networks, "
        f"blob {blob.stat().st_size} bytes -> {out}"
    )


def check(out_dir: Path, answers: Path) -> int:
    e = np.load(out_dir / "expect.npz")
    n, m, d = len(e["key"]), len(e["y"]), int(e["dim_out"])
    raw = answers.read_bytes()
    want = 8 * n + m * (4 + 2 * d)
    if len(raw) != want:
        print(f"answers: {len(raw)} bytes, want {want}")
        return 1
    sel = np.frombuffer(raw[: 8 * n], "<i4").reshape(n, 2)
    rec = np.frombuffer(raw[8 * n :], dtype=[("s", "<i4"), ("y", "<i2", (d,))])
    bad_key = int(np.count_nonzero(sel[:, 0] != e["key"]))
    bad_part = int(np.count_nonzero(sel[:, 1] != e["part"]))
    bad_status = int(np.count_nonzero(rec["s"] != 0))
    bad_y = int(np.count_nonzero(np.any(rec["y"] != e["y"], axis=1)))
    print(
        f"selections {n}: {bad_key} keys and {bad_part} partitions differ; inferences {m}: "
        f"{bad_status} failed loads, {bad_y} outputs differ from star._core"
    )
    return 0 if bad_key == bad_part == bad_status == bad_y == 0 else 1


def _main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    mk = sub.add_parser("make")
    mk.add_argument("pool")
    mk.add_argument("dir", type=Path)
    mk.add_argument("--per-key", type=int, default=4)
    mk.add_argument("--targets", type=int, default=2000)
    ck = sub.add_parser("check")
    ck.add_argument("dir", type=Path)
    ck.add_argument("answers", type=Path)
    a = ap.parse_args(argv)
    if a.cmd == "make":
        make(a.pool, a.dir, a.per_key, a.targets)
        return 0
    return check(a.dir, a.answers)


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
