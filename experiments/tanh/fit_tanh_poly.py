"""How the hardware tanh's coefficients (cpp/include/star/tanh_unit.hpp) were found.

The unit (docs/fixed_point.md, "The tanh unit"): a = min(|z|, 32767) of a Q3.12 input,
segment s = a >> 11 (16 segments of 2048 codes, 0.5 wide), t = ((a & 2047) << 5) - 2^15
(the place in the segment, Q0.15 in [-1, 1)), then a degree-4 Horner evaluation in int16
with the rounding multiply m(x, y) = (x y + 2^14) >> 15 (vpmulhrsw):

    p = C4[s];  p = C3[s] + m(t, p);  p = C2[s] + m(t, p);  p = C1[s] + m(t, p)
    y = C0[s] + (m(t, p) >> 2)                            tanh_q15(z) = sign(z) y

For each segment: a minimax fit in float (Lawson's iteratively reweighted least squares),
scaled (C1..C4 carry 2 extra bits), rounded, then every integer set within a box around it
is evaluated exactly on all 2048 inputs; kept are those whose intermediate sums fit int16
and whose output is monotone. A dynamic programme then picks one set per segment so the
whole unit is monotone across segment ends too, minimising the maximum error against
float64 tanh of the exact input value. Segments from x = 5.5 on are the constant 32767.

    python experiments/tanh/fit_tanh_poly.py      (about 15 minutes on one core)

It printed a maximum error of 1.076 LSB of Q0.15 and the table in tanh_unit.hpp. The
least-squares fits go through the BLAS, so another machine could round a start point
differently; tests/test_quantize.py checks the shipped table's properties, not this run.
"""

from __future__ import annotations

import itertools

import numpy as np

SEG_CODES, DEG, EXTRA_BITS = 2048, 4, 2
BOX = [range(-3, 4), range(-8, 9), range(-8, 9), range(-6, 7), range(-4, 5)]


def mulhrs(x: np.ndarray, y: np.ndarray | int) -> np.ndarray:
    return (x * y + (1 << 14)) >> 15


def evaluate(c: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, bool]:
    """The unit's output for one segment's coefficients c at places t; whether sums fit int16."""
    p = np.full_like(t, c[DEG])
    fits = True
    for k in range(DEG - 1, 0, -1):
        p = c[k] + mulhrs(t, p)
        fits &= bool((np.abs(p) <= 32767).all())
    return c[0] + (mulhrs(t, p) >> EXTRA_BITS), fits


def minimax_start(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    tau = t / 32768.0
    V = np.vander(tau, DEG + 1, increasing=True)
    w = np.ones_like(f)
    for _ in range(300):  # Lawson: reweight by the residual until the worst error levels out
        d, *_ = np.linalg.lstsq(V * np.sqrt(w)[:, None], f * np.sqrt(w), rcond=None)
        w = w * (np.abs(V @ d - f) + 1e-9)
        w /= w.sum()
    return np.round(np.concatenate([[d[0]], d[1:] * 2**EXTRA_BITS])).astype(np.int64)


def candidates(s: int, keep: int = 200) -> list[tuple[float, tuple[int, ...], int, int]]:
    """(max error in LSB, coefficients, first output, last output), best first."""
    a = np.minimum(np.arange(s * SEG_CODES, (s + 1) * SEG_CODES, dtype=np.int64), 32767)
    t = ((a - s * SEG_CODES) << 5) - 32768
    f = np.tanh(a / 4096.0) * 32768
    if f.min() >= 32766.5:
        return [(float(np.abs(32767 - f).max()), (32767, 0, 0, 0, 0), 32767, 32767)]
    base = minimax_start(t, f)
    found = []
    for step in itertools.product(*BOX):
        c = base + np.array(step)
        y, fits = evaluate(c, t)
        if fits and y.max() <= 32767 and not (np.diff(y) < 0).any():
            found.append(
                (float(np.abs(y - f).max()), tuple(int(v) for v in c), int(y[0]), int(y[-1]))
            )
    found.sort()
    return found[:keep]


def main() -> None:
    cands = []
    for s in range(32768 // SEG_CODES):
        cands.append(candidates(s))
        print(f"segment {s}: best {cands[-1][0][0]:.3f} LSB {cands[-1][0][1]}", flush=True)
    # best[j] = (max error so far, path) ending with candidate j of the current segment
    best = {j: (c[0], [j]) for j, c in enumerate(cands[0])}
    for s in range(1, len(cands)):
        nxt = {}
        for j, c in enumerate(cands[s]):
            ok = [
                (max(e, c[0]), path) for i, (e, path) in best.items() if cands[s - 1][i][3] <= c[2]
            ]
            if ok:
                e, path = min(ok, key=lambda v: v[0])
                nxt[j] = (e, path + [j])
        best = nxt
    err, path = min(best.values(), key=lambda v: v[0])
    table = [cands[s][j][1] for s, j in enumerate(path)]
    print(f"maximum error {err:.3f} LSB of Q0.15")
    for k in range(DEG + 1):
        print(f"C{k}:", ", ".join(str(c[k]) for c in table))


if __name__ == "__main__":
    main()
