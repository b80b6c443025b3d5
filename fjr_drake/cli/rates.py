"""`fjr rates`: the control-rate study."""

from __future__ import annotations

from fjr_drake.cli.common import CONTROLLER_HELP, arm_controllers, load_scenario, out_dir

__all__ = ["add_parser", "command"]


def add_parser(sub) -> None:
    from fjr_drake.studies.rates import RATE_CONTROLLERS, RATES_HZ

    p = sub.add_parser(
        "rates",
        help="control-rate study: the discrete controllers on a drive, 5 plants",
        description="The controllers as the discrete-time controllers of a drive (a "
        "realistic encoder, speeds from its difference, one sample of delay; or speed "
        "sensors), on the nominal and +-20 % plants, at several control rates (the "
        "improved law designed by its period rule for each). Writes OUT/rates.json, "
        "rates.md, rates.png and runs/; prints the slowest stable rate.",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--rates",
        default=",".join(f"{r:g}" for r in RATES_HZ),
        help="comma-separated control rates in Hz",
    )
    p.add_argument("--cases", help="comma-separated plants (default: all five paper cases)")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--scenario", help="optional base scenario YAML (e.g. a torque limit)")
    p.add_argument(
        "--controllers",
        default=",".join(RATE_CONTROLLERS),
        help=f"comma-separated controllers, of: {CONTROLLER_HELP}",
    )
    p.add_argument(
        "--speed",
        choices=("difference", "sensor"),
        default="difference",
        help="where the speeds come from: the encoder's difference (a drive with encoders "
        "only) or speed sensors with 1e-3 rad/s of noise (default %(default)s)",
    )
    p.add_argument(
        "--delay", type=int, choices=(0, 1), default=1, help="samples of delay (default 1)"
    )
    p.set_defaults(func=command)


def command(args) -> int:
    import time

    from fjr_drake.scenario.scenario import CONTROLLERS, PAPER_CASES
    from fjr_drake.studies.rates import RATE_CONTROLLERS, run_rates

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    try:
        rates = [float(r) for r in args.rates.split(",") if r.strip()]
    except ValueError:
        raise ValueError(f"--rates must be comma-separated numbers, got {args.rates!r}") from None
    rates = [int(r) if r.is_integer() else r for r in rates]
    if not rates or len(set(rates)) != len(rates):
        raise ValueError(f"--rates must list distinct rates, got {args.rates!r}")
    cases = tuple(PAPER_CASES) if not args.cases else tuple(args.cases.split(","))
    controllers = tuple(c for c in args.controllers.split(",") if c)
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if not controllers or unknown or len(set(controllers)) != len(controllers):
        raise ValueError(
            f"--controllers must list distinct controllers among {CONTROLLERS}, "
            f"got {args.controllers!r}"
        )
    start = time.perf_counter()
    base = load_scenario(args.scenario)[0] if args.scenario else None
    controllers = arm_controllers(base, controllers, args.controllers, RATE_CONTROLLERS)
    out_dir(args.out)
    summary = run_rates(
        args.out, base=base, rates=rates, cases=cases, workers=args.workers,
        controllers=controllers, speed=args.speed, delay=args.delay,
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    print(f"wrote {args.out}/rates.json, rates.md, rates.png, runs/ in {elapsed:.0f} s")

    def text(band) -> str:
        if band is None:
            return "none"
        return f"{band[0]:g} Hz" + ("" if band[0] == band[1] else f" (to {band[1]:g} Hz)")

    for controller, band in summary["band_stable_hz"].items():
        met = summary["band_targets_met_hz"][controller]
        print(
            f"  {controller:9s} slowest stable rate: {text(band)}; meeting the targets: {text(met)}"
        )
    return 0
