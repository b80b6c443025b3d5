"""The control-rate study (`fjr rates`): how slow may the sampled-data controller run?

The controllers (`RATE_CONTROLLERS`: the paper's law, the baseline and the improved
law, which its period rule designs for each rate, `design.period`) run as the
discrete-time controllers a drive runs (`laws.discrete`: every controller state
updated at the samples, the torque held in between) on a drive with encoders only,
`RealismSpec.realistic_drive` (a 2^17-count encoder on the four angles with 1e-5 rad of
Gaussian noise, seeded by the scenario's `seed`; speeds from the backward difference of
the angles, filtered; one sample of computation delay), or with speed sensors
(`speed="sensor"`: `RealismSpec.realistic_sensors`, 1e-3 rad/s of noise), on the
paper's five plants
(`scenario.scenario.PAPER_CASES`: nominal and +-20 % mass and stiffness), at the
rates `RATES_HZ`. Everything else is the paper's experiment: the same
trajectory, the 100 N m disturbance pulse at 2.3 s, the 4 s horizon.

Each run gets two flags:

- **stable** (`stability`): the run reached t_end, i.e. the simulator's
  divergence monitor did not stop it (all states finite and within the
  scenario's `divergence_bound`, 1e3 rad and rad/s) and the integrator did
  not fail; *and* over the last `STABLE_WINDOW` = 0.5 s of the log the link
  tracking error stays within `STABLE_ERROR_BOUND` = 0.05 rad (7x the
  largest steady offset of the paper's runs) and the applied torque within
  `analysis.targets.PEAK_TORQUE_LIMIT` = 300 N m. A loop that is slowly growing,
  or oscillating in a bounded limit cycle, fails the second part.
- **targets met**: stable, and the metrics meet the perturbed-case targets
  of the paper's experiment (`analysis.targets.targets_for(nominal=False)`: the
  tracking targets, the peak torque, and saturation and chattering against the
  same law's continuous nominal run), applied to all five plants alike (the
  nominal-case targets ask for 1e-4 rad, which a 4.8e-5 rad encoder with noise does
  not promise).

The rates at which a controller passes (`passing_band`) are the contiguous band of the
list, from the fastest rate at which all five plants pass down to the last before one
fails (stable; or stable and targets met); its lower end is the slowest rate
(`slowest_rate`). A band, not a threshold: with speeds from the angle difference a
faster rate is noisier (the difference quantises the speed to resolution / T), so a
law can chatter above a rate as well as fail below one.

`run_rates` writes DIR/rates.json, DIR/rates.md, DIR/rates.png and the logs
DIR/runs/{controller}_{case}_{rate}hz.npz; the plot reads the saved rows.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from fjr_drake.analysis.metrics import CHATTER_METRICS, METRIC_NAMES
from fjr_drake.analysis.targets import PEAK_TORQUE_LIMIT, target_failures
from fjr_drake.design.tuning import torque_scale
from fjr_drake.model.dynamics import is_chain
from fjr_drake.output.jsonio import jsonable
from fjr_drake.output.plotting import rates_figure
from fjr_drake.output.report import fmt
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import CONTROLLERS, PAPER_CASES, Scenario
from fjr_drake.sim.arm import arm_improved
from fjr_drake.studies.paper import run_cases

__all__ = [
    "RATES_HZ",
    "RATE_CONTROLLERS",
    "STABLE_ERROR_BOUND",
    "STABLE_WINDOW",
    "judge_run",
    "passing_band",
    "plot_rates",
    "rate_scenarios",
    "rates_markdown",
    "run_rates",
    "slowest_rate",
    "stability",
]

#: Control rates of the study, Hz, fastest first (the expensive runs start first).
RATES_HZ = (10000, 5000, 2000, 1500, 1000, 500, 200, 100, 50)
#: s, the final part of the log in which a stable run must have settled.
STABLE_WINDOW = 0.5
#: rad, the largest link tracking error a stable run may show in that window.
STABLE_ERROR_BOUND = 0.05
#: The controllers of the study (`fjr rates --controllers` chooses among CONTROLLERS).
RATE_CONTROLLERS = ("proposed", "baseline", "improved")


def study_realism(rate: float, torque_limit=(), speed: str = "difference", delay: int = 1):
    """The realism of the study at `rate` (Hz): the drive with encoders only
    (`RealismSpec.realistic_drive`, speed "difference") or with speed sensors
    (`realistic_sensors`, speed "sensor"), with `delay` samples of delay."""
    if speed == "difference":
        realism = RealismSpec.realistic_drive(1.0 / rate, torque_limit)
    elif speed == "sensor":
        realism = RealismSpec.realistic_sensors(1.0 / rate, torque_limit)
    else:
        raise ValueError(f"speed must be 'difference' or 'sensor', got {speed!r}")
    return replace(realism, delay_samples=delay)


def rate_scenarios(
    base: Scenario | None = None,
    rates=RATES_HZ,
    cases=tuple(PAPER_CASES),
    controllers=RATE_CONTROLLERS,
    speed: str = "difference",
    delay: int = 1,
) -> list[Scenario]:
    """One scenario per (rate, case, controller): the base run, sampled at the rate,
    with the realism of `study_realism` (the base's torque limit, if any, is kept)."""
    base = Scenario() if base is None else base
    runs = []
    for rate in rates:
        if not (isinstance(rate, int | float) and math.isfinite(rate) and rate > 0):
            raise ValueError(f"rates must be positive numbers of Hz, got {rate!r}")
        realism = study_realism(rate, base.realism.torque_limit, speed, delay)
        for case in cases:
            if case not in PAPER_CASES:
                raise ValueError(f"unknown case {case!r}; the cases are {tuple(PAPER_CASES)}")
            for controller in controllers:
                sc = replace(
                    base,
                    name=f"{case}_{rate:g}hz",
                    controller=controller,
                    plant=PAPER_CASES[case],
                    realism=realism,
                )
                if controller == "improved" and is_chain(base.nominal):
                    sc = _chain_improved_at_rate(sc)
                runs.append(sc)
    return runs


def _chain_improved_at_rate(scenario: Scenario) -> Scenario:
    """The improved law on an arm of n joints designed for the scenario's control rate:
    its design (H = [cap M(q_f); 0], the cap from the rate's design period) is the rate's
    own, computed once per rate and cached (`sim.arm.arm_improved`), not the base's."""
    fresh = replace(scenario, improved=replace(scenario.improved, design=""))
    return arm_improved(fresh, progress=print)[0]


def stability(t, q, q_desired, tau, ok: bool, error: str = "", scale: float = 1.0):
    """(stable, why not) of a logged run; see the module docstring for the definition
    (`scale`: the arm's torque scale, `design.tuning.torque_scale`, for the torque bound)."""
    if not ok:
        return False, f"run failed: {error}" if error else "run failed"
    t = np.asarray(t, float)
    window = t >= t[-1] - STABLE_WINDOW
    e = np.abs(np.asarray(q, float)[:, window] - np.asarray(q_desired, float)[:, window])
    u = np.abs(np.asarray(tau, float)[:, window])
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(u))):
        return False, "non-finite log"
    if e.max() > STABLE_ERROR_BOUND:
        return False, f"error {e.max():.3g} rad > {STABLE_ERROR_BOUND:g} in the last window"
    if u.max() > PEAK_TORQUE_LIMIT * scale:
        limit = PEAK_TORQUE_LIMIT * scale
        return False, f"torque {u.max():.3g} N m > {limit:g} in the last window"
    return True, ""


