"""`fjr l2gain`: the closed loop's L2 gain from w to z, searched for, and linearised.

What gamma certifies is narrower than the closed loop (docs/paper.md R8): the
L2 gain of the link-error subsystem (16) under u_r, with e1 = 0, for states in
the design's box. In the closed loop B2 e1 also drives s, and d/dt u_f1 is
computed without tau_ext, so the loop's gain from the disturbance to
z = H s + D u_r is another number. One disturbance gives a lower bound of it.
This study looks for the worst disturbance it can find, and sets the result
beside the linearised loop's H-infinity norm:

- **The search** (nominal plant, each controller): at rest at poses across the
  workspace (q2 from -pi to pi), link-side pulses (amplitude, duration), steps
  and sinusoids (0.1 to 300 Hz) on each joint; pulses at several times along the
  paper's motion and after another one; then a refinement around the worst
  sinusoid and the linearisation's worst input direction at its peak. The ratio
  of a run is sqrt(int |z_w - z_0|^2 dt / int |w|^2 dt), z_0 the same run without
  disturbance (zero at rest for a law that holds the pose exactly), w = -tau_ext
  (the nominal plant has no model error). Every ratio is a lower bound of the gain.
- **The local picture** (`sim.linear.linearize_at_rest`): Drake's `Linearize` of
  (on an arm of n joints, central differences of)
  the loop at rest at each pose, from w to the controller's "z" port, and its
  H-infinity norm (`analysis.hinf.hinf_norm`). At small amplitudes the search's
  ratios approach these norms (`agreement` in the JSON).

`run_l2gain(out)` writes DIR/l2gain.json, DIR/l2gain.md, DIR/l2gain_frequency.png
(ratio against frequency) and DIR/l2gain_pose.png (the linear norm over q2).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from fjr_drake.analysis.hinf import hinf_norm, sigma_max
from fjr_drake.analysis.l2gain import empirical_l2_gain
from fjr_drake.codegen.tape import compiler
from fjr_drake.laws.backstepping import BacksteppingConstants, performance_output
from fjr_drake.model.dynamics import is_chain, n_joints
from fjr_drake.output.jsonio import jsonable
from fjr_drake.output.l2gain_plots import plot_frequency, plot_pose
from fjr_drake.scenario.scenario import Scenario, dump_scenario, scenario_from_yaml
from fjr_drake.scenario.signals import DisturbanceSpec, TrajectorySpec
from fjr_drake.sim.diagram import load_gain, scenario_design
from fjr_drake.sim.linear import linearize_at_rest
from fjr_drake.sim.simulate import simulate
from fjr_drake.studies.pool import map_in_pool

__all__ = [
    "CONTROLLERS",
    "FREQUENCIES_HZ",
    "POSES",
    "l2gain_markdown",
    "run_l2gain",
    "signal_ratio",
    "signals_at_rest",
]

#: The controllers of the study.
CONTROLLERS = ("proposed", "paper_robust", "baseline")
#: Poses at rest (q1, q2) in rad: q2 every 45 degrees over the circle (the LMI box
#: covers all of it), q1 = 0; and the end poses of the paper's motion and of another.
POSES = (
    *((0.0, float(q2)) for q2 in np.linspace(-math.pi, math.pi, 9)[:-1]),
    (math.pi, math.pi / 2),
    (-math.pi / 2, math.pi),
)
#: Sinusoids, Hz: log-spaced over the range the issue names, with the s-loop's band.
FREQUENCIES_HZ = (0.1, 0.3, 1.0, 3.0, 10.0, 20.0, 30.0, 50.0, 70.0, 100.0, 150.0, 200.0, 300.0)
PULSE_AMPLITUDES = (1.0, 10.0, 100.0)  # N m
PULSE_DURATIONS = (0.002, 0.01, 0.05)  # s
STEP_AMPLITUDES = (1.0, 10.0, 100.0)  # N m
SINE_AMPLITUDE = 10.0  # N m
#: The small amplitudes at which the search is compared with the linear model, N m.
SMALL_AMPLITUDES = (1.0, 0.1)
#: s before the disturbance starts, and after a pulse ends (z decays by then).
LEAD_S, SETTLE_S = 0.1, 2.0
#: s of a step (long enough for z to settle: the DC ratio).
STEP_S = 3.0
#: Periods of a sinusoid (at least MIN_SINE_S), then 0.5 s of settling; the refinement's
#: sinusoids last longer, so that their start transient weighs less against the linear gain.
SINE_PERIODS, MIN_SINE_S = 2, 0.5
REFINE_PERIODS, MIN_REFINE_S = 10, 2.0
#: Pulse times along the paper's motion (s), and the other motion of the issue's example.
MOTION_PULSE_TIMES = (0.5, 1.0, 1.5, 2.3)
OTHER_MOTION = TrajectorySpec(q0=[0.0, 0.0], qf=[-math.pi / 2, math.pi], duration=1.0)
#: An arm of n joints: seeded random poses at rest beside its motion's two end poses.
CHAIN_RANDOM_POSES = 4
#: Wall-clock budget of one run, s (a stiff, diverging law must not stall the study).
RUN_BUDGET_S = 60.0


def _engine() -> str:
    return "fused" if compiler() is not None else "python"


def _log_period(signal: DisturbanceSpec) -> float:
    """1 ms, or 1/32 of a sinusoid's period: the energy integrals need the samples."""
    if signal.shape == "sine":
        return min(1e-3, 1.0 / (32.0 * signal.frequency))
    return 1e-3


