"""Did a run stay where the H-infinity certificate holds? (pure functions of a log)

gamma certifies the link-error subsystem (16) for states inside the box the
vertex LMIs were solved on (`design.spec`: q2 in `q2_range`, |dq_i| <= `dq_max[i]`)
and for the plants inside its mass and stiffness ranges (docs/paper.md R8). A
claim that leans on the certificate is made only for runs that stayed inside:
these functions say whether a logged run did, and how close to the box's edge it
came.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["box_usage", "certificate_fields", "joint_box_usage", "plant_in_design_range"]


def box_usage(q2, dq, q2_range, dq_max) -> dict[str, float]:
    """The largest fraction of each bound of the box that the logged states reached.

    `q2` (N,) rad and `dq` (2, N) rad/s along the run. For the speeds the fraction
    is max |dq_i| / dq_max[i]; for q2 it is the largest distance from the middle
    of `q2_range`, angles taken modulo 2 pi (M and C depend on cos q2 and sin q2
    only), over the half-width; a range of 2 pi or more covers every angle and
    reports 0. Non-finite samples give inf.
    """
    q2 = np.asarray(q2, float)
    dq = np.asarray(dq, float)
    if not (np.all(np.isfinite(q2)) and np.all(np.isfinite(dq))):
        return {"q2": math.inf, "dq1": math.inf, "dq2": math.inf}
    lo, hi = float(q2_range[0]), float(q2_range[1])
    half = 0.5 * (hi - lo)
    if half >= math.pi:
        q2_use = 0.0
    else:
        mid = 0.5 * (lo + hi)
        offset = np.abs((q2 - mid + math.pi) % (2 * math.pi) - math.pi)
        q2_use = (
            float(offset.max() / half) if half > 0 else (0.0 if offset.max() == 0 else math.inf)
        )
    usage = {"q2": q2_use}
    for i, name in enumerate(("dq1", "dq2")):
        peak = float(np.max(np.abs(dq[i])))
        usage[name] = peak / dq_max[i] if dq_max[i] > 0 else (0.0 if peak == 0 else math.inf)
    return usage


def joint_box_usage(q, dq, q_range, dq_max) -> dict[str, float]:
    """`box_usage` for an arm of n joints, whose sampled design holds on a box of every
    joint's angle and speed: {"q": the largest fraction of a joint range's half-width
    reached from its middle, "dq": the largest max |dq_i| / dq_max[i]}."""
    q, dq = np.asarray(q, float), np.asarray(dq, float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        return {"q": math.inf, "dq": math.inf}
    q_range = np.asarray(q_range, float)
    mid, half = q_range.mean(axis=1), 0.5 * (q_range[:, 1] - q_range[:, 0])
    far = np.max(np.abs(q - mid[:, None]), axis=1)
    q_use = max(
        (0.0 if h >= math.pi else (f / h if h > 0 else (0.0 if f == 0 else math.inf)))
        for f, h in zip(far, half, strict=True)
    )
    peaks = np.max(np.abs(dq), axis=1)
    dq_use = max(
        (p / v if v > 0 else (0.0 if p == 0 else math.inf))
        for p, v in zip(peaks, np.asarray(dq_max, float), strict=True)
    )
    return {"q": float(q_use), "dq": float(dq_use)}


def plant_in_design_range(mass: float, stiffness: float, mass_range, stiffness_range) -> bool:
    """Whether the true plant's factors lie in the ranges the design certified."""
    return bool(
        mass_range[0] <= mass <= mass_range[1]
        and stiffness_range[0] <= stiffness <= stiffness_range[1]
    )


def certificate_fields(x, mass: float, stiffness: float, spec) -> dict:
    """The row fields of a run whose logged state is `x` (4n, N): `box_usage`,
    `in_certified_box` (every fraction <= 1) and `plant_certified` (the plant's factors in
    the design's ranges). `spec` is the design's: a `DesignSpec` (the paper's planar arm:
    the box of q2 and the two speeds) or a `SampledSpec` (n joints: every joint's box)."""
    x = np.asarray(x, float)
    n = x.shape[0] // 4
    if hasattr(spec, "q_range"):
        usage = joint_box_usage(x[0:n], x[2 * n : 3 * n], spec.q_range, spec.dq_max)
    else:
        usage = box_usage(x[1], x[4:6], spec.q2_range, spec.dq_max)
    return {
        "box_usage": usage,
        "in_certified_box": all(v <= 1.0 for v in usage.values()),
        "plant_certified": plant_in_design_range(
            mass, stiffness, spec.mass_range, spec.stiffness_range
        ),
    }