def judge_run(row: dict, run_npz: str | Path, scale: float = 1.0) -> dict:
    """The study's row of one run: its metrics (from `analysis.evaluate`), the stable
    flag from its log, and the perturbed-case targets (the torque scaled by `scale`)."""
    with np.load(run_npz) as log:
        q_d = log["q_desired"]
        t, q, tau = log["t"], log["x"][0 : q_d.shape[0]], log["tau"]
        stable, why = stability(t, q, q_d, tau, row["ok"], row["error"], scale)
    metrics = {k: row.get(k, math.nan) for k in (*METRIC_NAMES, *CHATTER_METRICS)}
    failures = target_failures(metrics, False, scale) if stable else [why]
    return {
        "stable": stable,
        "unstable_reason": why,
        "targets_met": stable and not failures,
        "target_failures": failures,
        "ok": row["ok"],
        "error": row["error"],
        "wall_s": row["wall_s"],
        **metrics,
        "l2_gain": row.get("l2_gain", math.nan),
    }


def passing_band(results: dict, controller: str, key: str = "stable") -> list[float] | None:
    """[low, high] (Hz): from the fastest rate at which all cases of `controller` have
    `key` true, down to the last rate before one fails; None if no rate passes."""
    band: list[float] = []
    for rate in sorted(results[controller], key=float, reverse=True):
        if all(run[key] for run in results[controller][rate].values()):
            band = [float(rate), band[1] if band else float(rate)]
        elif band:
            break
    return band or None


