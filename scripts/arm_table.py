"""The table of docs/arm.md: the paper's experiment (`fjr paper`) on every arm tried.

    python scripts/arm_table.py --out out/arms [--arms desktop,arm50] [--workers 2]
    python scripts/arm_table.py --chains --out out/chains [--arms ur5,z1]

The arms: every scenario of scenarios/arms/, the Acrobot (scenarios/acrobot_flexible.yaml)
and, when the package example-robot-data is installed, its double pendulum
(double_pendulum_continuous.urdf, a SolidWorks export) as a user brings it: the base
welded to the world, the meshes stripped, l2 given, springs of 20 and 10 N m/rad, motors
of 1e-3 and 3e-4 kg m^2 and the paper's pulse scaled by its largest gravity torque.

Writes OUT/NAME/ (fjr paper's files) for each arm, OUT/table.md and OUT/table.json: per
arm its mass, its design (d, gamma, the speed box; the improved law's design period and
Lambda, or why its rule refuses the arm), the design's seconds, and per controller how
many of the five cases meet the paper's targets (the torque limit scaled to the arm) and
the worst recovery, oscillation count, final error and peak torque (and the arm's torque
limit), and under the table the measured reason of each law's misses (the runs'
`miss_reason`, `analysis.evaluate.miss_reason`). `--quick`: the first
arm only, on a 2.5 s horizon with the fused engine (what the test suite runs).

`--chains`: the arms of n joints instead (the table of docs/arm.md's n-joint section):
scenarios/panda_flexible.yaml and every scenario of studies/otherarms/ (UR5, UR10, xArm7,
Kinova Jaco 2, Unitree Z1 from example-robot-data), each run with the fused engine. Per
arm: its joints, the seconds of its two designs (the paper's law's and the improved
law's; 0 when both came from the cache), the sampled certificate of each (the worst
eigenvalue of (9) / m0^2 at fresh random states and by the adversarial search), per
controller how many of the five cases meet the targets and the worst final error,
recovery and oscillation count, the slowest run's and all 15 runs' seconds.
`--summarize`: the table from the outputs already in OUT (`fjr paper --out OUT/NAME`
for each arm), without running anything.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARMS = ROOT / "scenarios" / "arms"
#: the arms of n joints: the shipped Panda and the arms tried beside it
CHAINS = ROOT / "studies" / "otherarms"
CONTROLLERS = ("proposed", "improved", "baseline")


def double_pendulum(out: Path) -> Path | None:
    """The double pendulum's scenario (its URDF stripped and welded into `out`), or None
    without example-robot-data."""
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    source = Path(
        dist.locate_file(
            "cmeel.prefix/share/example-robot-data/robots/double_pendulum_description/urdf/"
            "double_pendulum_continuous.urdf"
        )
    )
    if not source.is_file():
        return None
    text = re.sub(
        r"<visual>.*?</visual>|<collision>.*?</collision>", "", source.read_text(), flags=re.S
    )
    text = text.replace(
        '<link\n    name="base_link">',
        '<link name="world"/><joint name="weld" type="fixed"><parent link="world"/>'
        '<child link="base_link"/></joint>\n  <link\n    name="base_link">',
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / "double_pendulum.urdf").write_text(text)
    scenario = out / "double_pendulum.yaml"
    scenario.write_text(
        "name: double_pendulum\n"
        "arm: {model: double_pendulum.urdf, stiffness: [20.0, 10.0], "
        "motor_inertia: [1.0e-3, 3.0e-4], l2: 0.2}\n"
        "disturbance: {amplitude: 2.8, start: 2.3, duration: 0.01}  # 100 x 0.75 / 26.49\n"
    )
    return scenario


def arm_scenarios(out: Path) -> dict[str, Path]:
    """{name: scenario file} of every arm tried."""
    found = {p.stem: p for p in sorted(ARMS.glob("*.yaml"))}
    found["acrobot"] = ROOT / "scenarios" / "acrobot_flexible.yaml"
    pendulum = double_pendulum(out / "files")
    if pendulum is not None:
        found["double_pendulum"] = pendulum
    return found


def chain_scenarios() -> dict[str, Path]:
    """{name: scenario file} of every arm of n joints tried."""
    return {
        "panda": ROOT / "scenarios" / "panda_flexible.yaml",
        **{p.stem: p for p in sorted(CHAINS.glob("*.yaml"))},
    }


def _controllers(rows: list[dict]) -> dict:
    out = {}
    for controller in CONTROLLERS:
        runs = [r for r in rows if r["controller"] == controller]
        if not runs:
            continue
        ran = [r for r in runs if r["ok"]]  # a diverged run has no metrics: counted apart

        def worst(key, ran=ran):
            return max((r[key] for r in ran), default=float("nan"))

        out[controller] = {
            "ran": len(ran) == len(runs),
            "diverged": len(runs) - len(ran),
            "met": sum(bool(r.get("targets_met")) for r in runs),
            "missed": sorted(
                {
                    f.split(" =")[0].split(" at t")[0]
                    for r in runs
                    for f in r.get("target_failures") or []
                }
            ),
            "recovery_s": worst("recovery_time"),
            "oscillations": worst("oscillations"),
            "final_error_rad": worst("final_error"),
            "peak_torque_Nm": worst("peak_torque"),
            "run_s": max(r.get("wall_s") or 0.0 for r in runs),
        }
    return out


def _certificate(path: str | None) -> dict:
    """The sampled certificate stored in a design file (empty without one)."""
    if not path or not Path(path).is_file():
        return {}
    c = json.loads(Path(path).read_text()).get("certificate", {})
    return {k: c.get(k) for k in ("worst_sampled_eig", "adversarial_eig", "n_samples")}


def summarize_chain(name: str, rows: list[dict], record: dict) -> dict:
    """The n-joint table's entry of one arm from `fjr paper`'s rows and arm.json."""
    design, improved = record["design"], record.get("improved", {})
    return {
        "arm": name,
        "joints": len(record["arm"]["joints"]),
        "mass_kg": sum(record["arm"]["mass"]),
        "design_s": design.get("seconds") if design.get("computed") else 0.0,
        "design_recorded_s": design.get("seconds"),
        "certificate": _certificate(design.get("path")),
        "improved": {
            **improved,
            "design_s": improved.get("seconds") if improved.get("computed") else 0.0,
            "certificate": _certificate(improved.get("path")),
        },
        "controllers": _controllers(rows),
        "runs_s": sum(r.get("wall_s") or 0.0 for r in rows),
    }


def chain_table_markdown(entries: list[dict]) -> str:
    lines = [
        "| arm | joints | design [s] (law's, improved's) | certificate: sampled, adversarial "
        "| controller | met (of 5) | worst final err. [rad] | recovery [s] | osc. | "
        "slowest run [s] | all runs [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in entries:
        imp = e["improved"]

        def cert(c):
            if not c:
                return "-"
            return f"{c['worst_sampled_eig']:.3g}, {c['adversarial_eig']:.3g}"

        improved_s = f"{imp['seconds']:.0f}" if "seconds" in imp else "-"
        design = f"{e['design_recorded_s']:.0f}, {improved_s}"
        certificate = f"{cert(e['certificate'])}; improved's {cert(imp['certificate'])}"
        if "refused" in imp:
            certificate += f" (improved refused: {imp['refused']})"
        for k, (controller, c) in enumerate(e["controllers"].items()):
            met = (
                "-"
                if controller == "baseline"
                else f"{c['met']}" + (f" ({', '.join(c['missed'])})" if c["missed"] else "")
            )
            if c.get("diverged"):
                met += f"; {c['diverged']} diverged: the worst of the others"
            head = [e["arm"], f"{e['joints']}", design, certificate] if k == 0 else ["", "", "", ""]
            tail = [f"{e['runs_s']:.0f}"] if k == 0 else [""]
            cells = [
                *head, controller, met, f"{c['final_error_rad']:.2g}", f"{c['recovery_s']:.3g}",
                f"{c['oscillations']}", f"{c['run_s']:.2g}", *tail,
            ]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summarize(name: str, rows: list[dict], record: dict, limit: float) -> dict:
    """The table's entry of one arm from `fjr paper`'s rows and arm.json; `limit` the
    targets' torque limit on the arm (N m)."""
    arm = record["arm"]
    design, improved = record["design"], record.get("improved", {})
    entry = {
        "arm": name,
        "mass_kg": arm["m1"] + arm["m2"],
        "d": design["d"],
        "gamma": design["gamma"],
        "dq_max": design["bounds"]["dq_max"],
        "design_s": design.get("seconds"),
        "torque_limit_Nm": limit,
        "improved": improved,
        "controllers": _controllers(rows),
    }
    for controller, summary in entry["controllers"].items():
        runs = sorted(
            (r for r in rows if r["controller"] == controller), key=lambda r: -r["peak_torque"]
        )
        # the measured reason of each case's misses (`analysis.evaluate.miss_reason`)
        summary["why"] = {r["case"]: r["miss_reason"] for r in runs if r.get("miss_reason")}
    return entry


