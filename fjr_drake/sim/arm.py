"""The scenario's own arm: its parameters, its H-infinity design and its tuned constants.

`resolve_scenario` turns a scenario with an `arm:` (docs/arm.md) into one every tool
runs as it is:

- a model file is loaded once through Drake's parser (`systems.arm_file`) and its
  ArmParams written into `arm.extracted` (so worker processes need not parse it);
- the constants listed in `by_rule` are computed by the tuning rules (docs/tuning.md)
  applied to the arm (`tuned_constants`);
- without a `design:` file, the LMI design is computed for the arm (`arm_design`):
  weights d, h and gamma by their rules, the speed bounds of the polytope from the
  trajectory and the disturbance (`design_bounds`), cached on disk under
  `cache_dir()/designs` by a hash of everything it depends on; `design:` then names
  the cached file.

The paper's arm (no `arm:`) is returned unchanged: its constants and its design are the
ones stored in the package.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

from fjr_drake import cache
from fjr_drake.cache import cache_dir, cache_subdir
from fjr_drake.design import tuning as rules
from fjr_drake.design.period import IMPROVED_LAM_MIN
from fjr_drake.design.result import LmiDesign
from fjr_drake.design.sdp import solve_design
from fjr_drake.design.spec import DesignSpec
from fjr_drake.errors import DesignError, ModelFileError, one_line
from fjr_drake.laws.baseline import best_omega, least_damping_ratio
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.designs import DesignChoice
from fjr_drake.scenario.scenario import Scenario, with_rule_values
from fjr_drake.scenario.signals import make_trajectory
from fjr_drake.sim.chain_arm import (
    chain_improved,
    chain_summary,
    resolve_chain_scenario,
    tuned_lines,
)
from fjr_drake.systems.arm_file import dropped_text, load_arm_model
from fjr_drake.systems.chain_file import ChainModel, load_chain_model

__all__ = [
    "DESIGN_CACHE_FORMAT",
    "KICK_MASS_FACTOR",
    "ROBUST_STIFFNESS_ERROR",
    "SPEED_MARGIN",
    "arm_base_spec",
    "arm_design",
    "arm_model",
    "arm_summary",
    "box_text",
    "design_bounds",
    "design_cache_path",
    "resolve_scenario",
    "tuned_constants",
]

#: Stored with each cached design; a change of the rules below changes it (and the hash).
DESIGN_CACHE_FORMAT = "fjr_drake.arm_design/2"
#: The speed bounds of the polytope cover the motion and the pulse's kick with this
#: factor to spare: the paper arm's bounds (8, 12) rad/s cover its largest kick (9.0
#: rad/s on joint 2 at mass x0.8) by 1.33 (spec.DEFAULT_DQ_MAX).
SPEED_MARGIN = 1.3
#: The kick is computed for the lightest plant of the paper's cases (mass x0.8): the
#: lighter the links, the faster the pulse throws them.
KICK_MASS_FACTOR = 0.8
#: k1 of rho2 bounds J^-1 dK (theta - q) for this relative stiffness error (the paper's
#: cases are +-20 %): k1 = ROBUST_STIFFNESS_ERROR * k_max / J_min.
ROBUST_STIFFNESS_ERROR = 0.2


# --------------------------------------------------------------------------
# The arm
# --------------------------------------------------------------------------


@functools.cache
def _load(spec_json: str):
    from fjr_drake.scenario.arm import ArmSpec

    mapping = json.loads(spec_json)
    for key in ("extracted", "extracted_frames", "extracted_limits"):
        mapping.pop(key, None)
    spec = ArmSpec.from_mapping(mapping)
    if spec.dynamics == "chain" or spec.joints or spec.weld:
        return chain_model_of(spec)
    try:
        return load_arm_model(spec.model, **spec.load_options())
    except (ModelFileError, ValueError) as planar:
        if spec.dynamics == "planar":
            raise
        # not a planar two-link arm (or not within its checks): the exact chain of its joints
        try:
            return chain_model_of(spec)
        except ModelFileError as chain:
            raise ModelFileError(f"{chain} (as a planar arm: {planar})") from None


def chain_model_of(spec):
    """The `systems.chain_file.ChainModel` of an `arm:` spec."""
    return load_chain_model(spec.model, **spec.chain_options())


def arm_model(scenario: Scenario):
    """The model file of the scenario's arm, loaded (cached): an `ArmModel` (the planar
    two-link closed forms) or a `ChainModel` (n joints); None without a file."""
    if not scenario.arm.model:
        return None
    return _load(json.dumps(scenario.arm.to_mapping(), sort_keys=True))


def tuned_constants(scenario: Scenario, arm: ArmParams | None = None) -> dict:
    """{"section.field": (value, reason)} of every TUNED_CONSTANTS entry for the arm."""
    arm = scenario.nominal if arm is None else arm
    lam = rules.lambda_rule(arm)
    alpha = rules.alpha_rule(arm)
    k_robust = ROBUST_STIFFNESS_ERROR * max(arm.k1, arm.k2) / min(arm.J1, arm.J2)
    qf = tuple(scenario.trajectory.qf)
    omega = best_omega(arm, q=qf)
    zeta = least_damping_ratio(omega, arm, qf)
    links = ", ".join(f"{m:.1f}" for m in lam["link_modes_rad_s"])
    motors = ", ".join(f"{m:.1f}" for m in alpha["motor_modes_rad_s"])
    return {
        "backstepping.lam": (
            [lam["lam"], lam["lam"]],
            f"the smallest multiple of {rules.LAMBDA_STEP:g} at or above the slowest link mode "
            f"sqrt(k_i / M_ii) ({links} rad/s)",
        ),
        "backstepping.alpha1": (
            alpha["alpha"],
            f"the smallest multiple of {rules.ALPHA_STEP:g} at or above the fastest motor "
            f"mode sqrt(k_i / J_i) ({motors} rad/s)",
        ),
        "backstepping.alpha2": (alpha["alpha"], "= alpha1"),
        "backstepping.k1": (
            k_robust,
            f"{ROBUST_STIFFNESS_ERROR:g} k_max / J_min, the bound of J^-1 dK (theta - q) at "
            f"+-{100 * ROBUST_STIFFNESS_ERROR:g} % stiffness",
        ),
        "improved.operating_q2": (
            float(qf[1]),
            "the trajectory's final q2, where the arm is held and loaded (the improved law's "
            "slow s-loop mode is fitted there)",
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


def design_bounds(scenario: Scenario, arm: ArmParams | None = None) -> dict:
    """The speed bounds dq_max of the polytope for the arm, with what they rest on: per
    joint, SPEED_MARGIN times the larger of the desired motion's peak speed and the
    pulse's kick (the impulse through M(q_f)^-1 of the mass x KICK_MASS_FACTOR plant,
    the links thrown before the springs act), rounded up to a whole rad/s. q2 keeps
    the whole circle (the certificate does not depend on the path)."""
    arm = scenario.nominal if arm is None else arm
    traj = make_trajectory(scenario.trajectory, scenario.t_end)
    t = np.linspace(traj.start_time(), traj.end_time(), 2001)
    speed = traj.MakeDerivative(1)
    peak = np.max(np.abs(np.hstack([speed.value(ti) for ti in t])), axis=1)
    dist = scenario.disturbance
    impulse = np.zeros(2)
    if dist.shape in ("pulse", "sine") and dist.on_link:
        weights = dist.weights or [1.0, 1.0]
        for j in dist.joints:
            impulse[j] = abs(dist.amplitude) * weights[j] * dist.duration
    light = arm.perturbed(mass=KICK_MASS_FACTOR)
    M = np.asarray(dyn.mass_matrix(np.asarray(scenario.trajectory.qf, float), light), float)
    kick = np.abs(np.linalg.solve(M, impulse))
    dq_max = [float(math.ceil(SPEED_MARGIN * max(p, k))) for p, k in zip(peak, kick, strict=True)]
    given = bool(scenario.design.dq_max)
    return {
        "dq_max": list(scenario.design.dq_max) if given else dq_max,
        "q2_range": [-math.pi, math.pi],
        "motion_peak_rad_s": peak.tolist(),
        "pulse_kick_rad_s": kick.tolist(),
        "rule_dq_max": dq_max,
        "given": given,
    }


def box_text(bounds: dict) -> str:
    """The speed box of `design_bounds` in the arm's terms: what set each joint's bound."""
    box = f"the box |dq| <= ({bounds['dq_max'][0]:g}, {bounds['dq_max'][1]:g}) rad/s"
    if bounds.get("given"):
        return box + " (design.dq_max)"
    why = []
    for j, (peak, kick) in enumerate(
        zip(bounds["motion_peak_rad_s"], bounds["pulse_kick_rad_s"], strict=True)
    ):
        if kick > peak:
            why.append(f"the pulse kicks link {j + 1} to {kick:.3g} rad/s")
        else:
            why.append(f"the motion moves link {j + 1} at up to {peak:.3g} rad/s")
    return f"{box} ({SPEED_MARGIN:g} x the larger of: {'; '.join(why)})"


def _base_spec(scenario: Scenario, arm: ArmParams, bounds: dict) -> DesignSpec:
    return dataclasses.replace(
        DesignSpec(),
        params=arm,
        dq_max=list(bounds["dq_max"]),
        q2_range=list(bounds["q2_range"]),
        nominal_q2=float(scenario.trajectory.q0[1]),
        solver=scenario.design.solver,
        gamma=scenario.design.gamma,
    )


def arm_base_spec(scenario: Scenario) -> DesignSpec:
    """The DesignSpec of the scenario's arm before its weights: the arm, the polytope of
    `design_bounds`, the gain reported at the trajectory's start."""
    arm = scenario.nominal
    return _base_spec(scenario, arm, design_bounds(scenario, arm))