def _horizon(signal: DisturbanceSpec) -> float:
    if signal.shape == "step":
        return signal.start + STEP_S
    return signal.start + signal.duration + (0.5 if signal.shape == "sine" else SETTLE_S)


def signals_at_rest(
    amplitude_scale: float = 1.0, quick: bool = False, joints: int = 2
) -> list[DisturbanceSpec]:
    """The disturbances tried at each pose, on each of the arm's `joints`."""
    signals = []
    frequencies = FREQUENCIES_HZ[::3] if quick else FREQUENCIES_HZ
    for joint in range(joints):
        base = DisturbanceSpec(start=LEAD_S, joints=[joint])
        for amp in PULSE_AMPLITUDES[1:2] if quick else PULSE_AMPLITUDES:
            for dur in PULSE_DURATIONS[1:2] if quick else PULSE_DURATIONS:
                signals.append(replace(base, shape="pulse", amplitude=amp, duration=dur))
        for amp in STEP_AMPLITUDES[1:2] if quick else STEP_AMPLITUDES:
            signals.append(replace(base, shape="step", amplitude=amp))
        for f in frequencies:
            duration = max(SINE_PERIODS / f, MIN_SINE_S)
            signals.append(
                replace(base, shape="sine", amplitude=SINE_AMPLITUDE * amplitude_scale,
                        frequency=f, duration=duration)
            )  # fmt: skip
    return signals


def _scenario(base: Scenario, controller: str, trajectory, signal, t_end) -> Scenario:
    constants = base.backstepping
    if controller == "paper_robust":
        constants = BacksteppingConstants.paper_robust_defaults(constants)
    return replace(
        base,
        name="l2gain",
        controller=controller,
        backstepping=constants,
        trajectory=trajectory,
        disturbance=signal,
        t_end=t_end,
        log_period=_log_period(signal),
        engine=_engine(),
        max_wall_s=RUN_BUDGET_S,
    )


def _z(result, gain) -> np.ndarray:
    return performance_output(
        result.x, result.reference, result.scenario.nominal, gain, result.scenario.backstepping.lam
    )


def _calm_run(base: Scenario, controller: str, trajectory, t_end: float, log_period: float, gain):
    calm = DisturbanceSpec(shape="none")
    scenario = replace(_scenario(base, controller, trajectory, calm, t_end), log_period=log_period)
    return simulate(scenario, gain=gain)


