"""Trade-off study of the H-infinity design: gamma against the gain and the certificate margin.

    python scripts/lmi_tradeoff.py --out DIR [--quick] [--h 3 10 30] [--d 1000]
                                   [--factors 1.1 1.5 2 3 ...]

For each state weight h (z = [h s; d u]) the script finds the smallest
feasible gamma, then solves and verifies the default design rule (fixed gamma,
largest lambda_min(Q)) at gamma = factor * gamma_min for each factor. It writes

    DIR/lmi_tradeoff.png    gamma vs ||(D^T D)^-1 B2^T P||_2 (at the nominal pose
                            and the max over the q2 range), and gamma vs the
                            certificate margin -max eig (9) over the sampled states;
    DIR/lmi_tradeoff.csv    one row per design;
    DIR/lmi_tradeoff.json   the same rows.

The vertex margin is not plotted: the optimum makes a vertex LMI active, so it
always equals the imposed lmi_margin (it is in the CSV). Every point is a
design that passed `fjr_drake.design.certificate.verify`.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # the script only writes files

import matplotlib.pyplot as plt
from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

from fjr_drake.design.sdp import solve_design
from fjr_drake.design.spec import (
    DEFAULT_GAMMA,
    DEFAULT_INPUT_WEIGHT,
    DEFAULT_STATE_WEIGHT,
    DesignSpec,
)

FACTORS = (1.02, 1.05, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0, 2.4, 3.0, 4.0, 6.0, 10.0)
QUICK_FACTORS = (1.1, 1.5, 2.4, 4.0)


def sweep(h_values, d: float, factors) -> list[dict]:
    """One verified design per (h, factor); rows of plain numbers."""
    rows = []
    for h in h_values:
        base = DesignSpec.from_weights(h, d, gamma=None)
        gamma_min = solve_design(base).gamma_min
        for factor in factors:
            spec = dataclasses.replace(base, gamma=factor * gamma_min)
            design = solve_design(spec)
            c = design.certificate
            g = design.gain
            rows.append(
                {
                    "h": h,
                    "d": d,
                    "gamma": design.gamma,
                    "gamma_min": design.gamma_min,
                    "gamma_ratio": design.gamma / design.gamma_min,
                    "gain_norm": design.gain_norm,
                    "gain_norm_max": design.gain_norm_max,
                    "gain_11": g[0, 0],
                    "gain_12": g[0, 1],
                    "gain_21": g[1, 0],
                    "gain_22": g[1, 1],
                    "max_vertex_eig": c.max_vertex_eig,
                    "worst_sampled_eig": c.worst_sampled_eig,
                    "q_min_eig": c.q_min_eig,
                    "solve_time": design.solve_time,
                }
            )
    return rows


def plot(rows: list[dict], path: Path, default_point: tuple[float, float] | None) -> None:
    fig, (ax_gain, ax_margin) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for h in sorted({r["h"] for r in rows}):
        rs = [r for r in rows if r["h"] == h]
        gam = [r["gamma"] for r in rs]
        (line,) = ax_gain.plot(gam, [r["gain_norm"] for r in rs], "o-", label=f"h = {h:g}")
        ax_gain.plot(gam, [r["gain_norm_max"] for r in rs], "--", color=line.get_color())
        ax_margin.semilogy(
            gam,
            [-r["worst_sampled_eig"] for r in rs],
            "o-",
            color=line.get_color(),
            label=f"h = {h:g}",
        )
        ax_gain.axvline(rs[0]["gamma_min"], color="0.6", lw=0.8)
        ax_margin.axvline(rs[0]["gamma_min"], color="0.6", lw=0.8)
    if default_point is not None:
        ax_gain.plot(*default_point, "k*", ms=12, label="default design")
    gammas = [r["gamma"] for r in rows]
    ticks = [t for t in (0.8, 1, 1.5, 2, 3, 5, 8, 10, 20) if min(gammas) <= t <= max(gammas)]
    for ax in (ax_gain, ax_margin):
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax_gain.set_xlabel("gamma")
    ax_gain.set_ylabel("||(D^T D)^-1 B2^T P||_2  (rad per rad/s)")
    ax_gain.set_title("gain: solid at the nominal pose, dashed max over q2")
    ax_margin.set_xlabel("gamma")
    ax_margin.set_ylabel("-max eig of (9) over sampled states")
    ax_margin.set_title("certificate margin of (9) (grey: smallest feasible gamma)")
    ax_gain.legend()
    ax_margin.legend()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--quick", action="store_true", help="a few points only (smoke test)")
    parser.add_argument(
        "--h", type=float, nargs="+", default=None, help="state weights h (default: the design's)"
    )
    parser.add_argument("--d", type=float, default=DEFAULT_INPUT_WEIGHT, help="input weight d")
    parser.add_argument("--factors", type=float, nargs="+", help="gamma / gamma_min values")
    args = parser.parse_args(argv)
    if args.factors and min(args.factors) <= 1.0:
        parser.error("--factors must all be > 1 (gamma_min itself is the degenerate limit)")
    h_values = args.h or [DEFAULT_STATE_WEIGHT]
    factors = args.factors or (QUICK_FACTORS if args.quick else FACTORS)

    rows = sweep(h_values, args.d, factors)
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "lmi_tradeoff.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (args.out / "lmi_tradeoff.json").write_text(json.dumps(rows, indent=1) + "\n")
    default = None
    if DEFAULT_STATE_WEIGHT in h_values and args.d == DEFAULT_INPUT_WEIGHT:
        d = solve_design(DesignSpec(gamma=DEFAULT_GAMMA))
        default = (d.gamma, d.gain_norm)
    png = args.out / "lmi_tradeoff.png"
    plot(rows, png, default)
    for r in rows:
        print(
            f"h {r['h']:6g}  gamma {r['gamma']:8.4g} ({r['gamma_ratio']:5.2f} x min)  "
            f"gain {r['gain_norm']:.4g} (max {r['gain_norm_max']:.4g})  "
            f"margin (9) {-r['worst_sampled_eig']:.3g}"
        )
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
