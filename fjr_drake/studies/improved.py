"""The improved law's studies (issue 12): its targets and the reasons for its constants.

Each study returns plain rows (the scripts in `scripts/` print and save them):

- `step_rows`: a 100 N m step on both joints from 2.3 s, on the link side, the motor side
  and both, nominal plant, continuous loop (fused engine); targets `STEP_TARGETS`.
- `corner_rows`: the 16 corners of +-level on mass, stiffness, motor inertia and
  damping, the paper's pulse, fused engine (or sampled, with a realism); targets
  `CORNER_TARGETS`, and every run's perturbed-case targets beside them.
- `paper_rows`: the paper's five plants (modular diagram by default): target 5 (the
  nominal case) and the cost (peak torque, torque variation) against the paper's law.
- `ablation_rows`: the final law against variants that change one constant.
- `margin_rows`: the linearised closed loop at rest at three poses, continuous and under
  a zero-order hold (the period rule's margin); `drive_margin_rows`: the same for the
  discrete controller of a drive (`laws.discrete`: speed sensors or the angle
  difference, with and without its delay's prediction), the loop linearised as the
  discrete map it is.
- `certificate_rows`: the L2 bound the compressed s-loop keeps, by sampling.

A run's row (`measure`) is `analysis.evaluate`'s, plus `settle_time` (|e| <= 1e-3 rad for
good after the disturbance's start) and `error_integral` (int e dt after it, per joint).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
from scipy.linalg import expm

from fjr_drake.analysis.evaluate import evaluate
from fjr_drake.analysis.metrics import error_integral, settle_time
from fjr_drake.analysis.targets import CORNER_TARGETS, STEP_TARGETS, missed, target_failures
from fjr_drake.codegen.functions import (
    backstepping_function,
    discrete_function,
    improved_function,
    plant_function,
)
from fjr_drake.design.period import (
    design_for_weight,
    improved_gain,
    improved_gains,
    sampled_gamma,
)
from fjr_drake.design.result import default_design
from fjr_drake.laws.backstepping import BacksteppingConstants
from fjr_drake.laws.discrete import DiscreteLaw, measurement_size
from fjr_drake.laws.improved import IMPROVED_STATE_SIZE, ImprovedConstants
from fjr_drake.laws.reference import REFERENCE_SIZE
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.output.jsonio import jsonable
from fjr_drake.scenario.realism import RealismSpec
from fjr_drake.scenario.scenario import (
    PAPER_CASES,
    PlantSpec,
    Scenario,
    dump_scenario,
    scenario_from_yaml,
)
from fjr_drake.scenario.signals import DisturbanceSpec
from fjr_drake.sim.diagram import discrete_law, load_gain
from fjr_drake.sim.simulate import simulate
from fjr_drake.studies.pool import map_in_pool

__all__ = [
    "ABLATION_CASES",
    "ABLATION_VARIANTS",
    "DRIVE_MODES",
    "FACTORS",
    "MARGIN_POSES",
    "STEP_SIDES",
    "ablation_rows",
    "certificate_rows",
    "corner_rows",
    "discrete_radius",
    "drive_margin_rows",
    "linearise",
    "longest_stable_period",
    "margin_rows",
    "measure",
    "paper_rows",
    "step_rows",
    "zoh_radius",
]

STEP_SIDES = ("link", "motor", "both")
FACTORS = ("mass", "stiffness", "motor_inertia", "damping")
#: One change of `ImprovedConstants` each (the final law: none).
ABLATION_VARIANTS = {
    "final law": {},
    "estimate frozen (no observer update)": dict(onset_ratio=1e-9, release_ratio=1e-9),
    "linear fast estimate (k_on = k_rel = 300)": dict(onset_ratio=15.0),
    "linear slow estimate (k_on = k_rel = 20)": dict(release_ratio=20.0 / 300.0),
    "alpha_ratio 0.2 (alpha = 150)": dict(alpha_ratio=0.2),
    "filter_ratio = release_ratio 0.5 (k_f = k_rel = 150)": dict(
        filter_ratio=0.5, release_ratio=0.5
    ),
    "rho 1 (h = 10, the paper's P)": dict(rho=1.0),
    "s_loop_ratio 1 (cap 750 1/s)": dict(s_loop_ratio=1.0),
    "lmi_rule rate_bound": dict(lmi_rule="rate_bound"),
    "reference_ratio 0.25 (k_ref = 5 1/s)": dict(reference_ratio=0.25),
    "smooth_ratio 0 (no second filter)": dict(smooth_ratio=0.0),
    "switch_width 3 N m": dict(switch_width=3.0),
}
#: (plant factors, disturbance changes) of each ablation case.
ABLATION_CASES = {
    "pulse nominal": ({}, {}),
    "pulse m1.2 k0.8": (dict(mass=1.2, stiffness=0.8), {}),
    "pulse m1.5 k0.5": (dict(mass=1.5, stiffness=0.5), {}),
    "pulse m0.5 k1.5 J1.5": (dict(mass=0.5, stiffness=1.5, motor_inertia=1.5), {}),
    "step link": ({}, dict(shape="step")),
    "step motor": ({}, dict(shape="step", side="motor")),
}
#: How a drive measures and waits (`drive_margin_rows`): the realism keys, and the
#: `laws.discrete.Sampling` switches of the ablation (prediction of the delay, the model's
#: acceleration in the angle difference).
DRIVE_MODES = {
    "speed sensors": (dict(speed="sensor"), {}),
    "speed sensors, 1 sample of delay": (dict(speed="sensor", delay_samples=1), {}),
    "speed sensors, 1 sample of delay, no prediction": (
        dict(speed="sensor", delay_samples=1),
        dict(predict=False),
    ),
    "angle difference": (dict(speed="difference"), {}),
    "angle difference, 1 sample of delay": (dict(speed="difference", delay_samples=1), {}),
    "angle difference without the model, 1 sample of delay": (
        dict(speed="difference", delay_samples=1),
        dict(speed_model=False),
    ),
    "the drive (difference, filter, 1 sample of delay)": (
        dict(speed="difference", delay_samples=1, speed_filter=500.0),
        {},
    ),
}
#: Rest poses of the margin study: the path's start (where the s-loop is fastest), a
#: middle pose and the final pose.
MARGIN_POSES = {
    "start (0, 0)": (0.0, 0.0),
    "middle (pi/2, pi/4)": (math.pi / 2, math.pi / 4),
    "final (pi, pi/2)": (math.pi, math.pi / 2),
}


# --------------------------------------------------------------------------- #
# Runs
# --------------------------------------------------------------------------- #


def measure(scenario_yaml: str) -> dict:
    """Simulate one scenario (YAML: it travels to worker processes) and return its row:
    `analysis.evaluate`'s, plus `settle_time` and `error_integral` after the disturbance's
    start, `side` and the plant's factors."""
    scenario = scenario_from_yaml(scenario_yaml)
    result = simulate(scenario)
    row = evaluate(result)
    t0 = scenario.disturbance.start
    e = result.q - result.q_desired
    fine = result.ok and result.t[-1] > t0
    row["settle_time"] = settle_time(result.t, e, t0) if fine else math.nan
    row["error_integral"] = error_integral(result.t, e, t0).tolist() if fine else [math.nan] * 2
    row["side"] = scenario.disturbance.side
    row["plant"] = [getattr(scenario.plant, f) for f in FACTORS]
    return jsonable(row)