def signal_ratio(base: Scenario, controller: str, trajectory, signal, gain=None, calm=None) -> dict:
    """The ratio of one disturbance on the nominal plant: sqrt(int |z_w - z_0|^2 / int |w|^2),
    z_0 from the same loop without disturbance (`calm`, a run of at least the signal's
    horizon, interpolated onto its log; simulated here if not given)."""
    gain = load_gain(base) if gain is None else gain
    t_end = _horizon(signal)
    if calm is None:
        calm = _calm_run(base, controller, trajectory, t_end, _log_period(signal), gain)
    disturbed = simulate(_scenario(base, controller, trajectory, signal, t_end), gain=gain)
    row = {"signal": asdict(signal), "pose": list(trajectory.qf), "ok": disturbed.ok and calm.ok}
    if not row["ok"]:
        row.update(ratio=math.nan, error=disturbed.error if not disturbed.ok else calm.error)
        return row
    t = disturbed.t
    z_calm = _z(calm, gain)
    z0 = np.vstack([np.interp(t, calm.t, z_calm[i]) for i in range(z_calm.shape[0])])
    dz = _z(disturbed, gain) - z0
    row["ratio"] = empirical_l2_gain(t, -disturbed.disturbance, dz)
    return row


def _task(base_yaml: str, controller: str, trajectory_yaml: list, signals_yaml: list) -> list:
    """Worker: the ratios of several signals (each with its trajectory); one undisturbed
    run per trajectory serves all its signals."""
    base = scenario_from_yaml(base_yaml)
    gain = load_gain(base)
    items = [
        (TrajectorySpec(**json.loads(a)), DisturbanceSpec(**json.loads(b)))
        for a, b in zip(trajectory_yaml, signals_yaml, strict=True)
    ]
    calm = {}
    for key in dict.fromkeys(json.dumps(asdict(t)) for t, _ in items):
        mine = [s for t, s in items if json.dumps(asdict(t)) == key]
        horizon = max(_horizon(s) for s in mine)
        period = min(_log_period(s) for s in mine)
        calm[key] = _calm_run(
            base, controller, TrajectorySpec(**json.loads(key)), horizon, period, gain
        )
    return [
        {"controller": controller,
         **signal_ratio(base, controller, t, s, gain, calm[json.dumps(asdict(t))])}
        for t, s in items
    ]  # fmt: skip


def _rest(pose) -> TrajectorySpec:
    return TrajectorySpec(q0=list(pose), qf=list(pose), duration=1.0)


def _linear(base: Scenario, controller: str, pose) -> dict:
    """The linear model's H-infinity norm at rest at `pose` (and its worst direction)."""
    sc = replace(base, controller=controller)
    if controller == "paper_robust":
        sc = replace(sc, backstepping=BacksteppingConstants.paper_robust_defaults(sc.backstepping))
    try:
        model = linearize_at_rest(sc, pose)
    except ValueError as exc:  # the loop does not settle at rest at this pose
        return {"pose": list(pose), "hinf_norm": math.inf, "peak_hz": math.nan, "stable": False,
                "reason": str(exc)}  # fmt: skip
    norm, omega = hinf_norm(model.A, model.B, model.C, model.D)
    row = {
        "pose": list(pose),
        "hinf_norm": norm,
        "peak_hz": omega / (2 * math.pi) if math.isfinite(omega) else math.nan,
        "stable": math.isfinite(norm),
        "equilibrium_residual": model.residual,
    }
    if math.isfinite(norm):
        _, v = sigma_max(model.A, model.B, model.C, model.D, omega)
        row["direction"] = {"weights": list(np.abs(v)), "phases": list(np.angle(v))}
    return row


def _linear_task(base_yaml: str, controller: str, poses: list) -> list:
    base = scenario_from_yaml(base_yaml)
    return [{"controller": controller, **_linear(base, controller, pose)} for pose in poses]


