"""The table of docs/arm.md: the paper's experiment (`fjr paper`) on every arm tried.

    python scripts/arm_table.py --out out/arms [--arms desktop,arm50] [--workers 2]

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
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARMS = ROOT / "scenarios" / "arms"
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
        "controllers": {},
    }
    for controller in CONTROLLERS:
        runs = [r for r in rows if r["controller"] == controller]
        if not runs:
            continue
        entry["controllers"][controller] = {
            "ran": all(r["ok"] for r in runs),
            "met": sum(bool(r.get("targets_met")) for r in runs),
            "missed": sorted(
                {f.split(" =")[0] for r in runs for f in r.get("target_failures") or []}
            ),
            "recovery_s": max(r["recovery_time"] for r in runs),
            "oscillations": max(r["oscillations"] for r in runs),
            "final_error_rad": max(r["final_error"] for r in runs),
            "peak_torque_Nm": max(r["peak_torque"] for r in runs),
            # the measured reason of each case's misses (`analysis.evaluate.miss_reason`)
            "why": {
                r["case"]: r["miss_reason"]
                for r in sorted(runs, key=lambda r: -r["peak_torque"])
                if r.get("miss_reason")
            },
        }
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
    args = parser.parse_args(argv)

    from fjr_drake.analysis.targets import PEAK_TORQUE_LIMIT, torque_scale
    from fjr_drake.scenario.scenario import load_scenario
    from fjr_drake.sim.arm import resolve_scenario
    from fjr_drake.studies.paper import run_paper

    out = Path(args.out)
    scenarios = arm_scenarios(out)
    names = args.arms.split(",") if args.arms else list(scenarios)
    if args.quick:
        names = names[:1]
    unknown = [n for n in names if n not in scenarios]
    if unknown:
        parser.error(f"unknown arm(s) {unknown}; the arms: {', '.join(scenarios)}")
    entries = []
    for name in names:
        base = load_scenario(scenarios[name])
        if args.quick:
            base = dataclasses.replace(base, t_end=2.5, engine="fused")
        record: dict = {}
        base = resolve_scenario(base, record=record)
        rows = run_paper(
            out / name, base=base, workers=args.workers, arm_record=record, progress=False
        )
        arm_json = json.loads((out / name / "arm.json").read_text())
        limit = PEAK_TORQUE_LIMIT * torque_scale(base.nominal)
        entries.append(summarize(name, rows, arm_json, limit))
        print(f"{name}: " + ", ".join(
            f"{c} {v['met']}/5" for c, v in entries[-1]["controllers"].items() if c != "baseline"
        ))  # fmt: skip
    (out / "table.json").write_text(json.dumps(entries, indent=2))
    (out / "table.md").write_text(table_markdown(entries) + "\n" + reasons_markdown(entries))
    print(f"wrote {out / 'table.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
