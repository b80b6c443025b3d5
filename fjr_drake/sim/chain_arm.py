"""A scenario's arm of n joints: its parameters, its sampled H-infinity design, its constants.

The counterpart of `sim.arm` (the planar two-link arms) for the arms `systems.chain_file`
loads: `resolve_chain_scenario` writes the file's chain into `arm.extracted` /
`arm.extracted_frames` (so worker processes need not parse it), checks the trajectory and
the disturbance against its n joints, sets the constants the tuning rules give for it
(`chain_tuned_constants`) and, without a `design:` file, computes its design by
`design.sampled` once and caches it (`chain_design`).

The design's inputs, stated in its record:

- the box: every joint's angle within the file's joint limits (the whole circle where it
  has none), every joint's speed within SPEED_MARGIN times the larger of the motion's
  peak and the pulse's kick (the impulse through M(q_f)^-1 of the mass x KICK_MASS_FACTOR
  plant), rounded up to a whole rad/s and at least MIN_SPEED_BOUND;
- the weights, in the arm's own units: D = [0; diag(k)], so that K (D^T D)^-1 K = I (the
  smallest gamma is then 1) and the s-loop matrix is X = B2 (D^T D)^-1 B2^T P = M^-2 P;
  H = [omega_s M(q0); 0]. At rest at q0, (9) then holds with P = omega_s M(q0)^2 /
  sqrt(1 - 1/gamma^2), whose s-loop modes are all omega_s / sqrt(1 - 1/gamma^2): every
  direction of the link errors is weighted to one rate. The rule's weight is W = M(q0)^-2
  (the shape of that Q), so that "the largest t with Q >= t W" does not ask the light
  wrist for the Q of the heavy shoulder. A uniform H = [h I; 0] does not: on a Panda
  (M_ii from 0.007 to 2.3 kg m^2) it put the s-loop's modes between 6 and 1e5 1/s, the
  wrist's so fast that an explicit integrator needed 150,000 steps for a 4 s run, and
  per-joint h_i = omega_s M_ii with W = I still left 400 to 1.6e5 1/s (the coupling of M
  and a W that ignores it); omega_s = S_LOOP_RATIO x Lambda; gamma = 2 x the smallest
  feasible at the design's first states.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import math
import time

import numpy as np

from fjr_drake import cache
from fjr_drake.design import tuning as rules
from fjr_drake.design.polytope import mismatch_factor
from fjr_drake.design.sampled import (
    SampledDesign,
    SampledSpec,
    solve_sampled_design,
)
from fjr_drake.errors import DesignError, one_line
from fjr_drake.laws.baseline import best_omega, least_damping_ratio
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.chain import ChainParams
from fjr_drake.scenario.arm import structure_frames
from fjr_drake.scenario.scenario import Scenario, default_simulator_config, with_rule_values
from fjr_drake.scenario.signals import make_trajectory
from fjr_drake.systems.chain_file import ChainModel, load_chain_model

__all__ = [
    "CHAIN_DESIGN_FORMAT",
    "MIN_SPEED_BOUND",
    "chain_design",
    "chain_design_bounds",
    "chain_improved",
    "chain_model",
    "chain_summary",
    "chain_tuned_constants",
    "check_limits",
    "resolve_chain_scenario",
    "tuned_lines",
]

CHAIN_DESIGN_FORMAT = "fjr_drake.chain_design/3"
#: The speed bounds cover the motion and the pulse's kick with this factor to spare (the
#: planar arms' `sim.arm.SPEED_MARGIN`).
SPEED_MARGIN = 1.3
#: The kick is computed for the lightest plant of the paper's cases (mass x0.8).
KICK_MASS_FACTOR = 0.8
#: rad/s: a joint that neither moves nor is kicked still moves through its neighbours'
#: coupling; its speed bound is at least this.
MIN_SPEED_BOUND = 1.0
#: omega_s = S_LOOP_RATIO x Lambda (the link-mode rule's Lambda of the arm): the rate every
#: joint's s-loop is weighted to, the improved law's rho (`laws.improved`, rho = 4: the e and
#: s loops of a joint are damped >= 0.72 down to a gain ratio of 1/3).
S_LOOP_RATIO = 4.0
#: k1 of rho2: J^-1 dK (theta - q) at +-20 % stiffness (as `sim.arm`).
ROBUST_STIFFNESS_ERROR = 0.2
#: The laws whose closed loop on n joints is stiff, and Drake's scheme the default path
#: takes for them where the scenario keeps the default simulator: one constant P of the
#: sampled design serves every pose of the box, so the s-loop's rates M(q)^-2 P spread
#: with the inertia (on the shipped Panda, 1.3e3 to 3.5e4 1/s at the motion's start, up
#: to 6.2e5 at its end). Measured there (nominal, 4 s, 2 loaded cores):
#: runge_kutta3 at accuracy 1e-4 had not finished after 10 minutes; radau3 7.1 s,
#: implicit_euler 9.2 s, both within 6.1e-7 rad of the fused engine. The improved law
#: and the baseline keep runge_kutta3 (radau3: 18.9 s against 2.2 s, 9.9 s against 1.35 s).
STIFF_LAWS = ("proposed", "ce")
STIFF_SCHEME = "radau3"


@functools.cache
def _load(spec_json: str) -> ChainModel:
    from fjr_drake.scenario.arm import ArmSpec

    mapping = json.loads(spec_json)
    for key in ("extracted", "extracted_frames", "extracted_limits"):
        mapping.pop(key, None)
    spec = ArmSpec.from_mapping(mapping)
    return load_chain_model(spec.model, **spec.chain_options())


def chain_model(scenario: Scenario) -> ChainModel:
    """The scenario's model file loaded as a chain (cached by its `arm:` spec)."""
    return _load(json.dumps(scenario.arm.to_mapping(), sort_keys=True))