def _run(scenarios, workers: int, progress: bool) -> list[dict]:
    texts = [dump_scenario(sc) for sc in scenarios]
    return map_in_pool(measure, texts, workers=workers, progress=progress, desc="simulating")


def step_rows(
    controllers=("improved", "proposed", "baseline"),
    sides=STEP_SIDES,
    workers: int = 2,
    progress: bool = False,
    amplitude: float = 100.0,
) -> list[dict]:
    """Target 1: a constant load on both joints from 2.3 s (module docstring)."""
    scenarios = [
        Scenario(
            name=f"step_{side}",
            controller=controller,
            engine="fused",
            disturbance=DisturbanceSpec(shape="step", side=side, amplitude=amplitude),
        )
        for controller in controllers
        for side in sides
    ]
    rows = _run(scenarios, workers, progress)
    for row in rows:
        failures = missed(row, STEP_TARGETS) if row["ok"] else [f"run failed: {row['error']}"]
        row["step_failures"], row["step_targets_met"] = failures, not failures
    return rows


def corner_rows(
    level: float = 0.2,
    controllers=("improved", "proposed"),
    workers: int = 2,
    progress: bool = False,
    corners=None,
    realism: RealismSpec | None = None,
    seed: int = 0,
) -> list[dict]:
    """Target 2: the 2^4 corners of +-level (module docstring); `corners` a subset.

    Continuous (fused engine) by default; with `realism`, the sampled controller with
    those sensors (the modular diagram; `seed` seeds the noise). Each row says whether
    it meets the corner targets (`corner_targets_met`) and every run's perturbed-case
    targets (`targets_met`)."""
    if corners is None:
        corners = list(itertools.product((1 - level, 1 + level), repeat=len(FACTORS)))
    scenarios = []
    for controller in controllers:
        for corner in corners:
            plant = PlantSpec(**dict(zip(FACTORS, corner, strict=True)))
            tags = "_".join(f"{a}{v:g}" for a, v in zip("mkJB", corner, strict=True))
            sc = Scenario(name=f"corner_{tags}", controller=controller, plant=plant, seed=seed)
            if realism is None:
                sc = replace(sc, engine="fused")
            else:
                sc = replace(sc, realism=realism)
            scenarios.append(sc)
    rows = _run(scenarios, workers, progress)
    for row in rows:
        failures = missed(row, CORNER_TARGETS) if row["ok"] else [f"run failed: {row['error']}"]
        row["corner_failures"], row["corner_targets_met"] = failures, not failures
        failures = target_failures(row, nominal=False) if row["ok"] else failures
        row["target_failures"], row["targets_met"] = failures, not failures
    return rows


