"""How the fp32 kernels' tanh coefficients (cpp/include/star/fp32_kernels.hpp, tanh_ps) were
found: tanh(x) ~ c P(c^2) / Q(c^2), c = x clamped to [-8.5, 8.5], P of degree 5 and Q of
degree 3 in c^2 (Q(0) = 1), a rational minimax fit in float64 on [0, 8.5].

The fit is the linearised one of Loeb / Sanathanan-Koerner (least squares of N - f D,
weighted by the previous 1 / D) with Lawson's reweighting towards the minimax, in the scaled
variable u = (x / 8.5)^2 for conditioning; the coefficients are then converted to powers of
x^2 and rounded to float32.

    python experiments/tanh/fit_tanh_f32.py

It printed a float64 error of 3.1e-8 and, evaluated in float32 without FMA, 3.3e-7; the C++
kernel (with FMA) measures 2.98e-7 over [-20, 20] (star_core_tests prints it).
"""

from __future__ import annotations

import numpy as np

NP, NQ, X = 6, 4, 8.5


def fit() -> tuple[np.ndarray, np.ndarray, float]:
    t = np.cos(np.linspace(np.pi, 0, 60001))
    x = (t + 1) / 2 * X  # Chebyshev-clustered samples of [0, X]
    f, u = np.tanh(x), (x / X) ** 2
    A = np.concatenate(
        [
            np.stack([x * u**k for k in range(NP)], 1),
            np.stack([-f * u**k for k in range(1, NQ)], 1),
        ],
        1,
    )
    D, w, best = np.ones_like(x), np.ones_like(x), None
    for _ in range(300):
        W = np.sqrt(w) / D
        c, *_ = np.linalg.lstsq(A * W[:, None], f * W, rcond=None)
        p, q = c[:NP], np.concatenate([[1.0], c[NP:]])
        D = np.polyval(q[::-1], u)
        e = x * np.polyval(p[::-1], u) / D - f
        if best is None or np.abs(e).max() < best[2]:
            best = (p.copy(), q.copy(), float(np.abs(e).max()))
        w = w * (np.abs(e) + 1e-15)
        w /= w.sum()
    p, q, err = best
    scale = np.array([X ** (-2 * k) for k in range(max(NP, NQ))])
    return (p * scale[:NP]).astype(np.float32), (q * scale[:NQ]).astype(np.float32), err


def float32_error(p: np.ndarray, q: np.ndarray) -> float:
    x = np.linspace(0, 12, 3_000_001).astype(np.float32)
    c = np.minimum(x, np.float32(X))
    z = c * c
    P, Q = p[-1], q[-1]
    for k in range(NP - 2, -1, -1):
        P = P * z + p[k]
    for k in range(NQ - 2, -1, -1):
        Q = Q * z + q[k]
    return float(np.abs((c * P / Q).astype(np.float64) - np.tanh(x.astype(np.float64))).max())


def main() -> None:
    p, q, err = fit()
    print(f"float64 error {err:.2e}; float32 (no FMA) {float32_error(p, q):.2e}")
    print("P:", ", ".join(repr(float(v)) for v in p))
    print("Q:", ", ".join(repr(float(v)) for v in q))


if __name__ == "__main__":
    main()