def with_extracted(scenario: Scenario, model: ChainModel) -> Scenario:
    """The scenario with the chain written into its `arm:` (`extracted`, its frames, joints)."""
    import dataclasses

    arm = dataclasses.replace(
        scenario.arm,
        extracted=model.params.to_vector(),
        extracted_frames=structure_frames(model.params.structure),
        joints=list(model.joint_names),
        extracted_limits=np.asarray(model.limits, float).ravel().tolist(),
    )
    return dataclasses.replace(scenario, arm=arm)


def check_dimensions(scenario: Scenario, n: int) -> None:
    """The trajectory, the disturbance and the per-joint constants fit an arm of n joints."""
    traj = scenario.trajectory
    if len(traj.q0) != n:
        raise ValueError(
            f"trajectory.q0 and trajectory.qf have {len(traj.q0)} angles; the arm has {n} "
            "joints: give one per joint"
        )
    scenario.disturbance.check_joints(n)
    limit = scenario.realism.torque_limit
    if limit and len(limit) != n:
        raise ValueError(f"realism.torque_limit has {len(limit)} values; the arm has {n} joints")


def check_limits(scenario: Scenario, model: ChainModel) -> None:
    """The motion stays inside the file's joint limits (its `limits`), where they span
    less than a turn: the design's box is those limits, so a pose outside them would be
    neither reachable by the arm nor covered by the certificate."""
    traj = make_trajectory(scenario.trajectory, scenario.t_end)
    t = np.linspace(traj.start_time(), traj.end_time(), 201)
    q = np.hstack([traj.value(ti) for ti in t])
    for i, (name, (lo, hi)) in enumerate(zip(model.joint_names, model.limits, strict=True)):
        if hi - lo >= 2.0 * math.pi - 1e-12:
            continue  # a whole turn: every angle is one of the box's
        # 1e-9 rad: a pose written on the limit is inside it
        poses = {"q0": scenario.trajectory.q0[i], "qf": scenario.trajectory.qf[i]}
        bad = [(k, v) for k, v in poses.items() if not lo - 1e-9 <= v <= hi + 1e-9]
        outside = np.flatnonzero((q[i] < lo - 1e-9) | (q[i] > hi + 1e-9))
        if not bad and outside.size:  # the poses are inside, the motion between is not
            bad = [(f"the motion at t = {t[outside[0]]:.3g} s", q[i, outside[0]])]
        for where, value in bad[:1]:
            raise ValueError(
                f"trajectory: {where} puts joint {i} ('{name}') at {value:.4g} rad, outside "
                f"the file's limits [{lo:.4g}, {hi:.4g}] rad: choose trajectory.q0 and "
                "trajectory.qf inside them"
            )