def _design_key(base: DesignSpec) -> str:
    """The hash of everything the design depends on: the base spec (the arm, the bounds,
    the solver and its margins, the sample count ...) and the rules' constants."""
    inputs = {
        "format": DESIGN_CACHE_FORMAT,
        "spec": base.to_dict(),
        "rules": {
            "MAX_GAIN_ENTRY": rules.MAX_GAIN_ENTRY,
            "GAIN_SLACK": rules.GAIN_SLACK,
        },
    }
    text = json.dumps(inputs, sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def design_cache_path(scenario: Scenario, arm: ArmParams | None = None) -> Path:
    """Where the arm's design is (or will be) cached."""
    arm = scenario.nominal if arm is None else arm
    base = _base_spec(scenario, arm, design_bounds(scenario, arm))
    return cache_dir() / "designs" / f"arm_{_design_key(base)}.json"


def arm_design(scenario: Scenario, progress=None) -> tuple[LmiDesign, Path, dict]:
    """(design, its cache file, the record) of the scenario's arm: computed once by the
    rules (d, h, gamma of `design.tuning`, bounds of `design_bounds`), then read back.
    The record says whether it was computed ("computed": True) or reused."""
    arm = scenario.nominal
    bounds = design_bounds(scenario, arm)
    base = _base_spec(scenario, arm, bounds)
    key = _design_key(base)
    path = cache_subdir("designs") / f"arm_{key}.json"
    text = cache.verified(path, key)  # None: absent, or bad (then removed, with one line)
    if text is not None:
        record = json.loads(text).get("arm_design", {})
        design = LmiDesign.from_json(text.decode())
        return design, path, {**record, "computed": False, "path": str(path)}
    say = progress or (lambda _msg: None)
    say(f"designing the arm's H-infinity gain (cached as {path})")
    start = time.perf_counter()
    d = rules.input_weight_rule(arm)
    given = scenario.design.gamma
    try:
        probe = dataclasses.replace(
            base, **_weights(rules.PROBE_TAU * d, d), gamma=None, adversarial_starts=0
        )
        gamma_min = solve_design(probe).gamma_min
        if given is not None and given <= gamma_min:
            raise ValueError(
                f"the arm's H-infinity design: design.gamma = {given:g} is not above "
                f"{gamma_min:.4g}, the smallest gamma (19) allows on {box_text(bounds)}: "
                f"raise design.gamma above {gamma_min:.3g} (or remove it: the rule picks "
                "one), or lower the stiffness ratio k_max / k_min, which sets the bound"
            )
        h_record = rules.state_weight_rule(arm, d, given or 2.0 * gamma_min, base=base)
        h = h_record["h"]
        if given is None:
            g_record = rules.gamma_rule(arm, h, d, base=base)
        else:
            g_record = {"gamma": given, "gamma_min": gamma_min, "given": True}
        gamma = g_record["gamma"]
        design = solve_design(dataclasses.replace(base, **_weights(h, d), gamma=gamma))
    except DesignError as exc:
        raise ValueError(
            f"the arm's H-infinity design failed on {box_text(bounds)}: {one_line(exc)}; "
            "lower disturbance.amplitude, set design.dq_max (rad/s), raise design.gamma or "
            "choose design.solver"
        ) from None
    record = {
        "format": DESIGN_CACHE_FORMAT,
        "d": d,
        "h": h,
        "gamma": gamma,
        "gamma_min": g_record["gamma_min"],
        "bounds": bounds,
        "rules": {"h": h_record, "gamma": g_record},
        "seconds": time.perf_counter() - start,
    }
    # atomic, with its manifest: a concurrent run reads the old or the whole new file
    cache.publish(path, design.to_json({"arm_design": record}).encode(), key)
    say(f"design done in {record['seconds']:.1f} s")
    return design, path, {**record, "computed": True, "path": str(path)}


def _weights(h: float, d: float) -> dict:
    spec = DesignSpec.from_weights(h, d)
    return {"H": spec.H, "D": spec.D}


# --------------------------------------------------------------------------
# The scenario
# --------------------------------------------------------------------------


def resolve_scenario(scenario: Scenario, progress=None, record: dict | None = None) -> Scenario:
    """The scenario with its arm's parameters, tuned constants and design filled in
    (see the module docstring); the paper's arm is returned as it is. `record`, when
    given, receives what was derived (the arm, the constants with their reasons, the
    design's record)."""
    if scenario.is_paper_arm:
        return scenario
    if scenario.controller == "paper_robust":
        raise ValueError(PAPER_ROBUST_REFUSAL)
    sc = scenario
    if sc.arm.is_chain:
        return resolve_chain_scenario(sc, None, progress, record)
    if sc.arm.model and not sc.arm.extracted:
        model = arm_model(sc)
        if isinstance(model, ChainModel):
            return resolve_chain_scenario(sc, model, progress, record)
        arm = dataclasses.replace(sc.arm, extracted=model.params.to_vector())
        sc = dataclasses.replace(sc, arm=arm)
        if record is not None:
            record["arm_file"] = {
                "path": model.path,
                "sources": dict(model.sources),
                "dropped": dict(model.dropped),
                "text": dropped_text(model.dropped),
            }
    arm = sc.nominal
    if record is not None:
        record["arm"] = arm.to_mapping()
    if sc.by_rule:
        sc, tuned = with_rule_values(sc, tuned_constants(sc, arm))
        if record is not None:
            record["tuned"] = tuned
    if not sc.design.file:
        design, path, design_record = arm_design(sc, progress)
        sc = dataclasses.replace(sc, design=DesignChoice(file=str(path)))
        if record is not None:
            c = design.certificate
            record["design"] = {
                **design_record,
                "gain_norm": design.gain_norm,
                "gain_norm_max": design.gain_norm_max,
                "max_vertex_eig": c.max_vertex_eig,
                "worst_sampled_eig": c.worst_sampled_eig,
                "adversarial_eig": c.adversarial_eig,
            }
    if sc.controller == "improved":
        sc, improved = arm_improved(sc, progress)
        if record is not None:
            record["improved"] = improved
    return sc


#: Why `controller: paper_robust` is refused on another arm than the paper's.
PAPER_ROBUST_REFUSAL = (
    "controller 'paper_robust' (III.C as written) keeps bounding constants measured along "
    "its own runs on the paper's arm (c11, d1, d2, k1, k3, eps1, eps2: docs/paper_robust.md); "
    "on another arm nothing sizes them, so it is not run there: use controller proposed "
    "(the paper's law with its constants by the rules) or improved"
)


def arm_improved(scenario: Scenario, progress=None) -> tuple[Scenario, dict]:
    """(scenario, record): the improved law's period rule on the scenario's (resolved) arm,
    its design solved, verified and cached (`improved.design` of the returned scenario
    names the file), and what the arm gave the rule (`design.period.improved_record`).
    Raises ValueError, one line in the arm's terms, where the rule cannot design the law."""
    from fjr_drake.design.period import improved_design, improved_gains
    from fjr_drake.scenario.designs import scenario_design

    if dyn.is_chain(scenario.nominal):
        return chain_improved(scenario, progress)
    say = progress or (lambda _msg: None)
    base = scenario_design(scenario).spec
    constants = scenario.improved
    if constants.design or constants.lmi_rule != "compress":  # a given design, or no cache
        return scenario, _improved_summary(scenario, base, None)
    key = {
        "format": DESIGN_CACHE_FORMAT,
        "base": base.to_dict(),
        "improved": dataclasses.asdict(constants),
        "control_period": scenario.realism.control_period,
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=float).encode()).hexdigest()
    path = cache_subdir("designs") / f"improved_{digest[:20]}.json"
    start = time.perf_counter()
    # absent, or bad (then removed, with one line): computed again
    computed = cache.verified(path, digest[:20]) is None
    if computed:
        try:
            gains = improved_gains(constants, scenario.realism.control_period, base)
            say(
                f"designing the improved law's gain (period rule, T_d = "
                f"{1e3 * gains.design_period:.3g} ms; cached as {path})"
            )
            design = improved_design(gains, base)
        except DesignError as exc:
            raise ValueError(
                f"controller 'improved': its period rule finds no design on this arm: "
                f"{one_line(exc)}"
            ) from None
        # atomic, with its manifest, as the arm's design
        cache.publish(path, design.to_json().encode(), digest[:20])
    sc = dataclasses.replace(scenario, improved=dataclasses.replace(constants, design=str(path)))
    record = _improved_summary(sc, base, time.perf_counter() - start)
    return sc, {**record, "computed": computed, "path": str(path)}