def paper_rows(
    controllers=("improved", "proposed"),
    cases=tuple(PAPER_CASES),
    engine: str = "auto",
    workers: int = 2,
    progress: bool = False,
) -> list[dict]:
    """Target 5 and the cost: the paper's experiment (`engine` auto: the modular diagram)."""
    scenarios = [
        Scenario(name=case, controller=controller, plant=PAPER_CASES[case], engine=engine)
        for controller in controllers
        for case in cases
    ]
    return _run(scenarios, workers, progress)


def ablation_rows(
    variants=tuple(ABLATION_VARIANTS),
    cases=tuple(ABLATION_CASES),
    workers: int = 2,
    progress: bool = False,
) -> list[dict]:
    """The final law against one-change variants, on `ABLATION_CASES` (fused engine)."""
    scenarios = []
    for variant in variants:
        for case in cases:
            plant, disturbance = ABLATION_CASES[case]
            scenarios.append(
                Scenario(
                    name=case.replace(" ", "_"),
                    controller="improved",
                    engine="fused",
                    improved=ImprovedConstants(**ABLATION_VARIANTS[variant]),
                    plant=PlantSpec(**plant),
                    disturbance=DisturbanceSpec(**disturbance),
                )
            )
    rows = _run(scenarios, workers, progress)
    labels = [(v, c) for v in variants for c in cases]
    for row, (variant, case) in zip(rows, labels, strict=True):
        row["variant"], row["ablation_case"] = variant, case
    return rows


# --------------------------------------------------------------------------- #
# The period rule's margin: the linearised loop, continuous and sampled
# --------------------------------------------------------------------------- #


def _jacobian(f, x0, h=1e-6):
    return np.column_stack([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(x0.size)])