# --------------------------------------------------------------------------
# The constants
# --------------------------------------------------------------------------


def chain_tuned_constants(scenario: Scenario, arm: ChainParams) -> dict:
    """{"section.field": (value, reason)} of every TUNED_CONSTANTS entry for the chain, by
    the rules of the planar arm (`sim.arm.tuned_constants`) written for n joints."""
    n = arm.n
    q0 = np.asarray(scenario.trajectory.q0, float)
    M = np.asarray(dyn.mass_matrix(q0, arm), float)
    k = np.asarray(arm.stiffness, float)
    J = np.asarray(arm.motor_inertia, float)
    link_modes = np.sqrt(k / np.diag(M))
    motor_modes = np.sqrt(k / J)
    lam = rules.LAMBDA_STEP * math.ceil(float(np.min(link_modes)) / rules.LAMBDA_STEP)
    alpha = rules.ALPHA_STEP * math.ceil(float(np.max(motor_modes)) / rules.ALPHA_STEP)
    qf = tuple(scenario.trajectory.qf)
    omega = best_omega(arm, q=qf)
    zeta = least_damping_ratio(omega, arm, qf)
    return {
        "backstepping.lam": (
            [lam] * n,
            f"the smallest multiple of {rules.LAMBDA_STEP:g} at or above the slowest link mode "
            f"sqrt(k_i / M_ii(q0)) ({', '.join(f'{m:.1f}' for m in link_modes)} rad/s)",
        ),
        "backstepping.alpha1": (
            alpha,
            f"the smallest multiple of {rules.ALPHA_STEP:g} at or above the fastest motor "
            f"mode sqrt(k_i / J_i) ({', '.join(f'{m:.1f}' for m in motor_modes)} rad/s)",
        ),
        "backstepping.alpha2": (alpha, "= alpha1"),
        "backstepping.k1": (
            ROBUST_STIFFNESS_ERROR * float(k.max() / J.min()),
            f"{ROBUST_STIFFNESS_ERROR:g} k_max / J_min, the bound of J^-1 dK (theta - q) at "
            f"+-{100 * ROBUST_STIFFNESS_ERROR:g} % stiffness",
        ),
        "improved.operating_q2": (
            float(qf[1]),
            "the final pose's second angle (unused on an arm of n joints: its improved law is "
            "fitted at the whole final pose trajectory.qf)",
        ),
        "baseline.omega": (
            omega,
            "the bandwidth with the best least damping ratio of the linearised error "
            f"dynamics at the final pose (laws.baseline.best_omega): {zeta:.3g}"
            + ("" if zeta > 0.0 else ", NOT STABLE: no bandwidth on the grid stabilises it"),
        ),
    }


# --------------------------------------------------------------------------
# The design
# --------------------------------------------------------------------------


def chain_design_bounds(scenario: Scenario, arm: ChainParams, limits=None) -> dict:
    """The box of the sampled design (module docstring), with what it rests on."""
    n = arm.n
    traj = make_trajectory(scenario.trajectory, scenario.t_end)
    t = np.linspace(traj.start_time(), traj.end_time(), 2001)
    speed = traj.MakeDerivative(1)
    peak = np.max(np.abs(np.hstack([speed.value(ti) for ti in t])), axis=1)
    dist = scenario.disturbance
    impulse = np.zeros(n)
    if dist.shape in ("pulse", "sine") and dist.on_link:
        impulse = np.abs(dist.vector(n)) * dist.duration
    light = arm.perturbed(mass=KICK_MASS_FACTOR)
    M = np.asarray(dyn.mass_matrix(np.asarray(scenario.trajectory.qf, float), light), float)
    kick = np.abs(np.linalg.solve(M, impulse))
    dq_max = [
        max(MIN_SPEED_BOUND, float(math.ceil(SPEED_MARGIN * max(p, k))))
        for p, k in zip(peak, kick, strict=True)
    ]
    q_range = np.tile([-math.pi, math.pi], (n, 1)) if limits is None else np.asarray(limits)
    return {
        "dq_max": dq_max,
        "q_range": np.asarray(q_range, float).tolist(),
        "motion_peak_rad_s": peak.tolist(),
        "pulse_kick_rad_s": kick.tolist(),
    }