def run_l2gain(
    out: str | Path,
    base: Scenario | None = None,
    controllers=CONTROLLERS,
    workers: int = 2,
    quick: bool = False,
    progress: bool = True,
) -> dict:
    """The search and the linear picture; writes l2gain.json, l2gain.md and the plots."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = Scenario() if base is None else base
    base_yaml = dump_scenario(base)
    poses = study_poses(base, quick)
    n = len(poses[0])
    gamma = float(scenario_design(base).gamma)

    # The linear picture first: its worst directions seed the search's refinement.
    linear_rows = map_in_pool(
        _linear_task, [base_yaml] * len(controllers), list(controllers),
        [list(poses)] * len(controllers), workers=workers, progress=progress,
        desc="linearising", unit="controller",
    )  # fmt: skip
    linear = {c: rows for c, rows in zip(controllers, linear_rows, strict=True)}

    # The search: one task per (controller, pose) at rest, and one per controller for the
    # motions; then the refinement at each controller's worst linear pose.
    tasks = []
    for controller in controllers:
        for pose in poses:
            signals = signals_at_rest(quick=quick, joints=n)
            tasks.append((controller, [_rest(pose)] * len(signals), signals))
        motion = _motions(base)
        tasks.append((controller, [m[0] for m in motion], [m[1] for m in motion]))
        tasks.append((controller, *_refinement(linear[controller])))
    rows = _run_tasks(base_yaml, tasks, workers, progress)
    summary = _summarize(rows, linear, gamma, controllers, base)
    # an arm of n joints: the poses by number in the table and the plot
    summary["poses"] = [list(p) for p in poses] if is_chain(base.nominal) else None
    (out / "l2gain.json").write_text(json.dumps(jsonable(summary), indent=2))
    (out / "l2gain.md").write_text(l2gain_markdown(summary))
    plot_frequency(summary, out / "l2gain_frequency.png")
    plot_pose(summary, out / "l2gain_pose.png")
    return summary


def study_poses(base: Scenario, quick: bool = False) -> list[tuple[float, ...]]:
    """The poses at rest of the study: on the paper's arm POSES (every third when
    `quick`); on another arm of n joints its trajectory's two end poses and, unless
    `quick`, CHAIN_RANDOM_POSES seeded poses uniform in its design's joint box."""
    if n_joints(base.nominal) == 2 and not is_chain(base.nominal):
        return list(POSES[::3] if quick else POSES)
    ends = [tuple(map(float, base.trajectory.q0)), tuple(map(float, base.trajectory.qf))]
    if quick:
        return ends
    box = np.asarray(scenario_design(base).spec.q_range, float)
    rng = np.random.default_rng(0)
    extra = rng.uniform(box[:, 0], box[:, 1], (CHAIN_RANDOM_POSES, box.shape[0]))
    return ends + [tuple(map(float, q)) for q in extra]


def _motions(base: Scenario) -> list[tuple[TrajectorySpec, DisturbanceSpec]]:
    """Pulses along motions: the paper's motion at MOTION_PULSE_TIMES and OTHER_MOTION; on
    another arm of n joints its own motion at the same fractions of its duration (the
    paper's 2 s motion: 0.25, 0.5, 0.75, 1.15) and the way back, each pulse on every joint
    at the scenario's weights."""
    if not is_chain(base.nominal):
        motion = [(TrajectorySpec(), DisturbanceSpec(start=t)) for t in MOTION_PULSE_TIMES]
        return [*motion, (OTHER_MOTION, DisturbanceSpec(start=1.3))]
    spec, d = base.trajectory, base.disturbance
    pulse = DisturbanceSpec(joints=list(d.joints), weights=list(d.weights))
    paper = TrajectorySpec().duration
    motion = [
        (spec, replace(pulse, start=spec.t0 + t / paper * spec.duration))
        for t in MOTION_PULSE_TIMES
    ]
    back = replace(spec, q0=list(spec.qf), qf=list(spec.q0))
    return [*motion, (back, replace(pulse, start=back.t0 + 1.3 / paper * back.duration))]


def _refinement(linear_rows: list) -> tuple[list, list]:
    """Sinusoids at the worst linear pose: at its peak frequency and around it, on each
    joint and in the linear worst direction, at the search's and at a small amplitude."""
    stable = [r for r in linear_rows if r["stable"]]
    if not stable:
        return [], []
    worst = max(stable, key=lambda r: r["hinf_norm"])
    pose, peak = worst["pose"], worst["peak_hz"]
    trajectories, signals = [], []
    centre = peak if peak > 0 else FREQUENCIES_HZ[0]
    for factor in (0.7, 1.0, 1.4) if peak > 0 else (1.0,):
        f = centre * factor
        duration = max(REFINE_PERIODS / f, MIN_REFINE_S)
        for amp in (SINE_AMPLITUDE, *SMALL_AMPLITUDES):
            sine = DisturbanceSpec(
                start=LEAD_S, shape="sine", amplitude=amp, frequency=f, duration=duration,
                joints=list(range(len(pose))), weights=worst["direction"]["weights"],
                phases=worst["direction"]["phases"],
            )  # fmt: skip
            if peak == 0:  # the worst is DC: a step in the worst direction
                sine = replace(sine, shape="step", frequency=0.0, phases=[])
            trajectories.append(_rest(pose))
            signals.append(sine)
    return trajectories, signals