def linearise(law: str, q, period: float = 0.0):
    """(A, B, F) of the closed loop at rest at pose q, nominal plant: d/dt X = A X + B tau,
    tau = F X, X = [x, z] (z the improved law's observers, which integrate the applied
    torque), by central differences of the compiled plant and law. `law`: "proposed" or
    "improved" (designed by the rule for `period`)."""
    nominal = ArmParams()
    plant = plant_function()
    par = np.array(nominal.to_vector())
    x0 = dyn.static_equilibrium(np.asarray(q, float), nominal)
    ref = np.zeros(REFERENCE_SIZE)
    ref[0:2] = q
    tau0 = np.asarray(dyn.equilibrium_torque(np.asarray(q, float), nominal))
    if law == "improved":
        gains = improved_gains(control_period=period)
        f = improved_function(nominal, improved_gain(gains), gains)
        nz = IMPROVED_STATE_SIZE

        def control(X, applied):
            return f(np.concatenate([X[:8], ref, X[8:], applied, [1.0]]))

    elif law == "proposed":
        f = backstepping_function(nominal, load_gain(Scenario()), BacksteppingConstants())
        nz = 0

        def control(X, applied):
            return f(np.concatenate([X[:8], ref]))

    else:
        raise ValueError(f"law must be 'proposed' or 'improved', got {law!r}")
    # z = 0 is the observers' rest point there: at the nominal static equilibrium the
    # residual d = G - K (theta - q) is zero, and so are M dq and J dtheta
    X0 = np.concatenate([x0, np.zeros(nz)])

    def xdot(X, tau):
        out = [plant(np.concatenate([X[:8], tau, np.zeros(4), par]))]
        if nz:
            out.append(control(X, tau)[2:])
        return np.concatenate(out)

    A = _jacobian(lambda X: xdot(X, tau0), X0)
    B = _jacobian(lambda t: xdot(X0, t), tau0)
    F = _jacobian(lambda X: control(X, tau0)[:2], X0)
    return A, B, F


def zoh_radius(A, B, F, T: float) -> float:
    """Spectral radius of the exact zero-order-hold discretisation Phi + Gamma F at T."""
    n, m = B.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = A, B
    E = expm(big * T)
    return float(np.max(np.abs(np.linalg.eigvals(E[:n, :n] + E[:n, n:] @ F))))


def longest_stable_period(A, B, F, hi: float = 0.05, bisections: int = 50) -> float:
    """The longest T (bisection in log T, [1e-6, hi]) with `zoh_radius` < 1."""
    lo = 1e-6
    if zoh_radius(A, B, F, lo) >= 1.0:
        return 0.0
    if zoh_radius(A, B, F, hi) < 1.0:
        return hi
    for _ in range(bisections):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if zoh_radius(A, B, F, mid) < 1.0 else (lo, mid)
    return lo


def margin_rows(
    laws=(("proposed", 0.0), ("improved", 1e-3), ("improved", 2e-3)),
    poses=tuple(MARGIN_POSES),
    bisections: int = 50,
) -> list[dict]:
    """Per (law, design period) and pose: the fastest continuous mode, max |lambda| T_d,
    the ZOH spectral radius at 1 ms and 2 ms, and the longest stable period."""
    rows = []
    for law, period in laws:
        td = improved_gains(control_period=period).design_period if law == "improved" else None
        for pose in poses:
            A, B, F = linearise(law, MARGIN_POSES[pose], period)
            ev = np.linalg.eigvals(A + B @ F)
            fastest = float(np.max(np.abs(ev)))
            rows.append(
                {
                    "law": law if td is None else f"improved (T_d = {td * 1e3:g} ms)",
                    "pose": pose,
                    "max_real_part": float(np.max(ev.real)),
                    "fastest_mode": fastest,
                    "fastest_times_Td": None if td is None else fastest * td,
                    "radius_1ms": zoh_radius(A, B, F, 1e-3),
                    "radius_2ms": zoh_radius(A, B, F, 2e-3),
                    "longest_stable_T_ms": 1e3 * longest_stable_period(A, B, F, 0.05, bisections),
                }
            )
    return rows


# --------------------------------------------------------------------------- #
# The L2 bound of the compressed s-loop, by sampling
# --------------------------------------------------------------------------- #


