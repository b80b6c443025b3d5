"""The H-infinity norm of a linear model, by a frequency sweep refined near its peak."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["frequency_response", "hinf_norm", "sigma_max"]


def sigma_max(A, B, C, D, omega: float) -> tuple[float, np.ndarray]:
    """The largest singular value of G(j omega) = C (j omega I - A)^-1 B + D, and its
    input direction (the right singular vector, complex: amplitudes and phases)."""
    n = A.shape[0]
    G = C @ np.linalg.solve(1j * omega * np.eye(n) - A, B) + D
    _, s, vh = np.linalg.svd(G)
    return float(s[0]), vh[0].conj()


def frequency_response(A, B, C, D, omegas) -> np.ndarray:
    """sigma_max(G(j omega)) at each omega (rad/s)."""
    return np.array([sigma_max(A, B, C, D, w)[0] for w in omegas])


def hinf_norm(A, B, C, D, omega_range=(1e-3, 1e5), points: int = 400) -> tuple[float, float]:
    """(||G||_inf, the peak's omega in rad/s) of a stable model; (inf, nan) if unstable.

    A log-spaced sweep finds the peak's neighbourhood; a golden-section search on
    log omega between its neighbours refines it (the peak of a rational response
    is smooth there). omega = 0 (the DC gain) is checked too.
    """
    if np.max(np.linalg.eigvals(A).real) >= 0.0:
        return math.inf, math.nan
    omegas = np.geomspace(*omega_range, points)
    values = frequency_response(A, B, C, D, omegas)
    dc = sigma_max(A, B, C, D, 0.0)[0]
    i = int(np.argmax(values))
    lo, hi = math.log(omegas[max(i - 1, 0)]), math.log(omegas[min(i + 1, points - 1)])
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    fa, fb = (sigma_max(A, B, C, D, math.exp(x))[0] for x in (a, b))
    for _ in range(40):
        if fa > fb:
            hi, b, fb = b, a, fa
            a = hi - ratio * (hi - lo)
            fa = sigma_max(A, B, C, D, math.exp(a))[0]
        else:
            lo, a, fa = a, b, fb
            b = lo + ratio * (hi - lo)
            fb = sigma_max(A, B, C, D, math.exp(b))[0]
    best, at = max((values[i], omegas[i]), (fa, math.exp(a)), (fb, math.exp(b)))
    if dc >= best:
        return dc, 0.0
    return float(best), float(at)