def _run_tasks(base_yaml: str, tasks: list, workers: int, progress: bool) -> list:
    encode = [
        (c, [json.dumps(asdict(t)) for t in trajs], [json.dumps(asdict(s)) for s in sigs])
        for c, trajs, sigs in tasks
        if sigs
    ]
    results = map_in_pool(
        _task, [base_yaml] * len(encode), [e[0] for e in encode], [e[1] for e in encode],
        [e[2] for e in encode], workers=workers, progress=progress, desc="searching",
        unit="task",
    )  # fmt: skip
    return [row for rows in results for row in rows]


def _family(row: dict) -> str:
    s = row["signal"]
    if s["weights"]:
        return "worst direction"
    return s["shape"]


def _summarize(rows: list, linear: dict, gamma: float, controllers, base: Scenario) -> dict:
    controllers_out = {}
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c and r["ok"] and math.isfinite(r["ratio"])]
        failed = [r for r in rows if r["controller"] == c and not r["ok"]]
        worst = max(mine, key=lambda r: r["ratio"]) if mine else None
        by_frequency = {}
        for r in mine:
            if r["signal"]["shape"] == "sine" and not r["signal"]["weights"]:
                f = r["signal"]["frequency"]
                by_frequency[f] = max(by_frequency.get(f, 0.0), r["ratio"])
        stable = [r for r in linear[c] if r["stable"]]
        linear_worst = max(stable, key=lambda r: r["hinf_norm"]) if stable else None
        small = [
            r for r in mine
            if r["signal"]["weights"] and r["signal"]["amplitude"] == min(SMALL_AMPLITUDES)
        ]  # fmt: skip
        agreement = None
        if small and linear_worst is not None:
            best_small = max(small, key=lambda r: r["ratio"])
            agreement = {
                "search_ratio_small_amplitude": best_small["ratio"],
                "linear_hinf_norm": linear_worst["hinf_norm"],
                "relative_difference": best_small["ratio"] / linear_worst["hinf_norm"] - 1.0,
                "signal": best_small["signal"],
                "pose": best_small["pose"],
            }
        controllers_out[c] = {
            "worst_ratio": worst["ratio"] if worst else math.nan,
            "signal": worst["signal"] if worst else None,
            "pose": worst["pose"] if worst else None,
            "family": _family(worst) if worst else None,
            "above_gamma": bool(worst and worst["ratio"] > gamma),
            "runs": len(mine) + len(failed),
            "failed_runs": len(failed),
            "failures": sorted({r.get("error", "")[:80] for r in failed})[:5],
            "ratio_by_frequency_hz": dict(sorted(by_frequency.items())),
            "worst_by_family": {
                fam: max((r["ratio"] for r in mine if _family(r) == fam), default=math.nan)
                for fam in ("pulse", "step", "sine", "worst direction")
            },
            "linear": linear[c],
            "linear_worst": linear_worst,
            "agreement": agreement,
        }
    return {
        "gamma": gamma,
        "certifies": (
            "gamma bounds the L2 gain from w to z = H s + D u_r of the link-error subsystem "
            "(16) under u_r with theta = u_f1 exactly (e1 = 0), for states inside the LMI box; "
            "it does not bound the closed loop's gain"
        ),
        "ratio": "sqrt(int |z_w - z_0|^2 dt / int |w|^2 dt) on the nominal plant, w = -tau_ext",
        "engine": _engine(),
        "base": {"t_end_note": "per signal", "controller_constants": asdict(base.backstepping)},
        "controllers": controllers_out,
    }