def slowest_rate(results: dict, controller: str, key: str = "stable") -> float | None:
    """The lower end of `passing_band` (Hz); None if no rate passes."""
    band = passing_band(results, controller, key)
    return None if band is None else band[0]


def run_rates(
    out: str | Path,
    base: Scenario | None = None,
    rates=RATES_HZ,
    cases=tuple(PAPER_CASES),
    workers: int = 2,
    progress: bool = True,
    controllers=RATE_CONTROLLERS,
    speed: str = "difference",
    delay: int = 1,
) -> dict:
    """The study; writes rates.json, rates.md, rates.png and runs/, returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = Scenario() if base is None else base
    controllers = tuple(controllers)
    if not controllers or len(set(controllers)) != len(controllers):
        raise ValueError(f"the controllers must be distinct and at least one, got {controllers}")
    for controller in controllers:
        if controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {controller!r}; the controllers: {CONTROLLERS}")
    scenarios = rate_scenarios(base, rates, cases, controllers, speed, delay)
    rows = run_cases(scenarios, out, workers=workers, progress=progress)
    by_label = {row["label"]: row for row in rows}
    scale = torque_scale(scenarios[0].nominal) if scenarios else 1.0
    results: dict = {c: {} for c in controllers}
    for sc in scenarios:
        case, rate = sc.name.rsplit("_", 1)
        run = judge_run(by_label[sc.label], out / "runs" / f"{sc.label}.npz", scale)
        results[sc.controller].setdefault(rate.removesuffix("hz"), {})[case] = run
    sensors = asdict(study_realism(1000.0, base.realism.torque_limit, speed, delay))
    del sensors["control_period"]
    # the filter's cutoff follows the period (`RealismSpec.realistic_drive`): per rate
    sensors["speed_filter"] = {
        f"{r:g}": study_realism(r, (), speed, delay).speed_filter for r in rates
    }
    summary = {
        "rates_hz": [float(r) for r in rates],
        "cases": list(cases),
        "sensors": sensors,
        "seed": base.seed,
        "t_end": base.t_end,
        "definitions": {
            "stable": (
                "the run reached t_end (no divergence: all states finite and within "
                f"{base.divergence_bound:g} rad, rad/s) and over the last {STABLE_WINDOW:g} s "
                f"|q - q_d| <= {STABLE_ERROR_BOUND:g} rad and |tau| <= {PEAK_TORQUE_LIMIT:g} N m"
            ),
            "targets_met": (
                "stable and the paper's perturbed-case targets hold (with the peak torque, "
                "saturation and chattering against the law's continuous nominal run)"
            ),
            "band": (
                "from the fastest rate at which all cases pass down to the last before one "
                "fails; the slowest rate is its lower end"
            ),
        },
        "slowest_stable_hz": {c: slowest_rate(results, c, "stable") for c in controllers},
        "slowest_targets_met_hz": {c: slowest_rate(results, c, "targets_met") for c in controllers},
        "band_stable_hz": {c: passing_band(results, c, "stable") for c in controllers},
        "band_targets_met_hz": {c: passing_band(results, c, "targets_met") for c in controllers},
        "results": results,
    }
    (out / "rates.json").write_text(json.dumps(jsonable(summary), indent=2))
    (out / "rates.md").write_text(rates_markdown(summary))
    plot_rates(summary, out / "rates.png")
    return summary


# --------------------------------------------------------------------------- #
# Reporting (reads the summary; never simulates)
# --------------------------------------------------------------------------- #


def _worst(runs: dict, key: str) -> float:
    values = [r[key] for r in runs.values() if r["stable"]]
    values = [v for v in values if v is not None and math.isfinite(v)]
    return max(values) if values and len(values) == len(runs) else math.nan


def _band_text(band: list[float] | None) -> str:
    if band is None:
        return "none of the rates"
    low, high = band
    return f"{low:g} Hz" if low == high else f"{low:g} Hz (to {high:g} Hz)"


def rates_markdown(summary: dict) -> str:
    """The study as markdown: one row per controller and rate, worst case over the plants."""
    n = len(summary["cases"])
    sensors = summary["sensors"]
    if sensors["speed"] == "difference":
        speeds = "speeds from the backward difference of the angles (filtered)"
    else:
        speeds = f"speed sensors ({sensors['speed_noise_std']:g} rad/s of noise)"
    lines = [
        "# Control-rate study",
        "",
        f"Discrete-time controllers with a 2^17-count encoder "
        f"({sensors['encoder_resolution']:.3g} rad, {sensors['angle_noise_std']:g} rad of "
        f"noise, seed {summary['seed']}), {speeds}, {sensors['delay_samples']} sample(s) of "
        f"delay, on {n} plants ({', '.join(summary['cases'])}). Metrics: the worst over the "
        f"plants, when all {n} are stable. Stable: {summary['definitions']['stable']}. "
        "Targets: the paper's perturbed-case targets (osc. <= 2, recovery <= 0.6 s, final err "
        "<= 0.01 rad, peak tau <= 300 N m, at the limit <= 1 % of the run, tau var. <= 100 "
        "times the law's continuous nominal run) on every plant.",
        "",
        "| controller | rate [Hz] | stable | targets met | RMS err [rad] | final err [rad] "
        "| recovery [s] | osc. | peak tau [N m] | tau var. [N m/s] | tau var. / nominal |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for controller, by_rate in summary["results"].items():
        for rate, runs in by_rate.items():
            stable = sum(r["stable"] for r in runs.values())
            met = sum(r["targets_met"] for r in runs.values())
            cells = [
                fmt(_worst(runs, k))
                for k in (
                    "rms_error",
                    "final_error",
                    "recovery_time",
                    "oscillations",
                    "peak_torque",
                    "torque_variation",
                    "torque_variation_ratio",
                )
            ]
            lines.append(
                f"| {controller} | {rate} | {stable}/{n} | {met}/{n} | " + " | ".join(cells) + " |"
            )
    lines += [
        "",
        "Slowest rate (the lower end of the band of rates, from the fastest that passes on "
        "all plants down to the last before one fails):",
        "",
    ]
    for controller in summary["results"]:
        lines.append(
            f"- {controller}: slowest stable rate "
            f"{_band_text(summary['band_stable_hz'][controller])}; slowest rate meeting the "
            f"targets {_band_text(summary['band_targets_met_hz'][controller])}"
        )
    failures = [
        f"- {controller} at {rate} Hz, {case}: {run['unstable_reason']}"
        for controller, by_rate in summary["results"].items()
        for rate, runs in by_rate.items()
        for case, run in runs.items()
        if not run["stable"]
    ]
    if failures:
        lines += ["", "Unstable runs:", "", *failures]
    return "\n".join(lines) + "\n"


#: The study's figure (`output.plotting.rates_figure`), by its earlier name.
plot_rates = rates_figure
