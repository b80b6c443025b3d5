"""The bound rule of III.C for the literal law ("paper_robust"): derived and measured terms.

    python scripts/paper_robust_bounds.py --out DIR [--c22 X --k3 X --eps1 X --eps2 X]
                                          [--margin 1.25] [--log-period 1e-4]

(20) needs rho1 >= ||Delta1|| and rho2 >= ||Delta2|| (J / J_max) along the
closed loop, with (see `paper_robust_study.bound_terms`)

    Delta1 = alpha1 e1 + 2 c_E B2^T P s - d/dt u_f1
    Delta2 = alpha2 e2 + e1 - J^-1 K (theta - q) - J^-1 B dtheta - d/dt u_f2,
    d/dt u_f2 = Je (e2 + u_f2 - d/dt u_f1) + Js ds/dt,

Je, Js the Jacobians of the robust u_f2 in e1 and s. Hence, term by term,

    rho1: c11 >= alpha1,  d1 ||s|| >= ||2 c_E B2^T P s||,  d2 >= ||d/dt u_f1||
    rho2: c22 >= alpha2 + ||Je||,  k1 >= max k / J,
          k3 + k2 ||dq||^2 >= R := ||e1|| + ||J^-1 B dtheta|| + ||d/dt u_f2 - Je e2||.

What the model gives (derived; printed by `derived_bounds`): alpha1, alpha2;
max ||2 c_E B2^T P|| over q2 and the five plants; k_max / J_min; b_max / J_min;
||Je|| <= 0.84 eps1^(-1/3) (d1 ||s|| + d2) + (4/3) c11 and ||Js|| <= d1.
What must be measured along the law's own runs (the five plants, 0.1 ms
log): ||d/dt u_f1||, ||s||, ||Je||, R, ||d/dt u_f2||, in the motion
[0, 2.3) s, the pulse window [2.3, 2.4) s and after it [2.4, 4] s.

The rule (`rule_constants`): the measured maxima outside the pulse window
(motion and after), times `--margin`, give d2, c22 and k3; c11, d1 (at least
the derived coupling) and k1 are derived. It writes DIR/paper_robust_bounds.json
and DIR/paper_robust_bounds.md: the derived numbers, the measured maxima per
plant and window, the point's own margins (rho / needed) and the rule's constants.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from paper_robust_study import KNOBS, bound_terms, finite_prefix, point_constants, windows

from fjr_drake.laws.backstepping import BacksteppingConstants
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.output.jsonio import jsonable
from fjr_drake.scenario.scenario import PAPER_CASES, Scenario
from fjr_drake.sim.diagram import load_gain
from fjr_drake.sim.simulate import simulate

MEASURED = ("du_f1", "s", "ds", "je_norm", "R", "du_f2", "du_f2_e2", "e1", "e2", "dtheta", "dq",
            "deflection", "r1", "r2")  # fmt: skip
#: sup over r of the layer's radial slope, phi'(r) = 3 r^2 eps1 / (r^3 + eps1)^2, times eps1^(1/3)
PHI_SLOPE = (4.0 / 3.0) * 2.0 ** (-2.0 / 3.0)  # 0.840, at r^3 = eps1 / 2
#: sup over r of d/dr [r phi(r)] (the c11 part of the slope), at r^3 = 2 eps1
C11_SLOPE = 4.0 / 3.0


def derived_bounds(c: BacksteppingConstants, gain, nominal: ArmParams | None = None) -> dict:
    """The numbers the model gives, worst case over the five paper plants."""
    nominal = ArmParams() if nominal is None else nominal
    plants = [spec.params(nominal) for spec in PAPER_CASES.values()]
    c_e = gain.storage_weight(c)
    q2 = np.linspace(-np.pi, np.pi, 721)
    coupling, minv = 0.0, 0.0
    for p in plants:
        k = np.diag(dyn.stiffness(p))
        for a in q2:
            m = np.array(dyn.mass_matrix(np.array([0.0, a]), p), float)
            mi = np.linalg.inv(m)
            coupling = max(coupling, np.linalg.norm(2.0 * c_e * (mi @ k).T @ gain.P, 2))
            minv = max(minv, np.linalg.norm(mi, 2))
    k_max = max(max(p.k1, p.k2) for p in plants)
    j_min = min(min(p.J1, p.J2) for p in plants)
    b_max = max(max(p.b1, p.b2) for p in plants)
    kj = max(max(p.k1 / p.J1, p.k2 / p.J2) for p in plants)
    bj = max(max(p.b1 / p.J1, p.b2 / p.J2) for p in plants)
    return {
        "alpha1": c.alpha1,
        "alpha2": c.alpha2,
        "c_E": c_e,
        "norm_P": float(np.linalg.norm(gain.P, 2)),
        "max_norm_Minv": minv,
        "k_max": k_max,
        "J_min": j_min,
        "b_max": b_max,
        "coupling_gain": coupling,  # max ||2 c_E B2^T P|| over q2, five plants
        "coupling_gain_submult": 2.0 * c_e * float(np.linalg.norm(gain.P, 2)) * k_max * minv,
        "k_over_J": kj,
        "b_over_J": bj,
        "je_slope_eps1": PHI_SLOPE * c.eps1 ** (-1.0 / 3.0),  # x (d1 ||s|| + d2)
        "je_c11_part": C11_SLOPE * c.c11,
        "js_bound": c.d1,
    }


def measure(c: BacksteppingConstants, gain, log_period: float, max_wall: float) -> dict:
    """Run the five plants and take the maxima of the terms per window."""
    out = {}
    for case, spec in PAPER_CASES.items():
        sc = Scenario(
            controller="paper_robust", name=case, plant=spec, backstepping=c,
            engine="fused", max_wall_s=max_wall, log_period=log_period,
        )  # fmt: skip
        start = time.perf_counter()
        result = finite_prefix(simulate(sc, gain=gain))
        wall = time.perf_counter() - start
        terms = bound_terms(result, gain, c)
        terms["R"] = terms["e1"] + terms["damping"] + terms["du_f2_rest"]
        row = {"ok": result.ok, "error": result.error, "t_reached": float(result.t[-1]),
               "wall_s": wall}  # fmt: skip
        for name, mask in windows(terms["t"]).items():
            row[name] = {
                k: (float(np.nanmax(terms[k][mask])) if mask.any() else float("nan"))
                for k in MEASURED
            }
        t = terms["t"]
        after = (t >= 2.3) & (terms["r2"] > 1.0)
        row["last_r2_above_1"] = float(t[after][-1]) if after.any() else float("nan")
        after1 = (t >= 2.3) & (terms["r1"] > 1.0)
        row["last_r1_above_1"] = float(t[after1][-1]) if after1.any() else float("nan")
        out[case] = row
    return out


def worst(measured: dict, key: str, wins=("motion", "after")) -> float:
    vals = [row[w][key] for row in measured.values() for w in wins if np.isfinite(row[w][key])]
    return max(vals) if vals else float("nan")


def rule_constants(derived: dict, measured: dict, c: BacksteppingConstants, margin: float):
    """The rule: measured maxima outside the pulse window x margin; derived terms as derived."""
    return {
        "c11": derived["alpha1"],
        "d1": max(c.d1, derived["coupling_gain"]),
        "d2": margin * worst(measured, "du_f1"),
        "k1": derived["k_over_J"],
        "c22": margin * (derived["alpha2"] + worst(measured, "je_norm")),
        "k3": margin * worst(measured, "R"),
    }


def markdown(point, c, derived, measured, rule, margin, wall) -> str:
    f = lambda v: "n/a" if not np.isfinite(v) else f"{v:.4g}"  # noqa: E731
    lines = [
        "# paper_robust: the bound rule, derived and measured",
        "",
        f"Point: c22 = {c.c22:g}, k3 = {c.k3:g}, eps1 = {c.eps1:g}, eps2 = {c.eps2:g}; "
        f"c11 = {c.c11:g}, d1 = {c.d1:g}, d2 = {c.d2:g}, k1 = {c.k1:g}, k2 = {c.k2:g}. "
        f"Wall {wall:.0f} s.",
        "",
        "## Derived (worst case over the five plants)",
        "",
        "| quantity | value |",
        "|---|---|",
    ]
    lines += [f"| {k} | {f(v)} |" for k, v in derived.items()]
    lines += [
        "",
        "## Measured along the point's own runs (max per window)",
        "",
        "| case | status | window | " + " | ".join(MEASURED) + " |",
        "|" + "---|" * (3 + len(MEASURED)),
    ]
    for case, row in measured.items():
        status = "ran" if row["ok"] else row["error"]
        for w in ("motion", "pulse", "after"):
            lines.append(
                f"| {case} | {status} | {w} | " + " | ".join(f(row[w][k]) for k in MEASURED) + " |"
            )
    lines += ["", "Last time after 2.3 s with ||Delta2|| > rho2 (r2 > 1) / r1 > 1:", ""]
    lines += [
        f"- {case}: {f(row['last_r2_above_1'])} s / {f(row['last_r1_above_1'])} s"
        for case, row in measured.items()
    ]
    lines += [
        "",
        f"## The rule (margin {margin:g}, maxima over motion and after the pulse window)",
        "",
        "| constant | the point's | the rule's | source |",
        "|---|---|---|---|",
    ]
    sources = {
        "c11": "alpha1 (derived)",
        "d1": "max(d1, max ||2 c_E B2^T P||) (derived)",
        "d2": "margin x max ||d/dt u_f1|| (measured)",
        "k1": "max k / J (derived)",
        "c22": "margin x (alpha2 + max ||Je||) (measured Je)",
        "k3": "margin x max R (measured)",
    }
    for k, v in rule.items():
        lines.append(f"| {k} | {getattr(c, k):g} | {f(v)} | {sources[k]} |")
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path)
    defaults = BacksteppingConstants.paper_robust_defaults()
    for k in KNOBS:
        parser.add_argument(f"--{k}", type=float, default=getattr(defaults, k))
    parser.add_argument("--margin", type=float, default=1.25)
    parser.add_argument("--log-period", type=float, default=1e-4)
    parser.add_argument("--max-wall", type=float, default=120.0)
    args = parser.parse_args(argv)
    point = {k: getattr(args, k) for k in KNOBS}
    c = point_constants(point)
    gain = load_gain(Scenario())
    start = time.perf_counter()
    derived = derived_bounds(c, gain)
    measured = measure(c, gain, args.log_period, args.max_wall)
    rule = rule_constants(derived, measured, c, args.margin)
    wall = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    payload = {"point": point, "derived": derived, "measured": measured, "rule": rule,
               "margin": args.margin, "wall_s": wall}  # fmt: skip
    (args.out / "paper_robust_bounds.json").write_text(json.dumps(jsonable(payload), indent=1))
    text = markdown(point, c, derived, measured, rule, args.margin, wall)
    (args.out / "paper_robust_bounds.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
