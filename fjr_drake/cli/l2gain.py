"""`fjr l2gain`: the search for the closed loop's worst L2 ratio."""

from __future__ import annotations

from fjr_drake.cli.common import CONTROLLER_HELP, arm_controllers, load_scenario

__all__ = ["add_parser", "command"]


def add_parser(sub) -> None:
    from fjr_drake.studies.l2gain import CONTROLLERS

    p = sub.add_parser(
        "l2gain",
        help="search for the closed loop's worst L2 ratio from w to z, and its linear norm",
        description="Pulses, steps and sinusoids (0.1-300 Hz) on each joint at poses across "
        "the workspace, pulses along two motions, and the linearised loop's worst direction: "
        "the largest ratio found per controller, beside Drake's Linearize of the loop at rest "
        "and its H-infinity norm. Writes OUT/l2gain.json, l2gain.md and two plots.",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--controllers",
        default=",".join(CONTROLLERS),
        help=f"comma-separated controllers, of: {CONTROLLER_HELP}",
    )
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--scenario", help="optional base scenario YAML (its constants and design)")
    p.add_argument("--quick", action="store_true", help="a small grid (for a smoke test)")
    p.set_defaults(func=command)


def command(args) -> int:
    import time

    from fjr_drake.scenario.scenario import CONTROLLERS
    from fjr_drake.studies.l2gain import run_l2gain

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    controllers = tuple(c for c in args.controllers.split(",") if c)
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if not controllers or unknown:
        raise ValueError(f"--controllers must list some of {CONTROLLERS}, got {args.controllers!r}")
    start = time.perf_counter()
    base = load_scenario(args.scenario)[0] if args.scenario else None
    controllers = arm_controllers(base, controllers, args.controllers, CONTROLLERS)
    summary = run_l2gain(
        args.out, base=base, controllers=controllers, workers=args.workers, quick=args.quick
    )
    print(
        f"wrote {args.out}/l2gain.json, l2gain.md, two plots in {time.perf_counter() - start:.0f} s"
    )
    for c, r in summary["controllers"].items():
        lw = r["linear_worst"]
        lin = "unstable" if lw is None else f"{lw['hinf_norm']:.4g}"
        print(
            f"  {c:13s} worst ratio found {r['worst_ratio']:.4g} ({r['family']}); linear "
            f"H-inf norm {lin}; gamma = {summary['gamma']:g}"
        )
    return 0