def l2gain_markdown(summary: dict) -> str:
    """The study as markdown (reads the summary; never simulates)."""
    gamma = summary["gamma"]
    lines = [
        "# The closed loop's L2 gain from w to z",
        "",
        f"gamma = {gamma:g} certifies: {summary['certifies']}. Each ratio below is one",
        "disturbance's sqrt(int |dz|^2 / int |w|^2), a lower bound of the closed loop's",
        "gain; the linear norms are those of "
        + (
            "the loop at rest linearised by central differences (its plant, MultibodyPlant "
            "links, does not convert to AutoDiffXd for Drake's `Linearize`)."
            if summary.get("poses")
            else "Drake's `Linearize` of the loop at rest."
        ),
        "",
        "| controller | worst ratio found | signal | pose (rad) | > gamma | worst linear "
        "H-inf norm (pose, Hz) | small-amplitude search / linear |",
        "|---|---|---|---|---|---|---|",
    ]
    for c, r in summary["controllers"].items():
        s = r["signal"] or {}
        what = _describe(s) if s else "n/a"
        pose = "n/a" if r["pose"] is None else _pose_text(r["pose"])
        lw = r["linear_worst"]
        lin = (
            "unstable at every pose" if lw is None
            else f"{lw['hinf_norm']:.3g} ({_pose_text(lw['pose'])[1:-1]}; "
            f"{lw['peak_hz']:.3g} Hz)"
        )  # fmt: skip
        ag = r["agreement"]
        agree = (
            "n/a"
            if ag is None
            else f"{ag['search_ratio_small_amplitude']:.4g} / "
            + (f"{ag['linear_hinf_norm']:.4g} ({100 * ag['relative_difference']:+.2f} %)")
        )
        lines.append(
            f"| {c} | {r['worst_ratio']:.4g} | {what} | {pose} | "
            f"{'yes' if r['above_gamma'] else 'no'} | {lin} | {agree} |"
        )
    lines += ["", "Worst ratio by family of signals:", ""]
    lines += [
        "| controller | pulse | step | sine | worst direction | runs (failed) |",
        "|---|---|---|---|---|---|",
    ]
    for c, r in summary["controllers"].items():
        fam = r["worst_by_family"]
        cells = " | ".join(f"{fam[k]:.4g}" for k in ("pulse", "step", "sine", "worst direction"))
        lines.append(f"| {c} | {cells} | {r['runs']} ({r['failed_runs']}) |")
    lines += ["", "Linear H-infinity norm at rest, by pose:", ""]
    poses = [tuple(p) for p in (summary.get("poses") or POSES)]
    names = [f"pose {k + 1}" if len(p) > 2 else f"q = ({p[0]:.2f}, {p[1]:.2f})"
             for k, p in enumerate(poses)]  # fmt: skip
    lines += ["| controller | " + " | ".join(names) + " |"]
    lines += ["|---|" + "---|" * len(poses)]
    for c, r in summary["controllers"].items():
        by_pose = {tuple(round(v, 6) for v in row["pose"]): row for row in r["linear"]}
        cells = []
        for p in poses:
            row = by_pose.get(tuple(round(v, 6) for v in p))
            cells.append(
                "" if row is None else (f"{row['hinf_norm']:.3g}" if row["stable"] else "unstable")
            )
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    if len(poses[0]) > 2:  # n joints: the poses named above
        lines += ["", "The poses (rad): " + "; ".join(
            f"pose {k + 1} = {_pose_text(p)}" for k, p in enumerate(poses)
        ) + " (1 and 2: the motion's start and end)."]  # fmt: skip
    return "\n".join(lines) + "\n"


def _pose_text(pose) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in pose) + ")"


def _describe(s: dict) -> str:
    if s.get("weights"):
        joints = "worst direction"
    else:
        joints = f"joint {s['joints'][0] + 1}" if len(s["joints"]) == 1 else "every joint"
    if s["shape"] == "pulse":
        ms = 1e3 * s["duration"]
        return f"pulse {s['amplitude']:g} N m, {ms:g} ms at {s['start']:g} s, {joints}"
    if s["shape"] == "step":
        return f"step {s['amplitude']:g} N m, {joints}"
    return f"sine {s['amplitude']:g} N m at {s['frequency']:.4g} Hz, {joints}"
