"""Study of the literal III.C law (controller "paper_robust") over c22, k3, eps1, eps2.

    python scripts/paper_robust_study.py --out DIR [--quick] [--workers 2] [--max-wall 60]
        [--c22 150 600 ...] [--k3 ...] [--eps1 ...] [--eps2 ...] [--no-engine-check]
        [--points C22,K3,EPS1,EPS2 ...] [--log-period 1e-3] [--accuracy 1e-4]
    python scripts/paper_robust_study.py --out DIR --from-json STUDY.json   # no simulation

Without lists the grid is `GRID` (256 points); --quick runs `DIVERGING_POINT` and
`RUNNING_POINT` only. Every grid point (the full product of the four lists, or the
--points) is run on the paper's
five plants (`scenario.PAPER_CASES`) with `engine: fused`, one run per plant;
all the other constants are those of `BacksteppingConstants.paper_robust_defaults()`
(c11, d1, d2, k1, k2, lam, alphas, ...). Each run has a wall-clock bound
(`Scenario.max_wall_s = --max-wall`). A run is classified as

    settled    reached t_end, and over its last 0.5 s the link error stayed within
               0.05 rad (`SETTLE_TOL`),
    unsettled  reached t_end but did not settle (a bounded, large oscillation),
    diverged   the divergence monitor stopped it (|state| > 1e3 or NaN); its text says when,
    budget     the wall-clock budget stopped it (NOT a divergence),
    failed     the integrator raised (the error text is kept).

A run that reaches t_end ("ran": settled or unsettled) has the metrics of
`experiment.evaluate`. A point is stable when all five plants settle.

Along every run the script also evaluates the bounding condition of III.C
(`bound_terms`): ||Delta1|| / rho1 and ||Delta2|| / (rho2 J_max / J), on the
log (--log-period), in the motion [0, 2.3) s, in the pulse window [2.3, 2.4) s and after
it [2.4, t_end]; > 1 means the bound does not hold there.

It then picks the "selected" point by the rule (`select`, `eligible`): among
the points that settle on all five plants with 0 oscillations in every case,
keep ||Delta1|| <= rho1 / 1.25 and ||Delta2|| <= rho2 / 1.25 outside the pulse
window on every plant, and whose grid neighbours all settle, the smallest
worst-case peak torque (ties: smaller worst-case RMS error). Unless
--no-engine-check, the selected point and `DIVERGING_POINT` are re-run with the
default engine (`engine: auto`, the modular diagram) and compared.

Writes DIR/paper_robust_study.json (every run), DIR/paper_robust_study.md (one
row per point, the selected point's five cases, the engine check) and
DIR/paper_robust_study.png (the stability region over the grid and the
worst-case peak torque where all five cases settle). docs/paper_robust.md has the results.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.analysis.metrics import METRIC_NAMES
from fjr_drake.laws.backstepping import (
    BacksteppingConstants,
    HinfGain,
    fictitious_control,
    robust_uf2,
)
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.jet import deriv1, jet_array, value
from fjr_drake.model.params import ArmParams
from fjr_drake.output.jsonio import jsonable
from fjr_drake.scenario.scenario import PAPER_CASES, Scenario
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.results import SimResult
from fjr_drake.sim.simulate import simulate

GRID = {
    "c22": (150.0, 600.0, 2000.0, 6000.0),
    "k3": (10.0, 300.0, 1000.0, 3000.0),
    "eps1": (1e-7, 1e-6, 1e-5, 1e-4),
    "eps2": (0.03, 0.1, 0.3, 1.0),
}
KNOBS = ("c22", "k3", "eps1", "eps2")
#: The test points of docs/paper_robust.md: the old defaults diverge in every case within 0.1 s;
#: the selected point (`paper_robust_defaults`) settles in every case.
DIVERGING_POINT = {"c22": 150.0, "k3": 10.0, "eps1": 1e-6, "eps2": 0.1}
RUNNING_POINT = {"c22": 300.0, "k3": 3000.0, "eps1": 4e-6, "eps2": 0.3}
#: --quick: those two points only.
QUICK_POINTS = (DIVERGING_POINT, RUNNING_POINT)
#: The selection's bound margin: rho >= BOUND_MARGIN ||Delta|| outside the pulse window.
BOUND_MARGIN = 1.25
METRICS = (*METRIC_NAMES, "l2_gain")
T_PULSE, T_AFTER = 2.3, 2.4  # s: the pulse window [2.3, 2.4) (pulse 10 ms + 90 ms)
SETTLE_WINDOW, SETTLE_TOL = 0.5, 0.05  # s, rad: "settled" (as in `fjr rates`)
RAN = ("settled", "unsettled")


# --------------------------------------------------------------------------- #
# The bounding condition of III.C along a logged run
# --------------------------------------------------------------------------- #


def _n(v):
    return np.sqrt(v[0] ** 2 + v[1] ** 2)


def bound_terms(
    result: SimResult, gain: HinfGain, c: BacksteppingConstants, nominal: ArmParams | None = None
) -> dict[str, np.ndarray]:
    """The terms of (20) along a logged run of the literal law, per sample.

    Derivatives are taken along the TRUE plant (the run's own closed loop):
    the link acceleration is (13) with the true parameters and the logged
    disturbance, so d/dt u_f1 and d/dt u_f2 are the exact time derivatives of
    the controller's u_f1 and (robust) u_f2 along the logged trajectory.
    With B2 = M^-1 K of the true plant (the coefficient of e1 in ds/dt),

        Delta1 = alpha1 e1 + 2 c_E B2^T P s - d/dt u_f1
        Delta2 = alpha2 e2 + e1 - J^-1 K (theta - q) - J^-1 B dtheta - d/dt u_f2

    and d/dt u_f2 = Je (e2 + u_f2 - d/dt u_f1) + Js ds/dt (Je, Js the Jacobians
    of u_f2 in e1 and s); `je_norm` is ||Je||_2, `du_f2_e2` = ||Je e2|| and
    `du_f2_rest` = ||d/dt u_f2 - Je e2||. Returns norms (N,) and the ratios
    r1 = ||Delta1|| / rho1, r2 = ||Delta2|| / (rho2 min(J_max / J)).
    """
    nominal = ArmParams() if nominal is None else nominal
    pt = result.params
    q, th, dq, dth = dyn.split_state(result.x)
    ref = result.reference
    r = [ref[2 * k : 2 * k + 2] for k in range(5)]
    a = dyn.link_acceleration(q, dq, th, pt, result.disturbance)
    ref_jets = (jet_array(r[0], r[1]), jet_array(r[1], r[2]), jet_array(r[2], r[3]))
    c_e = gain.storage_weight(c)
    f = fictitious_control(jet_array(q, dq), jet_array(dq, a), ref_jets, nominal, gain, c.lam, c_e)
    u_f1, du_f1 = value(f.u_f1), deriv1(f.u_f1)
    s, ds = value(f.s), deriv1(f.s)
    e1 = th - u_f1
    de1 = dth - du_f1
    rob = robust_uf2(jet_array(e1, de1), jet_array(s, ds), c)
    u_f2, du_f2 = value(rob), deriv1(rob)
    e2 = dth - u_f2
    # Je e2: the derivative of u_f2 along de1 = e2, ds = 0; Je by unit directions.
    zero = 0.0 * s
    du_f2_e2 = deriv1(robust_uf2(jet_array(e1, e2), jet_array(s, zero), c))
    cols = [
        deriv1(robust_uf2(jet_array(e1, [1.0 + 0 * e1[0], 0 * e1[0]]), jet_array(s, zero), c)),
        deriv1(robust_uf2(jet_array(e1, [0 * e1[0], 1.0 + 0 * e1[0]]), jet_array(s, zero), c)),
    ]
    je = np.array([[cols[0][0], cols[1][0]], [cols[0][1], cols[1][1]]])  # (2, 2, N)
    je_norm = np.linalg.norm(np.moveaxis(je, -1, 0), ord=2, axis=(1, 2))
    k_t, j_t, b_t = dyn.stiffness(pt), dyn.motor_inertia(pt), dyn.damping(pt)
    y = dyn.matvec(dyn.inv2(dyn.mass_matrix(q, pt)), dyn.matvec(gain.P, s))
    coupling = dyn.ew(2.0 * c_e * k_t, y)
    spring = dyn.ew(k_t / j_t, th - q)
    damp = dyn.ew(b_t / j_t, dth)
    delta1 = c.alpha1 * e1 + coupling - du_f1
    delta2 = c.alpha2 * e2 + e1 - spring - damp - du_f2
    nu = c.norm_smoothing
    rho1 = (
        c.c11 * (np.sqrt(_n(e1) ** 2 + nu * nu) - nu)
        + c.d1 * (np.sqrt(_n(s) ** 2 + nu * nu) - nu)
        + c.d2
    )
    rho2 = c.c22 * _n(e2) + c.k1 * _n(th - q) + c.k2 * (dq[0] ** 2 + dq[1] ** 2) + c.k3
    j_ratio = float(np.min(c.j_max_factor * np.asarray(dyn.motor_inertia(nominal)) / j_t))
    return {
        "t": result.t,
        "e1": _n(e1),
        "e2": _n(e2),
        "s": _n(s),
        "ds": _n(ds),
        "du_f1": _n(du_f1),
        "du_f2": _n(du_f2),
        "du_f2_e2": _n(du_f2_e2),
        "du_f2_rest": _n(du_f2 - du_f2_e2),
        "je_norm": je_norm,
        "u_f2": _n(u_f2),
        "coupling": _n(coupling),
        "spring": _n(spring),
        "damping": _n(damp),
        "deflection": _n(th - q),
        "dq": _n(dq),
        "dtheta": _n(dth),
        "delta1": _n(delta1),
        "delta2": _n(delta2),
        "rho1": rho1,
        "rho2": rho2,
        "r1": _n(delta1) / rho1,
        "r2": _n(delta2) / (rho2 * j_ratio),
    }


def windows(t: np.ndarray) -> dict[str, np.ndarray]:
    """Sample masks: motion [0, 2.3), pulse [2.3, 2.4), after [2.4, t_end]."""
    return {
        "motion": t < T_PULSE - 1e-9,
        "pulse": (t >= T_PULSE - 1e-9) & (t < T_AFTER - 1e-9),
        "after": t >= T_AFTER - 1e-9,
    }


def window_max(terms: dict, key: str) -> dict[str, float]:
    out = {}
    for name, mask in windows(terms["t"]).items():
        v = terms[key][mask]
        v = v[np.isfinite(v)]
        out[name] = float(v.max()) if v.size else float("nan")
    return out


# --------------------------------------------------------------------------- #
# One grid point on the five plants
# --------------------------------------------------------------------------- #


def point_constants(point: dict, base: BacksteppingConstants | None = None):
    base = BacksteppingConstants.paper_robust_defaults() if base is None else base
    return replace(base, **{k: float(point[k]) for k in KNOBS})


def finite_prefix(result: SimResult) -> SimResult:
    """The run up to its last finite sample (the stepped fused engine logs a failed arm to
    t_end, NaN after the failure; the measures here read the part that was simulated)."""
    finite = np.all(np.isfinite(result.x), axis=0) & np.all(np.isfinite(result.tau), axis=0)
    n = int(np.argmin(finite)) if not finite.all() else finite.size
    n = max(n, 1)
    return replace(
        result, t=result.t[:n], x=result.x[:, :n], reference=result.reference[:, :n],
        tau=result.tau[:, :n], disturbance=result.disturbance[:, :n],
    )  # fmt: skip


def tail_error(result: SimResult) -> float:
    """max |q - q_d| over the last SETTLE_WINDOW seconds of the run."""
    mask = result.t >= result.t[-1] - SETTLE_WINDOW - 1e-9
    return float(np.max(np.abs(result.q[:, mask] - result.q_desired[:, mask])))


def classify(result: SimResult, t_end: float) -> str:
    if result.ok and result.t[-1] >= t_end - 1e-9:
        return "settled" if tail_error(result) <= SETTLE_TOL else "unsettled"
    text = result.error
    if text.startswith("diverged") or text == "non-finite state":
        return "diverged"
    if "wall-clock budget" in text:
        return "budget"
    return "failed"


def run_case(
    constants, case, engine, max_wall, gain, t_end=4.0, log_period=1e-3, accuracy=None
) -> dict:
    """One plant: simulate, classify, evaluate and check the bound (a plain dict)."""
    sc = Scenario(
        controller="paper_robust",
        name=case,
        plant=PAPER_CASES[case],
        backstepping=constants,
        engine=engine,
        max_wall_s=max_wall,
        t_end=t_end,
        log_period=log_period,
    )
    if accuracy is not None:
        sc.simulator.accuracy = accuracy
    start = time.perf_counter()
    result = finite_prefix(simulate(sc, gain=gain))
    wall = time.perf_counter() - start
    status = classify(result, t_end)
    row = {
        "case": case,
        "engine": engine,
        "status": status,
        "error": result.error,
        "t_reached": float(result.t[-1]),
        "wall_s": wall,
    }
    if status in RAN:
        row["tail_error"] = tail_error(result)
        ev = evaluate(result)
        row.update({k: ev.get(k) for k in METRICS})
        row["oscillations"] = ev.get("oscillations")
        row["targets_met"] = ev.get("targets_met")
        row["target_failures"] = ev.get("target_failures")
    if result.t.size >= 2:
        terms = bound_terms(result, gain, constants)
        row["bound_ratio1"] = window_max(terms, "r1")
        row["bound_ratio2"] = window_max(terms, "r2")
        row["max_du_f2"] = window_max(terms, "du_f2")
        row["max_e2"] = window_max(terms, "e2")
    return row


def run_point(
    point: dict, max_wall: float, engine="fused", t_end=4.0, log_period=1e-3, accuracy=None
) -> dict:
    """Worker: the point on the five plants (picklable in and out)."""
    gain = load_gain(Scenario())
    constants = point_constants(point)
    start = time.perf_counter()
    rows = [
        run_case(constants, case, engine, max_wall, gain, t_end, log_period, accuracy)
        for case in PAPER_CASES
    ]
    return {**point, "engine": engine, "wall_s": time.perf_counter() - start, "cases": rows}


def summarize(record: dict) -> dict:
    rows = record["cases"]
    ran = [r for r in rows if r["status"] in RAN]
    out = {
        "n_ran": len(ran),
        "n_settled": sum(r["status"] == "settled" for r in rows),
        "statuses": {r["case"]: r["status"] for r in rows},
        "first_problem": next((f"{r['case']}: {r['error']}" for r in rows if r["error"]), ""),
    }
    for key in ("rms_error", "final_error", "recovery_time", "oscillations", "peak_torque",
                "torque_variation", "max_error_motion"):  # fmt: skip
        vals = [r.get(key) for r in ran]
        vals = [v for v in vals if isinstance(v, int | float) and math.isfinite(v)]
        out[f"worst_{key}"] = max(vals) if len(vals) == len(ran) and vals else float("nan")
    out["all_ran"] = len(ran) == len(rows)
    out["stable"] = out["n_settled"] == len(rows)
    out["osc_free"] = out["stable"] and out["worst_oscillations"] == 0
    out["targets_met"] = sum(bool(r.get("targets_met")) for r in ran)
    for k in ("bound_ratio1", "bound_ratio2"):
        for w in ("motion", "after"):
            vals = [r[k][w] for r in ran if k in r]
            out[f"{k}_{w}"] = max(vals) if vals else float("nan")
    return out


def neighbours(record: dict, records: list[dict], grid: dict) -> list[dict]:
    """The points one grid step away in one knob (those that exist)."""
    index = {tuple(r[k] for k in KNOBS): r for r in records}
    out = []
    for i, k in enumerate(KNOBS):
        values = sorted(grid[k])
        j = values.index(record[k])
        for jj in (j - 1, j + 1):
            if 0 <= jj < len(values):
                key = [record[kk] for kk in KNOBS]
                key[i] = values[jj]
                if tuple(key) in index:
                    out.append(index[tuple(key)])
    return out


def eligible(record: dict, records: list[dict], grid: dict, margin: float) -> bool:
    """(a) settles on all five plants with 0 oscillations; (b) the bound of (20) holds with
    `margin` outside the pulse window (max ||Delta1||/rho1, ||Delta2||/rho2 <= 1/margin on
    [0, 2.3) and [2.4, 4] s); (c) every grid neighbour settles on all five plants."""
    s = record["summary"]
    if not s["osc_free"]:
        return False
    ratios = [s[f"bound_ratio{i}_{w}"] for i in (1, 2) for w in ("motion", "after")]
    if not all(math.isfinite(r) and r <= 1.0 / margin for r in ratios):
        return False
    return all(n["summary"]["stable"] for n in neighbours(record, records, grid))


def select(records: list[dict], grid: dict, margin: float = BOUND_MARGIN) -> dict | None:
    """The rule: among the `eligible` points, the smallest worst-case peak torque
    (ties: smaller worst-case RMS error)."""
    cands = [r for r in records if eligible(r, records, grid, margin)]
    if not cands:
        return None
    return min(
        cands, key=lambda r: (r["summary"]["worst_peak_torque"], r["summary"]["worst_rms_error"])
    )


# --------------------------------------------------------------------------- #
# Output
# --------------------------------------------------------------------------- #


def _f(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if v == 0:
        return "0"
    return f"{v:.{digits}g}" if abs(v) >= 1e-3 else f"{v:.2e}"


def _status_cell(summary: dict) -> str:
    counts = {}
    for st in summary["statuses"].values():
        counts[st] = counts.get(st, 0) + 1
    return ", ".join(f"{n} {st}" for st, n in sorted(counts.items()))


def markdown(records, selected, engine_check, args, wall) -> str:
    lines = [
        "# paper_robust (III.C as written): study over c22, k3, eps1, eps2",
        "",
        f"Command: `{' '.join(args.command)}`; {len(records)} points x 5 plants, "
        f"engine fused, log {args.log_period:g} s, integrator accuracy "
        f"{args.accuracy if args.accuracy is not None else 1e-4:g}, wall-clock bound "
        f"{args.max_wall:g} s per run; "
        f"total wall {wall:.0f} s.",
        "Other constants: `paper_robust_defaults()` with the four knobs replaced.",
        "settled: reached 4 s with |q - q_d| <= 0.05 rad over the last 0.5 s; ran: reached 4 s",
        "(settled or not). Metric columns: the worst case over the plants that ran.",
        "ratio1/ratio2: max of",
        "||Delta1||/rho1 and ||Delta2||/rho2 over the runs that ran, in the motion [0, 2.3) s and",
        "after the pulse window [2.4, 4] s (on the log); > 1: the bound does not hold there.",
        "Peak torque is the max over the log's samples: a 1 ms log can miss short spikes",
        "(docs/paper_robust.md: at c22 = 6000 the 0.1 ms log shows about twice the 1 ms value).",
        "",
        "| c22 | k3 | eps1 | eps2 | settled | ran | statuses | first failure | RMS err "
        "| max err motion | final err | recovery [s] | osc. | peak tau [N m] | tau var. [N m/s] "
        "| targets met | ratio1 motion/after | ratio2 motion/after | wall [s] |",
        "|" + "---|" * 19,
    ]
    for r in records:
        s = r["summary"]
        lines.append(
            f"| {_f(r['c22'])} | {_f(r['k3'])} | {r['eps1']:g} | {r['eps2']:g} "
            f"| {s['n_settled']}/5 | {s['n_ran']}/5 "
            f"| {_status_cell(s)} | {s['first_problem'] or '-'} | {_f(s['worst_rms_error'])} "
            f"| {_f(s['worst_max_error_motion'])} | {_f(s['worst_final_error'])} "
            f"| {_f(s['worst_recovery_time'])} | {_f(s['worst_oscillations'])} "
            f"| {_f(s['worst_peak_torque'])} | {_f(s['worst_torque_variation'])} "
            f"| {s['targets_met']}/5 "
            f"| {_f(s['bound_ratio1_motion'], 2)} / {_f(s['bound_ratio1_after'], 2)} "
            f"| {_f(s['bound_ratio2_motion'], 2)} / {_f(s['bound_ratio2_after'], 2)} "
            f"| {r['wall_s']:.1f} |"
        )
    lines += ["", "## Selected point", ""]
    if selected is None:
        lines.append("No point meets the selection rule.")
    else:
        lines.append(
            "Rule: among the points that (a) settle on all five plants with 0 oscillations in "
            "every case, (b) keep ||Delta1|| <= rho1 / 1.25 and ||Delta2|| <= rho2 / 1.25 on "
            "[0, 2.3) s and [2.4, 4] s on every plant, (c) whose grid neighbours (one step in "
            "one knob) all settle on all five plants: the smallest worst-case peak torque "
            "(ties: smaller worst-case RMS error)."
        )
        lines.append("")
        lines.append(
            f"c22 = {selected['c22']:g}, k3 = {selected['k3']:g}, eps1 = {selected['eps1']:g}, "
            f"eps2 = {selected['eps2']:g}"
        )
        lines += ["", *case_table(selected["cases"])]
    if engine_check:
        lines += ["", "## Engine check (fused against the default engine, `engine: auto`)", ""]
        for chk in engine_check:
            lines.append(
                f"Point c22 = {chk['c22']:g}, k3 = {chk['k3']:g}, eps1 = {chk['eps1']:g}, "
                f"eps2 = {chk['eps2']:g}:"
            )
            lines += ["", *case_table(chk["fused"]["cases"] + chk["auto"]["cases"]), ""]
    lines.append("")
    return "\n".join(lines)


def case_table(rows) -> list[str]:
    out = [
        "| case | engine | status | t reached [s] | RMS err | max err motion | peak err dist. "
        "| final err | recovery [s] | osc. | peak tau [N m] | tau var. [N m/s] | L2 gain "
        "| targets | wall [s] |",
        "|" + "---|" * 15,
    ]
    for r in rows:
        if r["status"] in RAN:
            verdict = "met" if r.get("targets_met") else "; ".join(r.get("target_failures") or [])
        else:
            verdict = r["error"]
        cells = " | ".join(_f(r.get(k)) for k in METRICS)
        out.append(
            f"| {r['case']} | {r['engine']} | {r['status']} | {r['t_reached']:.4g} | {cells} "
            f"| {verdict} | {r['wall_s']:.1f} |"
        )
    return out


def figure(records, path: Path, grid: dict, selected) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap

    e1s, e2s, c22s, k3s = grid["eps1"], grid["eps2"], grid["c22"], grid["k3"]
    fig, axes = plt.subplots(
        len(e1s), len(e2s), figsize=(max(9.5, 2.6 * len(e2s) + 1.5), 2.3 * len(e1s) + 1.2),
        squeeze=False, sharex=True, sharey=True,
    )  # fmt: skip
    cmap = ListedColormap(["#d7301f", "#fc8d59", "#fdcc8a", "#fef0d9", "#d9f0d3", "#1a9850"])
    norm = BoundaryNorm(np.arange(-0.5, 6.5), cmap.N)
    index = {(r["c22"], r["k3"], r["eps1"], r["eps2"]): r for r in records}
    for i, e1 in enumerate(e1s):
        for j, e2 in enumerate(e2s):
            ax = axes[i][j]
            img = np.full((len(k3s), len(c22s)), np.nan)
            for a, c22 in enumerate(c22s):
                for b, k3 in enumerate(k3s):
                    rec = index.get((c22, k3, e1, e2))
                    if rec is None:
                        continue
                    s = rec["summary"]
                    img[b, a] = s["n_settled"]
                    text = f"{s['n_settled']}"
                    if s["stable"]:
                        text = f"{s['worst_peak_torque']:.0f}"
                        if not s["osc_free"]:
                            text += "*"
                    else:
                        if "unsettled" in s["statuses"].values():
                            text += "u"
                        if "budget" in s["statuses"].values():
                            text += "B"
                    ax.text(a, b, text, ha="center", va="center", fontsize=7)
                    if selected is not None and rec is selected:
                        ax.add_patch(
                            plt.Rectangle((a - 0.5, b - 0.5), 1, 1, fill=False, lw=2, ec="k")
                        )
            im = ax.imshow(img, origin="lower", cmap=cmap, norm=norm, aspect="auto")
            ax.set_xticks(range(len(c22s)), [f"{v:g}" for v in c22s], fontsize=7)
            ax.set_yticks(range(len(k3s)), [f"{v:g}" for v in k3s], fontsize=7)
            if i == 0:
                ax.set_title(f"eps2 = {e2:g} rad/s", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"eps1 = {e1:g}\nk3 [rad/s^2]", fontsize=8)
            if i == len(e1s) - 1:
                ax.set_xlabel("c22 [1/s]", fontsize=8)
    cbar = fig.colorbar(im, ax=axes, ticks=range(6), shrink=0.6)
    cbar.set_label("plants (of 5) that settle by 4 s")
    fig.suptitle(
        "paper_robust: colour = plants that settle; number = worst-case peak torque [N m] when "
        "all 5 settle (* oscillates),\notherwise the count (u: a plant ran to 4 s unsettled, "
        "B: a run hit the wall-clock budget). Framed: the selected point.",
        fontsize=9,
    )
    fig.savefig(path, dpi=130)
    plt.close(fig)


# --------------------------------------------------------------------------- #


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument(
        "--quick", action="store_true", help="the two test points only (DIVERGING_POINT, "
        "RUNNING_POINT), e.g. for a test",
    )  # fmt: skip
    parser.add_argument("--workers", type=int, default=2, help="processes (at most 2 here)")
    parser.add_argument("--max-wall", type=float, default=60.0, help="s, per run")
    for k in KNOBS:
        parser.add_argument(f"--{k}", type=float, nargs="+", default=None)
    parser.add_argument(
        "--points", nargs="+", default=None, metavar="C22,K3,EPS1,EPS2",
        help="explicit points instead of the grid product",
    )  # fmt: skip
    parser.add_argument("--log-period", type=float, default=1e-3, help="s, the metrics' log")
    parser.add_argument(
        "--accuracy", type=float, default=None, help="integrator accuracy (default: 1e-4)"
    )
    parser.add_argument("--no-engine-check", action="store_true")
    parser.add_argument(
        "--from-json", type=Path, default=None, metavar="JSON",
        help="no simulation: rebuild the outputs (selection, table, figure) from a study's JSON",
    )  # fmt: skip
    args = parser.parse_args(argv)
    args.command = ["python", "scripts/paper_robust_study.py", *(sys.argv[1:] if argv is None
                                                                  else argv)]  # fmt: skip
    if args.from_json is not None:
        return rebuild(args)
    grid = dict(GRID)
    for k in KNOBS:
        if getattr(args, k) is not None:
            grid[k] = tuple(getattr(args, k))
    if args.quick or args.points:
        points = [dict(p) for p in QUICK_POINTS] if args.quick else [
            dict(zip(KNOBS, map(float, p.split(",")), strict=True)) for p in args.points
        ]  # fmt: skip
        grid = {k: tuple(sorted({p[k] for p in points})) for k in KNOBS}
    else:
        points = [dict(zip(KNOBS, vals, strict=True)) for vals in itertools.product(
            *(grid[k] for k in KNOBS))]  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    records = []
    workers = max(1, min(args.workers, 2, os.cpu_count() or 1))
    if workers == 1 or len(points) == 1:
        results = (
            run_point(p, args.max_wall, "fused", 4.0, args.log_period, args.accuracy)
            for p in points
        )
        pool = None
    else:
        pool = ProcessPoolExecutor(max_workers=workers)
        n = len(points)
        results = pool.map(
            run_point, points, [args.max_wall] * n, ["fused"] * n, [4.0] * n,
            [args.log_period] * n,
            [args.accuracy] * n,
        )  # fmt: skip
    try:
        for k, rec in enumerate(results, 1):
            rec["summary"] = summarize(rec)
            records.append(rec)
            s = rec["summary"]
            print(
                f"[{k}/{len(points)}] c22={rec['c22']:g} k3={rec['k3']:g} eps1={rec['eps1']:g} "
                f"eps2={rec['eps2']:g}: {_status_cell(s)}; worst peak tau "
                f"{_f(s['worst_peak_torque'])}; {rec['wall_s']:.1f} s",
                flush=True,
            )
    finally:
        if pool is not None:
            pool.shutdown()
    selected = select(records, grid)
    engine_check = []
    if not args.no_engine_check:
        checks = [] if selected is None else [{k: selected[k] for k in KNOBS}]
        checks.append(dict(DIVERGING_POINT))
        for p in checks:
            fused = next((r for r in records if all(r[k] == p[k] for k in KNOBS)), None) or {
                **run_point(p, args.max_wall, "fused", 4.0, args.log_period, args.accuracy)
            }
            auto = run_point(p, args.max_wall, "auto", 4.0, args.log_period, args.accuracy)
            engine_check.append({**p, "fused": fused, "auto": auto})
            for a, b in zip(fused["cases"], auto["cases"], strict=True):
                print(
                    f"engine check {p}: {a['case']}: fused {a['status']} "
                    f"{_f(a.get('peak_torque'))} / auto {b['status']} {_f(b.get('peak_torque'))}",
                    flush=True,
                )
    wall = time.perf_counter() - start
    write_outputs(args, grid, records, selected, engine_check, wall)
    return 0


def write_outputs(args, grid, records, selected, engine_check, wall) -> None:
    payload = {
        "command": " ".join(args.command),
        "grid": grid,
        "log_period": args.log_period,
        "accuracy": args.accuracy,
        "max_wall_s": args.max_wall,
        # the four knobs are replaced per point; the other constants are these
        "base_constants": jsonable(
            {k: v for k, v in vars(BacksteppingConstants.paper_robust_defaults()).items()}
        ),
        "points": records,
        "selected": None if selected is None else {k: selected[k] for k in KNOBS},
        "selected_summary": None if selected is None else selected["summary"],
        "engine_check": [
            {**{k: c[k] for k in KNOBS}, "fused": c["fused"]["cases"], "auto": c["auto"]["cases"]}
            for c in engine_check
        ],
        "wall_s": wall,
    }
    (args.out / "paper_robust_study.json").write_text(json.dumps(jsonable(payload), indent=1))
    (args.out / "paper_robust_study.md").write_text(
        markdown(records, selected, engine_check, args, wall)
    )
    figure(records, args.out / "paper_robust_study.png", grid, selected)
    print(f"wrote {args.out}/paper_robust_study.{{json,md,png}} (study wall {wall:.0f} s)")


def _nan(obj):
    """JSON null back to nan (inside dicts and lists)."""
    if isinstance(obj, dict):
        return {k: _nan(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_nan(v) for v in obj]
    return float("nan") if obj is None else obj


def rebuild(args) -> int:
    """--from-json: the selection, the table and the figure again, without simulating."""
    payload = json.loads(args.from_json.read_text())
    grid = {k: tuple(v) for k, v in payload["grid"].items()}
    records = []
    for rec in payload["points"]:
        rec = dict(rec)
        for row in rec["cases"]:
            for key in ("bound_ratio1", "bound_ratio2", "max_du_f2", "max_e2"):
                if key in row:
                    row[key] = _nan(row[key])
            if row.get("error") is None:
                row["error"] = ""
        rec["summary"] = summarize(rec)
        records.append(rec)
    args.log_period = payload.get("log_period", 1e-3)
    args.accuracy = payload.get("accuracy")
    args.max_wall = payload.get("max_wall_s", args.max_wall)
    if "command" in payload:
        args.command = [payload["command"], "; outputs rebuilt by", *args.command]
    engine_check = [
        {
            **{k: c[k] for k in KNOBS},
            "fused": {"cases": c["fused"]},
            "auto": {"cases": c["auto"]},
        }
        for c in payload.get("engine_check", [])
    ]
    selected = select(records, grid)
    args.out.mkdir(parents=True, exist_ok=True)
    write_outputs(args, grid, records, selected, engine_check, payload.get("wall_s", float("nan")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
