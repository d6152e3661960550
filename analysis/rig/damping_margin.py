"""Spectral radius of the sampled velocity-damping loop v' = -a v(held), command acting D after its
sample (docs/rig.md, "The damping on sampled rates, in closed form").

    python analysis/rig/damping_margin.py
"""

import numpy as np


def spectral_radius(c: float, delay: float) -> float:
    """v_{k+1} = v_k - c ((1 - f) v_{k-m} + f v_{k-m-1}), c = a T_s, delay = D / T_s = m + f."""
    m = int(np.floor(delay))
    f = delay - m
    size = m + 2
    A = np.zeros((size, size))
    A[0, 0] = 1.0
    A[0, m] -= c * (1 - f)
    A[0, m + 1] -= c * f
    for i in range(1, size):
        A[i, i - 1] = 1.0
    return float(max(abs(np.linalg.eigvals(A))))


def main():
    for c, label in ((1.0, "f22 = -200 at 200 Hz"), (1.1, "the same, 10 % lighter arm"), (0.5, "f22 = -100 at 200 Hz")):
        radii = [spectral_radius(c, d) for d in (0.4, 0.8, 1.0, 1.2)]
        critical = next(d for d in np.arange(0.0, 5.0, 0.01) if spectral_radius(c, d) >= 1.0 - 1e-12)
        print(f"a T_s = {c:g} ({label}): radius at D/T_s = 0.4, 0.8, 1.0, 1.2: "
              + ", ".join(f"{r:.3f}" for r in radii) + f"; critical D/T_s = {critical:.2f}")


if __name__ == "__main__":
    main()