def _gamma_floor(arm: ChainParams, d: float, stiffness_min: float = 1.0) -> float:
    """The smallest gamma any design can have (at dq = 0 (19) needs 1/gamma^2 below
    lambda_min(-rho K (D^T D)^-1 K), rho = -1 for the nominal plant): d / k_min."""
    k = np.asarray(arm.stiffness, float) * stiffness_min
    rho = mismatch_factor(1.0, stiffness_min)
    return 1.0 / math.sqrt(-rho * float(np.min(k * k)) / d**2)


def _weights(arm: ChainParams, q_nominal, omega_s: float | None = None) -> dict:
    """The weights (module docstring): D = [0; diag(k)], H = [omega_s M(q_nominal); 0] and
    the rule's weight W = M(q_nominal)^-2, the shape of the decoupled design's Q; omega_s
    is S_LOOP_RATIO x the link-mode rule's Lambda unless given."""
    k = np.asarray(arm.stiffness, float)
    M = np.asarray(dyn.mass_matrix(np.asarray(q_nominal, float), arm), float)
    if omega_s is None:
        link_modes = np.sqrt(k / np.diag(M))
        lam = rules.LAMBDA_STEP * math.ceil(float(np.min(link_modes)) / rules.LAMBDA_STEP)
        omega_s = S_LOOP_RATIO * lam
    weight = np.linalg.inv(M @ M)
    return {
        "d": k.tolist(),
        "h": (omega_s * M).tolist(),
        "omega_s": float(omega_s),
        "q_weight": (weight / np.max(np.linalg.eigvalsh(weight))).tolist(),
    }