def _improved_summary(scenario: Scenario, base: DesignSpec, seconds) -> dict:
    """The record of the improved law's rule on the arm; refuses (ValueError) a Lambda
    below IMPROVED_LAM_MIN."""
    from fjr_drake.design.period import improved_record
    from fjr_drake.scenario.designs import improved_rule

    gains, design = improved_rule(scenario)
    record = improved_record(scenario.improved, scenario.realism.control_period, base)
    lam = gains.lam[0]
    if lam < IMPROVED_LAM_MIN:
        raise ValueError(
            f"controller 'improved': this arm's s-loop reaches a slow mode of only "
            f"{record.get('slow_mode_reached', float('nan')):.3g} 1/s at q2 = "
            f"{scenario.improved.operating_q2:.3g} rad (the rule asks rho Lambda = "
            f"{record.get('slow_mode_target', float('nan')):.3g} 1/s), so its e-loop would be "
            f"Lambda = {lam:.3g} 1/s, below {IMPROVED_LAM_MIN:.3g} 1/s (a 0.1 rad error would "
            "take more than 0.6 s to recover): use controller proposed, or a shorter "
            "improved.period"
        )
    record.update(
        lam=lam,
        operating_q2=scenario.improved.operating_q2,
        alpha=gains.alpha1,
        compression=gains.compression,
        gain_norm=design.gain_norm,
    )
    if seconds is not None:
        record["seconds"] = seconds
    return record