def reasons_markdown(entries: list[dict]) -> str:
    """The measured reasons of the misses, one line per arm and controller: of the cases
    that have one, the one with the largest peak torque (`why` is in that order)."""
    lines = []
    for e in entries:
        for controller, c in e["controllers"].items():
            if controller == "baseline" or not c.get("why"):
                continue
            case, why = next(iter(c["why"].items()))
            others = len(c["why"]) - 1
            more = f" (and {others} other case{'s' * (others > 1)})" if others else ""
            lines.append(f"- {e['arm']}, {controller}, {case}{more}: {why}")
    return "\n".join(lines) + ("\n" if lines else "")


def table_markdown(entries: list[dict]) -> str:
    lines = [
        "| arm | mass [kg] | design | improved law's rule | controller | met (of 5) | worst "
        "recovery [s] | osc. | final err. [rad] | peak tau [N m] (limit) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in entries:
        imp = e["improved"]
        if "refused" in imp:
            rule = "refused: " + imp["refused"].split(": ", 1)[-1].split(":")[0]
        else:
            rule = f"T_d {1e3 * imp['design_period']:.3g} ms, Lambda {imp['lam']:.3g}"
        design = (
            f"d {e['d']:.4g}, gamma {e['gamma']:g}, box ({e['dq_max'][0]:g}, {e['dq_max'][1]:g})"
        )
        for k, (controller, c) in enumerate(e["controllers"].items()):
            met = (
                "-"
                if controller == "baseline"
                else f"{c['met']}" + (f" ({', '.join(c['missed'])})" if c["missed"] else "")
            )
            head = [e["arm"], f"{e['mass_kg']:.3g}", design, rule] if k == 0 else ["", "", "", ""]
            lines.append(
                "| "
                + " | ".join(
                    [
                        *head,
                        controller,
                        met,
                        f"{c['recovery_s']:.3g}",
                        f"{c['oscillations']}",
                        f"{c['final_error_rad']:.2g}",
                        f"{c['peak_torque_Nm']:.4g} ({e['torque_limit_Nm']:.4g})",
                    ]
                )
                + " |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/arms")
    parser.add_argument("--arms", help="comma-separated names (default: every arm)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="the first arm, 2.5 s, fused")
    parser.add_argument("--chains", action="store_true", help="the arms of n joints, fused")
    parser.add_argument("--summarize", action="store_true", help="tabulate OUT's outputs only")
    args = parser.parse_args(argv)

    from fjr_drake.analysis.targets import PEAK_TORQUE_LIMIT, torque_scale
    from fjr_drake.scenario.scenario import load_scenario
    from fjr_drake.sim.arm import resolve_scenario
    from fjr_drake.studies.paper import run_paper

    out = Path(args.out)
    scenarios = chain_scenarios() if args.chains else arm_scenarios(out)
    names = args.arms.split(",") if args.arms else list(scenarios)
    if args.quick:
        names = names[:1]
    unknown = [n for n in names if n not in scenarios]
    if unknown:
        parser.error(f"unknown arm(s) {unknown}; the arms: {', '.join(scenarios)}")
    entries = []
    for name in names:
        if args.summarize:
            rows = json.loads((out / name / "metrics.json").read_text())
            arm_json = json.loads((out / name / "arm.json").read_text())
            summary = summarize_chain if args.chains else summarize
            entries.append(summary(name, rows, arm_json))
            continue
        base = load_scenario(scenarios[name])
        if args.quick:
            base = dataclasses.replace(base, t_end=2.5, engine="fused")
        if args.chains:
            base = dataclasses.replace(base, engine="fused")
        record: dict = {}
        base = resolve_scenario(base, record=record, progress=print)
        rows = run_paper(
            out / name, base=base, workers=args.workers, arm_record=record, progress=False
        )
        arm_json = json.loads((out / name / "arm.json").read_text())
        if args.chains:
            entries.append(summarize_chain(name, rows, arm_json))
        else:
            limit = PEAK_TORQUE_LIMIT * torque_scale(base.nominal)
            entries.append(summarize(name, rows, arm_json, limit))
        print(f"{name}: " + ", ".join(
            f"{c} {v['met']}/5" for c, v in entries[-1]["controllers"].items() if c != "baseline"
        ))  # fmt: skip
    (out / "table.json").write_text(json.dumps(entries, indent=2))
    if args.chains:
        (out / "table.md").write_text(chain_table_markdown(entries))
    else:
        (out / "table.md").write_text(table_markdown(entries) + "\n" + reasons_markdown(entries))
    print(f"wrote {out / 'table.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
