"""Target 2 of the improved law (issue 12): the 16 corners of +-20 % on mass, stiffness,
motor inertia and damping, the paper's scenario (100 N m, 10 ms pulse at 2.3 s),
continuous loop (fused engine), or sampled as a drive samples (issue 20).

    python scripts/improved_corners.py --out out/corners [--level 0.2] [--quick]
    python scripts/improved_corners.py --out out/corners --rate 1000 --speed difference --delay 1
    python scripts/improved_corners.py --out out/c --rate 1000 --speed sensor --speed-noise 1e-2

One row per corner and controller (the improved law, and the paper's law for reference),
and per controller both counts: the corners meeting the corner targets (final error <=
1e-3 rad, <= 2 oscillations, recovery <= 0.3 s) and those meeting every run's
perturbed-case targets (final error <= 0.01 rad, <= 2 oscillations, recovery <= 0.6 s,
peak torque, saturation, chattering). --rate R: the discrete controller at R Hz with the
realistic encoder and angle noise, speeds from `--speed` (the encoder's difference, with
the drive's filter, or sensors with `--speed-noise` rad/s), `--delay` samples, noise
seeded by `--seed`. Writes OUT/corners_LEVEL[_RATEhz...].json. --quick: two corners, the
improved law only.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from fjr_drake.output.report import fmt
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.studies.improved import corner_rows

COLUMNS = (
    "final_error",
    "oscillations",
    "recovery_time",
    "peak_error_disturbance",
    "peak_torque",
    "torque_variation",
    "torque_variation_ratio",
)


def realism_of(args) -> RealismSpec | None:
    if not args.rate:
        return None
    if args.speed == "difference":
        realism = RealismSpec.realistic_drive(1.0 / args.rate)
    else:
        realism = replace(
            RealismSpec.realistic_sensors(1.0 / args.rate), speed_noise_std=args.speed_noise
        )
    return replace(realism, delay_samples=args.delay)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/corners", help="output directory")
    parser.add_argument("--level", type=float, default=0.2)
    parser.add_argument("--controllers", default="improved,proposed")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="two corners, improved law")
    parser.add_argument("--rate", type=float, default=0.0, help="Hz; 0: continuous")
    parser.add_argument("--speed", choices=("difference", "sensor"), default="difference")
    parser.add_argument("--speed-noise", type=float, default=1e-3, help="rad/s (sensor)")
    parser.add_argument("--delay", type=int, choices=(0, 1), default=1)
    parser.add_argument("--seed", type=int, default=0, help="seeds the sensor noise")
    args = parser.parse_args(argv)
    controllers = tuple(c for c in args.controllers.split(",") if c)
    realism = realism_of(args)
    common = dict(realism=realism, seed=args.seed)
    if args.quick:
        lo, hi = 1 - args.level, 1 + args.level
        rows = corner_rows(
            args.level, ("improved",), workers=1, corners=[(hi, lo, hi, lo), (lo, hi, lo, hi)],
            **common,
        )  # fmt: skip
    else:
        rows = corner_rows(args.level, controllers, workers=args.workers, **common)
    print(
        "| controller | mass | stiff. | J | B | " + " | ".join(COLUMNS) + " | corner | every run |"
    )
    print("|---" * (7 + len(COLUMNS)) + "|")
    for r in rows:
        factors = " | ".join(f"{f:g}" for f in r["plant"])
        cells = " | ".join(fmt(r[c]) for c in COLUMNS)
        print(
            f"| {r['controller']} | {factors} | {cells} | {r['corner_targets_met']} "
            f"| {r['targets_met']} |"
        )
    for c in dict.fromkeys(r["controller"] for r in rows):
        rs = [r for r in rows if r["controller"] == c]
        print(
            f"{c}: corner targets met at {sum(r['corner_targets_met'] for r in rs)}/{len(rs)}, "
            f"perturbed-case targets at {sum(r['targets_met'] for r in rs)}/{len(rs)}; worst "
            f"final error {max(r['final_error'] for r in rs):.3g} rad, worst recovery "
            f"{max(r['recovery_time'] for r in rs):.3g} s, max oscillations "
            f"{max(r['oscillations'] for r in rs)}, max peak torque "
            f"{max(r['peak_torque'] for r in rs):.4g} N m"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = f"corners_{args.level:g}"
    if realism is not None:
        tag += f"_{args.rate:g}hz_{args.speed}_delay{args.delay}_seed{args.seed}"
        if args.speed == "sensor":
            tag += f"_noise{args.speed_noise:g}"
    path = out / f"{tag}.json"
    path.write_text(json.dumps(rows, indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