def _key(inputs: dict) -> str:
    text = json.dumps(inputs, sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _cached_design(
    arm: ChainParams, bounds: dict, q_nominal, weights: dict, what: str, progress=None
) -> tuple[SampledDesign, str, dict]:
    """(design, its cache file, the record): the sampled design of `arm` in the box
    `bounds` with `weights` (`_weights`), computed once and cached with its manifest."""
    q_nominal = np.asarray(q_nominal, float)
    inputs = {
        "format": CHAIN_DESIGN_FORMAT,
        "arm": [arm.structure.key(), arm.to_vector()],
        "bounds": bounds,
        "nominal_q": q_nominal.tolist(),
        "weights": weights,
    }
    key = _key(inputs)
    path = cache.cache_subdir("designs") / f"chain_{key}.json"
    text = cache.verified(path, key)
    if text is not None:
        data = json.loads(text)
        design = SampledDesign.from_dict(data, arm)
        return design, str(path), {**data.get("record", {}), "computed": False, "path": str(path)}
    say = progress or (lambda _msg: None)
    say(f"designing {what} at sampled states (cached as {path})")
    start = time.perf_counter()
    spec = SampledSpec(
        params=arm, h=weights["h"], d=weights["d"], gamma=None, q_weight=weights["q_weight"],
        q_range=np.asarray(bounds["q_range"]), dq_max=np.asarray(bounds["dq_max"]),
        nominal_q=q_nominal,
    )  # fmt: skip
    design = solve_sampled_design(spec, progress=say)
    record = {
        "format": CHAIN_DESIGN_FORMAT,
        "d": weights["d"],
        "h": weights["h"],
        "omega_s": weights["omega_s"],
        "nominal_q": q_nominal.tolist(),
        "gamma": design.gamma,
        "gamma_min": design.gamma_min,
        "bounds": bounds,
        "seconds": time.perf_counter() - start,
    }
    design = SampledDesign(**{**design.__dict__, "record": record})
    cache.publish(path, design.to_json().encode(), key)
    say(f"design done in {record['seconds']:.1f} s")
    return design, str(path), {**record, "computed": True, "path": str(path)}


def chain_design(scenario: Scenario, limits=None, progress=None) -> tuple[SampledDesign, str, dict]:
    """(design, its cache file, the record) of the scenario's chain for the paper's law,
    weighted at the trajectory's start q0, computed once."""
    arm = scenario.nominal
    bounds = chain_design_bounds(scenario, arm, limits)
    q0 = np.asarray(scenario.trajectory.q0, float)
    weights = _weights(arm, q0)
    return _cached_design(arm, bounds, q0, weights, "the arm's H-infinity gain", progress)


def chain_improved(scenario: Scenario, progress=None, limits=None) -> tuple[Scenario, dict]:
    """(scenario, record): the improved law's period rule on the scenario's (resolved)
    chain. The rule's T_d, alpha, cap c^-1 and Lambda are the planar arm's
    (`design.period.chain_rule`); its design is the chain's sampled design with every
    direction of the s-loop weighted to the cap at the operating pose q_f (H = [cap
    M(q_f); 0], W = M(q_f)^-2), so that the compressed s-loop's slow mode is at least
    cap / 2 >= rho Lambda there; Lambda is lowered where the design falls short
    (`design.period.chain_gains`). The design is cached and named by `improved.design`.
    Raises ValueError, one line, where the rule cannot design the law on this arm."""
    import dataclasses

    from fjr_drake.design.period import IMPROVED_LAM_MIN, chain_rule
    from fjr_drake.scenario.designs import chain_improved_rule

    c = scenario.improved
    if c.lmi_rule != "compress":
        raise ValueError(
            f"controller 'improved': improved.lmi_rule {c.lmi_rule!r} is the two-link arms' "
            "rate-bound design; on an arm of n joints use lmi_rule: compress"
        )
    arm = scenario.nominal
    qf = np.asarray(scenario.trajectory.qf, float)
    record: dict = {"operating_q": qf.tolist()}
    sc = scenario
    if not c.design:
        numbers, _ = chain_rule(c, scenario.realism.control_period, arm)
        bounds = chain_design_bounds(scenario, arm, limits)
        weights = _weights(arm, qf, omega_s=numbers["cap"])
        try:
            _design, path, design_record = _cached_design(
                arm, bounds, qf, weights, "the improved law's H-infinity gain", progress
            )
        except DesignError as exc:
            raise ValueError(
                f"controller 'improved': its period rule finds no design on this arm: "
                f"{one_line(exc)}"
            ) from None
        sc = dataclasses.replace(scenario, improved=dataclasses.replace(c, design=path))
        record.update(computed=design_record["computed"], path=path)
        record["seconds"] = design_record["seconds"]
    gains, design, rule = chain_improved_rule(sc)
    lam = gains.lam[0]
    if lam < IMPROVED_LAM_MIN:
        raise ValueError(
            f"controller 'improved': this arm's s-loop reaches a slow mode of only "
            f"{rule['slow_mode_reached']:.3g} 1/s at the final pose (the rule asks rho "
            f"Lambda = {rule['slow_mode_target']:.3g} 1/s), so its e-loop would be "
            f"Lambda = {lam:.3g} 1/s, below {IMPROVED_LAM_MIN:.3g} 1/s: use controller "
            "proposed, or a shorter improved.period"
        )
    record.update(
        rule,
        lam=lam,
        alpha=gains.alpha1,
        compression=gains.compression,
        design_period=gains.design_period,
        gamma=design.gamma,
        gain_norm=design.gain_norm,
    )
    return sc, record


# --------------------------------------------------------------------------
# The scenario
# --------------------------------------------------------------------------


def resolve_chain_scenario(
    scenario: Scenario, model: ChainModel | None, progress=None, record: dict | None = None
) -> Scenario:
    """`sim.arm.resolve_scenario` for a chain (module docstring); `model` is the loaded
    file (None when the scenario already carries the extracted chain)."""
    import dataclasses

    sc = scenario if model is None else with_extracted(scenario, model)
    arm = sc.nominal
    check_dimensions(sc, arm.n)
    if record is not None:
        record["arm"] = {"joints": list(arm.structure.joint_names), **arm.to_dict()}
        if model is not None:
            record["dropped"] = model.dropped()
    if sc.by_rule:
        sc, tuned = with_rule_values(sc, chain_tuned_constants(sc, arm))
        if record is not None:
            record["tuned"] = tuned
    # the file's limits, or in a worker those the loader wrote beside the extracted chain
    limits = model.limits if model is not None else sc.arm.extracted_limits or None
    if limits is not None:
        limits = np.asarray(limits, float).reshape(arm.n, 2)
    if model is not None:
        check_limits(sc, model)
    if not sc.design.file:
        design, path, design_record = chain_design(sc, limits, progress)
        sc = dataclasses.replace(sc, design=dataclasses.replace(sc.design, file=path))
        if record is not None:
            record["design"] = {
                **design_record,
                "gain_norm": design.gain_norm,
                "gain_norm_max": design.gain_norm_max,
                "worst_sampled_eig": design.worst_sampled,
                "adversarial_eig": design.adversarial,
                "certificate": "sampled (evidence, not a proof)",
            }
    if sc.controller == "improved":
        sc, improved = chain_improved(sc, progress, limits)
        if record is not None:
            record["improved"] = improved
    if sc.controller in STIFF_LAWS and repr(sc.simulator) == repr(default_simulator_config()):
        config = copy.copy(sc.simulator)
        config.integration_scheme = STIFF_SCHEME
        sc = dataclasses.replace(sc, simulator=config)
        if record is not None:
            record["simulator"] = (
                f"simulator.integration_scheme = {STIFF_SCHEME} (the default path; a "
                "scenario's own simulator: keys are kept): the paper's law on n joints is "
                "stiff (its s-loop's constant P meets M(q)^-2 at every pose of the box)"
            )
    return sc


def tuned_lines(record: dict) -> list[str]:
    """The constants the rules set (`record["tuned"]`), one summary line each."""
    lines = []
    for name, entry in record.get("tuned", {}).items():
        value = entry["value"]
        shown = ", ".join(f"{v:.4g}" for v in value) if isinstance(value, list) else f"{value:.4g}"
        lines.append(f"  {name} = {shown}: {entry['rule']}")
    return lines


def chain_summary(record: dict) -> str:
    """What `resolve_chain_scenario` derived (its `record`), as text lines."""
    arm = record.get("arm", {})
    joints = arm.get("joints", [])
    lines = [f"arm: {len(joints)} joints ({', '.join(joints)})"]
    for key in ("mass", "stiffness", "motor_inertia", "damping"):
        if key in arm:
            lines.append(f"  {key}: {', '.join(f'{v:.4g}' for v in arm[key])}")
    for line in record.get("dropped", []):
        lines.append(f"  {line}")
    lines += tuned_lines(record)
    design = record.get("design")
    if design:
        b = design["bounds"]
        how = "computed" if design["computed"] else "reused from the cache"
        lines += [
            f"  design ({how}: {design['path']}): LMIs at sampled states, D = [0; diag(k)], "
            f"H = [{design['omega_s']:g} 1/s x M(q0); 0], gamma = {design['gamma']:.4g} "
            f"(smallest feasible {design['gamma_min']:.4g})",
            f"    bounds: |dq| <= ({', '.join(f'{v:g}' for v in b['dq_max'])}) rad/s = "
            f"{SPEED_MARGIN:g} x max(motion peak, pulse kick), at least {MIN_SPEED_BOUND:g}",
            f"    gain norm {design['gain_norm']:.4g} (max over the sampled poses "
            f"{design['gain_norm_max']:.4g}); sampled certificate: worst of (9) / m0^2 "
            f"{design['worst_sampled_eig']:.4g}, adversarial {design['adversarial_eig']:.4g}",
        ]
    if "simulator" in record:
        lines.append(f"  {record['simulator']}")
    improved = record.get("improved")
    if improved:
        how = "computed" if improved.get("computed") else "reused from the cache"
        lines += [
            f"  improved law: T_d = {1e3 * improved['design_period']:.3g} ms, alpha = "
            f"{improved['alpha']:.4g} 1/s, s-loop cap {1.0 / improved['compression']:.4g} 1/s, "
            f"Lambda = {improved['lam']:.4g} 1/s",
            f"    design ({how}: {improved.get('path', '')}): H = [cap x M(q_f); 0], gamma = "
            f"{improved['gamma']:.4g}; slow compressed s-loop mode at q_f "
            f"{improved['slow_mode_reached']:.4g} 1/s (the rule asks rho Lambda = "
            f"{improved['slow_mode_target']:.4g})",
        ]
    return "\n".join(lines)
