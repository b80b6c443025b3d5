"""The `fjr` command line: thin argparse layer over the package's functions."""

from __future__ import annotations

import argparse
import sys


def _add_lmi(sub) -> None:
    p = sub.add_parser(
        "lmi", help="solve the vertex LMIs (19) and write the certified design as JSON"
    )
    p.add_argument("--scenario", help="YAML file with a `design:` section (optional)")
    p.add_argument("--gamma", type=float, help="override the design's gamma")
    p.add_argument("--solver", choices=["clarabel", "scs", "csdp"], help="override the solver")
    p.add_argument(
        "--backend",
        choices=["drake", "cvxpy"],
        default="drake",
        help="formulate the SDPs in Drake's MathematicalProgram (default) or in cvxpy",
    )
    p.add_argument("--out", required=True, help="path of the JSON file to write")
    p.set_defaults(func=_cmd_lmi)


def _cmd_lmi(args) -> int:
    from fjr_drake.lmi import cli_lmi

    return cli_lmi(args)


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="simulate one scenario (YAML) and write its logs and metrics")
    p.add_argument("--scenario", required=True, help="scenario YAML file (see scenarios/)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args) -> int:
    import json
    from pathlib import Path

    from fjr_drake.diagram import simulate
    from fjr_drake.experiment import _jsonable, evaluate, write_block_diagram
    from fjr_drake.scenario import dump_scenario, load_scenario

    scenario = load_scenario(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = simulate(scenario)
    path = result.save_npz(out / "runs" / f"{scenario.label}.npz")
    row = evaluate(result)
    (out / "metrics.json").write_text(json.dumps(_jsonable([row]), indent=2))
    (out / "scenario.yaml").write_text(dump_scenario(scenario))
    write_block_diagram(scenario, out)
    status = "ok" if result.ok else f"FAILED ({result.error})"
    print(f"{scenario.label}: {status}, {result.wall_s:.1f} s wall, log {path}")
    for key in (
        "rms_error",
        "peak_error_disturbance",
        "recovery_time",
        "oscillations",
        "peak_torque",
    ):
        print(f"  {key:24s} {row[key]}")
    return 0 if result.ok else 1


def _add_paper(sub) -> None:
    p = sub.add_parser("paper", help="the paper's experiment: 2 controllers x 5 plants, figures")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--scenario", help="optional base scenario YAML (defaults: NOTES.md)")
    p.set_defaults(func=_cmd_paper)


def _cmd_paper(args) -> int:
    import time

    from fjr_drake.experiment import run_paper
    from fjr_drake.scenario import load_scenario

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    start = time.perf_counter()
    base = load_scenario(args.scenario) if args.scenario else None
    rows = run_paper(args.out, base=base, workers=args.workers)
    elapsed = time.perf_counter() - start
    print(f"wrote {args.out}/metrics.md, metrics.json, fig1..fig4, runs/ in {elapsed:.0f} s")
    for row in rows:
        if "targets_met" in row:
            verdict = "targets met" if row["targets_met"] else "; ".join(row["target_failures"])
            print(f"  {row['label']:28s} {verdict}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fjr", description="Robust backstepping H-infinity control of a flexible-joint arm."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_run(sub)
    _add_paper(sub)
    _add_lmi(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"fjr {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