def arm_summary(record: dict) -> str:
    """What `resolve_scenario` derived for an arm (its `record`), as text lines."""
    if not record:
        return "arm: the paper's (its stored design and constants)"
    if "joints" in record.get("arm", {}):
        return chain_summary(record)
    arm = record.get("arm", {})
    lines = ["arm: " + ", ".join(f"{k} = {v:.4g}" for k, v in arm.items())]
    lines += tuned_lines(record)
    design = record.get("design")
    if design:
        b = design["bounds"]
        how = "computed" if design["computed"] else "reused from the cache"
        box = f"({b['dq_max'][0]:g}, {b['dq_max'][1]:g}) rad/s"
        if b.get("given"):
            box += " (design.dq_max)"
        else:
            box += f" = {SPEED_MARGIN:g} x max(motion peak, pulse kick)"
        lines += [
            f"  design ({how}: {design['path']}): d = {design['d']:.4g}, h = "
            f"{design['h']:.4g}, gamma = {design['gamma']:g} (smallest feasible "
            f"{design['gamma_min']:.4g})",
            f"    bounds: q2 in [{b['q2_range'][0]:.4g}, {b['q2_range'][1]:.4g}] rad, |dq| <= "
            f"{box}; motion peak ({b['motion_peak_rad_s'][0]:.3g}, "
            f"{b['motion_peak_rad_s'][1]:.3g}), pulse kick ({b['pulse_kick_rad_s'][0]:.3g}, "
            f"{b['pulse_kick_rad_s'][1]:.3g}) rad/s",
            f"    gain norm {design['gain_norm']:.4g} (max over q2 {design['gain_norm_max']:.4g});"
            f" certificate: max vertex eigenvalue {design['max_vertex_eig']:.3e}, worst sampled "
            f"{design['worst_sampled_eig']:.4g}, adversarial {design['adversarial_eig']:.4g}",
        ]
        h_rule = design.get("rules", {}).get("h", {})
        if h_rule.get("bound_met") is False:
            entry = h_rule["tried"][-1]["max_gain_entry"]
            lines.append(
                f"    the gain stays above {rules.MAX_GAIN_ENTRY:g} rad per rad/s at every h "
                f"({entry:.3g} at the smallest): its floor at this speed box, taken"
            )
    file = record.get("arm_file")
    if file:
        lines.append(f"  model file: {file['path']}; left out by the planar model: {file['text']}")
    improved = record.get("improved")
    if improved and "refused" in improved:
        lines.append(f"  improved law: refused ({improved['refused']})")
    elif improved:
        freq = ", ".join(f"{w:.4g}" for w in improved.get("motor_rad_s", []))
        capped = improved.get("alpha_motor_cap", float("inf")) <= improved["alpha"]
        lines.append(
            f"  improved law (period rule): T_d = {1e3 * improved['design_period']:.3g} ms "
            f"(floor {1e3 * improved['period_floor']:.3g} ms from the motor frequencies "
            f"{freq} rad/s), alpha = {improved['alpha']:.4g}"
            + (" (3 x the slowest motor)" if capped else "")
            + f", Lambda = {improved['lam']:.4g} 1/s, h = {improved['state_weight']:.4g} (slow "
            f"s-loop mode asked {improved['slow_mode_target']:.4g} 1/s, reached "
            f"{improved['slow_mode_reached']:.4g} at q2 = {improved['operating_q2']:.3g})"
        )
    return "\n".join(lines)