def certificate_rows(bisections: int = 60, n_samples: int | None = None) -> list[dict]:
    """The smallest gamma for which the compressed law's dissipation inequality holds at
    the design's sampled states (`design.period.sampled_gamma`), for the paper's design
    and the improved law's (1 kHz), without and with the compression; judged with the
    design's own z, the paper's (h = 10) and h = 1."""
    g = improved_gains()
    rows = []
    for name, design, c in (
        ("paper's design (h = 10), law (10)", default_design(), 0.0),
        ("paper's design (h = 10), compressed", default_design(), g.compression),
        (f"improved design (h = {g.state_weight:.4g}), law (10)",
         design_for_weight(g.state_weight), 0.0),
        (f"improved design (h = {g.state_weight:.4g}), compressed",
         design_for_weight(g.state_weight), g.compression),
    ):  # fmt: skip
        spec = design.spec if n_samples is None else replace(design.spec, n_samples=n_samples)
        rows.append(
            {
                "design": name,
                "compression_s": c,
                "certified_gamma": design.gamma,
                "gamma_own_z": sampled_gamma(design.P, spec, c, None, bisections),
                "gamma_paper_z": sampled_gamma(design.P, spec, c, 10.0, bisections),
                "gamma_h1": sampled_gamma(design.P, spec, c, 1.0, bisections),
            }
        )
    return rows


# --------------------------------------------------------------------------- #
# The discrete controller of a drive, linearised as the discrete map it is
# --------------------------------------------------------------------------- #


def discrete_radius(law: DiscreteLaw, q, params: ArmParams | None = None) -> float:
    """Spectral radius of the drive's closed loop at rest at pose q: the plant (`params`,
    default the nominal arm) over one period under the held torque (its exact
    zero-order-hold discretisation, linearised) and the drive's step (`laws.discrete`,
    compiled), linearised by central differences at its rest point there: the state
    `initial_state` gives the nominal arm at rest on the reference (a rest point of the
    step, tests/laws/test_discrete.py)."""
    period = law.sampling.period
    true = law.nominal if params is None else params
    plant = plant_function()
    par = np.array(true.to_vector())
    x0 = dyn.static_equilibrium(np.asarray(q, float), true)
    tau0 = np.asarray(dyn.equilibrium_torque(np.asarray(q, float), true))

    def xdot(x, tau):
        return plant(np.concatenate([x, tau, np.zeros(4), par]))

    A = _jacobian(lambda x: xdot(x, tau0), x0)
    B = _jacobian(lambda t: xdot(x0, t), tau0)
    n, m = B.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = A, B
    E = expm(big * period)
    phi, gamma = E[:n, :n], E[:n, n:]
    step, initial = discrete_function(law)
    ny, nj = measurement_size(law), law.n_joints
    ref = np.zeros(REFERENCE_SIZE)
    ref[:nj] = q
    y0 = x0[:ny]
    w = initial(np.concatenate([y0, ref]))
    u0 = step(np.concatenate([y0, ref, w]))[:nj]

    def sample(X):
        out = step(np.concatenate([X[:ny], ref, X[n:]]))
        return np.concatenate([x0 + phi @ (X[:n] - x0) + gamma @ (out[:nj] - u0), out[nj:]])

    J = _jacobian(sample, np.concatenate([x0, w]))
    return float(np.max(np.abs(np.linalg.eigvals(J))))


def drive_margin_rows(
    modes=tuple(DRIVE_MODES),
    periods=(1e-3, 1.5e-3, 2e-3, 2.3e-3),
    poses=tuple(MARGIN_POSES),
    laws=(("improved", 1e-3), ("proposed", 0.0)),
) -> list[dict]:
    """Per law, drive mode and sampling period T: the largest spectral radius over the
    poses of the linearised discrete loop (`discrete_radius`), nominal plant. The
    improved law keeps the design of its period (`improved.period`) whatever T, so the
    columns are its margin; < 1: stable there."""
    rows = []
    for law_name, design in laws:
        for mode in modes:
            keys, switches = DRIVE_MODES[mode]
            radii = {}
            for period in periods:
                sc = Scenario(
                    controller=law_name,
                    improved=ImprovedConstants(period=design),
                    realism=RealismSpec(control_period=period, **keys),
                )
                law = discrete_law(sc)
                law = replace(law, sampling=replace(law.sampling, **switches))
                radii[f"{period * 1e3:g} ms"] = max(
                    discrete_radius(law, MARGIN_POSES[p]) for p in poses
                )
            rows.append({"law": law_name, "design_period": design, "mode": mode, **radii})
    return rows
