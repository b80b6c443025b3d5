"""The period rule: from a sampling period to every number of the improved law (issue 12).

`fjr lmi --period T` and a scenario's `realism.control_period` (or `improved.period`)
go through the same rule, `improved_gains(constants, T)`:

    T_d       = max(T, MIN_DESIGN_PERIOD)            (T = 0, continuous: 1 ms)
    omega_max = PERIOD_MARGIN / T_d                  (beta = 0.75)
    alpha1 = alpha2 = alpha_ratio omega_max,  k_f = filter_ratio alpha,
    k_rel = release_ratio alpha                      (motor loops, observers)
    1/c       = s_loop_ratio omega_max               (cap of the compressed s-loop)
    Lambda    = min(lam_max, 1 / (2 rho c))          (e-loop)
    k_on      = onset_ratio Lambda                   (estimate onset)
    h         = the smallest h >= 10 whose design (the paper's D, gamma and speed box,
                H = [h I; 0]) has its slow s-loop mode, compressed, >= rho Lambda at
                q2 = operating_q2 (`weight_for_slow_mode`)

(the ratios are `laws.improved.ImprovedConstants`, with their reasons). The margin: a
first-order mode -w under a zero-order hold of period T becomes z = 1 - w T, stable
for w T < 2; beta = 0.75 keeps every designed rate 2.7x inside that, and the
whole linearised loop's fastest mode is alpha = 0.3 / T_d (`scripts/period_margin.py`
measures the sampled loop's spectral radius; docs/improved.md).

The alternative `lmi_rule: rate_bound` (`period_spec`, `design_for_period`): no
compression, the LMI design whose fastest s-loop mode is <= omega_max, by bisection on
h; kept for the comparison (it misses targets, docs/improved.md).

What the compression keeps of the certificate (`compressed_hji_worst`,
`sampled_gamma`): with the same storage s^T P s, the dissipation inequality of (16)
for u_r = -G s, G = (D^T D)^-1 B2^T P (I + c X)^-1, reads at each state

    P A + A^T P + gamma^-2 P B1 B1^T P + H^T H - sym(2 P B2 G) + G^T D^T D G <= 0

(c = 0 is (9)); it is checked at sampled states, not at the vertices: an L2 bound
by sampling, not a vertex certificate.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math

import numpy as np

from fjr_drake.design.certificate import sample_states
from fjr_drake.design.polytope import state_matrices
from fjr_drake.design.result import LmiDesign, default_design, load_design
from fjr_drake.design.sdp import solve_design, solve_P
from fjr_drake.design.spec import DEFAULT_STATE_WEIGHT, DesignSpec, diagonal_weights
from fjr_drake.design.tuning import torque_scale
from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.improved import ImprovedConstants, ImprovedGains
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.params import ArmParams

__all__ = [
    "IMPROVED_LAM_MIN",
    "MIN_DESIGN_PERIOD",
    "PERIOD_H_RANGE",
    "PERIOD_MARGIN",
    "SLOW_MODE_H_RANGE",
    "arm_frequencies",
    "chain_gains",
    "chain_rule",
    "chain_s_loop_modes",
    "compressed_hji_worst",
    "design_for_period",
    "design_for_weight",
    "design_period",
    "improved_design",
    "improved_gain",
    "improved_gains",
    "improved_record",
    "link_frequencies",
    "motor_frequencies",
    "period_design_spec",
    "period_floor",
    "period_spec",
    "period_summary",
    "s_loop_modes",
    "s_loop_rates",
    "sampled_gamma",
    "slow_mode_range",
    "slow_mode_reach",
    "weight_for_slow_mode",
]

#: beta of the rule: every rate of the improved law is at most beta / T_d. A first-order
#: mode -w under a zero-order hold of period T becomes z = 1 - w T, stable for w T < 2;
#: beta = 0.75 keeps the fastest designed loop 2.7x inside that (module docstring).
PERIOD_MARGIN = 0.75
#: s. The rule never designs for a rate faster than 1 kHz: a faster loop would only raise
#: the gains (and the torque the pulse asks for), and T = 0 (a continuous scenario) is
#: designed for this period too, so that a continuous run tests the law a 1 kHz
#: controller deploys.
MIN_DESIGN_PERIOD = 1e-3
#: Bisection range of h of the rate-bound rule: the paper's h = 10 down to 0.2, below
#: which the rate no longer falls (held up by gamma and the Coriolis vertices).
PERIOD_H_RANGE = (0.2, DEFAULT_STATE_WEIGHT)
_PERIOD_BISECTIONS = 14
#: Bisection range of h of `weight_for_slow_mode`: the base design's own h up to this
#: factor times it (the paper's h = 10 up to 60, above which Clarabel ended some of the
#: designs "AlmostSolved" before the SDPs were solved in the arm's units). The gain grows
#: with h, so the range also bounds the torque the law asks for: an arm whose s-loop falls
#: short at its top gets a slower e-loop instead (`improved_gains`; on the Acrobot, with
#: alpha = 300 1/s, h = 15.3 h0 reached the slow mode, but its peak torque at mass x0.8 was
#: then 295 N m, against 119 with the slower e-loop and a limit of 278). 14 steps fix h to
#: ~3e-4 of the range.
SLOW_MODE_H_FACTOR = 6.0
SLOW_MODE_H_RANGE = (DEFAULT_STATE_WEIGHT, SLOW_MODE_H_FACTOR * DEFAULT_STATE_WEIGHT)
_SLOW_MODE_BISECTIONS = 14


#: alpha <= this times the arm's slowest motor frequency sqrt(k_i / J_i) on another arm than
#: the paper's. The motor loops' stiffness J alpha^2 then stays within 9 times the spring's:
#: the torque they ask grows like alpha^2, and past ~2.5 motor frequencies (the paper arm's
#: 300 1/s against 110 and 122 rad/s) a faster loop damps nothing more (docs/arm.md).
MOTOR_ALPHA_RATIO = 3.0


def design_period(period: float, floor: float = MIN_DESIGN_PERIOD) -> float:
    """The period the rule designs for: max(period, floor); 0 is continuous. `floor` is
    MIN_DESIGN_PERIOD, or an arm's shorter `period_floor`."""
    period = float(period)
    if not (math.isfinite(period) and period >= 0.0):
        raise ValueError(f"the design period must be a finite number >= 0 s, got {period!r}")
    return max(period, floor)


def motor_frequencies(K, J) -> np.ndarray:
    """rad/s, each motor's natural frequency against its spring with the link held,
    sqrt(K_ii / J_ii) (any number of joints: K and J are the stiffness and motor-inertia
    matrices of the model)."""
    return np.sqrt(np.diag(np.asarray(K, float)) / np.diag(np.asarray(J, float)))


def link_frequencies(M, K) -> np.ndarray:
    """rad/s, each link's natural frequency against its spring with the motor and the other
    joints held, sqrt(K_ii / M_ii), for the mass matrix M at a pose."""
    return np.sqrt(np.diag(np.asarray(K, float)) / np.diag(np.asarray(M, float)))


def arm_frequencies(arm: ArmParams, q=None) -> dict[str, list[float]]:
    """The arm's motor frequencies and its link frequencies stretched out (q = 0, the
    largest M_11 of the planar arm; or at the pose `q`), rad/s, from `model.dynamics`."""
    q = np.zeros(dyn.n_joints(arm)) if q is None else np.asarray(q, float)
    K = np.asarray(dyn.stiffness_matrix(arm), float)
    J = np.diag(np.asarray(dyn.motor_inertia(arm), float))
    M = np.asarray(dyn.mass_matrix(q, arm), float)
    return {
        "motor_rad_s": motor_frequencies(K, J).tolist(),
        "link_rad_s": link_frequencies(M, K).tolist(),
    }


def period_floor(arm: ArmParams | None, alpha_ratio: float) -> float:
    """The shortest period the rule designs for on `arm` (None: the paper's):
    MIN_DESIGN_PERIOD, or the period at which the motor loops alpha = alpha_ratio beta / T
    reach the arm's fastest motor frequency when a 1 kHz design would leave them slower
    (a stiff spring on a light motor). Motor loops slower than the motor they drive ring:
    on a 0.5 kg arm with 600 rad/s motors, 1 counted oscillation after the pulse at 1 ms
    (alpha = 300 1/s), none at 0.5 ms (alpha = 600 1/s) or 0.25 ms (docs/improved.md). The
    paper's arm (122.5 rad/s) keeps MIN_DESIGN_PERIOD."""
    if arm is None:
        return MIN_DESIGN_PERIOD
    fastest = max(arm_frequencies(arm)["motor_rad_s"])
    return min(MIN_DESIGN_PERIOD, alpha_ratio * PERIOD_MARGIN / fastest)


def _input_weight(spec: DesignSpec) -> float:
    """d of D = [0; d I] (the largest singular value of D)."""
    return float(np.sqrt(np.max(np.linalg.eigvalsh(spec.D_matrix.T @ spec.D_matrix))))


def _with_state_weight(spec: DesignSpec, h: float) -> DesignSpec:
    H, D = diagonal_weights(h, _input_weight(spec))
    return dataclasses.replace(spec, H=H, D=D)


# --------------------------------------------------------------------------- #
# The s-loop of a design
# --------------------------------------------------------------------------- #


def s_loop_rates(P, spec: DesignSpec, n: int = 721) -> np.ndarray:
    """The fastest mode (1/s) of the s-loop ds/dt = -B2 (D^T D)^-1 B2^T P s of (16), at
    rest on the nominal model, at n poses q2 across the spec's range."""
    lo, hi = spec.q2_range
    q2 = np.linspace(lo, hi, n)
    M, _, K = state_matrices(q2, np.zeros((n, 2)), spec.params)
    D = spec.D_matrix
    B2 = np.linalg.solve(M, np.broadcast_to(K, M.shape))
    X = B2 @ np.linalg.solve(D.T @ D, np.swapaxes(B2, -1, -2)) @ np.asarray(P, float)
    return np.max(np.linalg.eigvals(X).real, axis=-1)


def s_loop_modes(P, q2: float, spec: DesignSpec, compression: float = 0.0) -> np.ndarray:
    """Both modes (1/s, ascending) of the s-loop at pose q2 (nominal, at rest), with the
    improved law's compression lambda -> lambda / (1 + c lambda)."""
    M, _, K = state_matrices(np.array([q2]), np.zeros((1, 2)), spec.params)
    D = spec.D_matrix
    B2 = np.linalg.solve(M[0], np.asarray(K).reshape(2, 2))
    lam = np.sort(np.linalg.eigvals(B2 @ np.linalg.solve(D.T @ D, B2.T) @ P).real)
    return lam / (1.0 + compression * lam)


# --------------------------------------------------------------------------- #
# The "compress" rule: the state weight that makes the slow s-loop mode fast enough
# --------------------------------------------------------------------------- #


#: The specs the cached functions below were called with, by their key (a spec is not
#: hashable; its JSON is).
_SPECS: dict[str, DesignSpec] = {}


def _remember(base: DesignSpec | None) -> str:
    """The cache key of `base` ("" for None, the paper's design)."""
    if base is None:
        return ""
    key = json.dumps(base.to_dict(), sort_keys=True, default=float)
    _SPECS.setdefault(key, base)
    return key


def _state_weight(spec: DesignSpec) -> float:
    """h of H = [h I; 0] (the largest singular value of H)."""
    return float(np.sqrt(np.max(np.linalg.eigvalsh(spec.H_matrix.T @ spec.H_matrix))))


def _weighted(key: str, h: float, probe: bool) -> DesignSpec:
    base = _SPECS[key]
    spec = _with_state_weight(base, h)
    return dataclasses.replace(spec, adversarial_starts=0) if probe else spec


def design_for_weight(h: float, base: DesignSpec | None = None) -> LmiDesign:
    """The design of `base` (default: the paper's, whose own h gives the stored design)
    with the state weight H = [h I; 0], verified."""
    return _design_for_weight(float(h), _remember(base))


@functools.cache
def _design_for_weight(h: float, key: str) -> LmiDesign:
    if not key:
        if h == DEFAULT_STATE_WEIGHT:
            return default_design()
        return solve_design(DesignSpec.from_weights(h=h))
    return solve_design(_weighted(key, h, probe=False))


@functools.cache
def _probe_P(h: float, key: str) -> np.ndarray:
    """P of `design_for_weight(h)` for the bisection (`sdp.solve_P`: the same program, its
    vertex LMIs checked; the chosen h is solved and verified in full)."""
    if not key:
        if h == DEFAULT_STATE_WEIGHT:
            return default_design().P
        return solve_P(DesignSpec.from_weights(h=h, adversarial_starts=0))
    return solve_P(_weighted(key, h, probe=True))


def slow_mode_range(base: DesignSpec | None = None) -> tuple[float, float]:
    """The bisection range of `weight_for_slow_mode`: from the base design's own state
    weight h0 to SLOW_MODE_H_FACTOR h0 ((10, 60) on the paper's design)."""
    h0 = DEFAULT_STATE_WEIGHT if base is None else _state_weight(base)
    return h0, SLOW_MODE_H_FACTOR * h0


def weight_for_slow_mode(
    target: float, compression: float, q2: float, base: DesignSpec | None = None
) -> float:
    """The smallest h in `slow_mode_range(base)` whose design (`base`, default the paper's:
    its D, gamma and speed box, with H = [h I; 0]) has its slow s-loop mode at pose q2,
    compressed by c, >= target (1/s), by bisection; the upper end of the range if none
    has (`slow_mode_reach` says how far it gets)."""
    return _weight_for_slow_mode(float(target), float(compression), float(q2), _remember(base))


@functools.cache
def _weight_for_slow_mode(target: float, compression: float, q2: float, key: str) -> float:
    lo, hi = slow_mode_range(_SPECS[key] if key else None)
    spec = _SPECS[key] if key else DesignSpec()

    def slow(h: float) -> float:
        return float(s_loop_modes(_probe_P(h, key), q2, spec, compression)[0])

    if slow(lo) >= target:
        return lo
    if slow(hi) < target:
        return hi
    for _ in range(_SLOW_MODE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if slow(mid) >= target else (mid, hi)
    return float(hi)


def slow_mode_reach(
    target: float, compression: float, q2: float, base: DesignSpec | None = None
) -> float:
    """The slow s-loop mode (1/s, compressed by c, at pose q2) that `weight_for_slow_mode`
    reaches for `target`: at its h."""
    key = _remember(base)
    h = _weight_for_slow_mode(float(target), float(compression), float(q2), key)
    spec = _SPECS[key] if key else DesignSpec()
    return float(s_loop_modes(_probe_P(h, key), q2, spec, compression)[0])


# --------------------------------------------------------------------------- #
# The "rate_bound" rule: the design whose fastest s-loop mode is <= omega_max
# --------------------------------------------------------------------------- #


def period_spec(period: float, base: DesignSpec | None = None) -> tuple[DesignSpec, float]:
    """(spec, target rate) of the rate-bound rule: the design of `base` (default: the
    paper's, gamma 2) with the largest h in PERIOD_H_RANGE whose fastest s-loop mode is
    <= PERIOD_MARGIN / design_period(period), by bisection on h (the rate grows with h);
    the smallest h if even it is too fast (the rate floor)."""
    base = DesignSpec() if base is None else base
    target = PERIOD_MARGIN / design_period(period)

    def rate(h: float) -> float:
        spec = dataclasses.replace(_with_state_weight(base, h), adversarial_starts=0)
        return float(np.max(s_loop_rates(solve_P(spec), base)))

    lo, hi = PERIOD_H_RANGE
    if rate(hi) <= target:
        return _with_state_weight(base, hi), target
    if rate(lo) > target:
        return _with_state_weight(base, lo), target
    for _ in range(_PERIOD_BISECTIONS):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if rate(mid) <= target else (lo, mid)
    return _with_state_weight(base, lo), target


def design_for_period(period: float, base: DesignSpec | None = None) -> LmiDesign:
    """The verified design of the rate-bound rule (`period_spec`) for `period` (s), on the
    design `base` (default: the paper's)."""
    return _design_for_period(design_period(period), _remember(base))


@functools.cache
def _design_for_period(period: float, key: str) -> LmiDesign:
    spec, _ = period_spec(period, _SPECS[key] if key else None)
    return solve_design(spec)


# --------------------------------------------------------------------------- #
# The rule
# --------------------------------------------------------------------------- #


def improved_gains(
    constants: ImprovedConstants | None = None,
    control_period: float = 0.0,
    base: DesignSpec | None = None,
) -> ImprovedGains:
    """Every number of the improved law for a run whose control period is
    `control_period` (s; 0: continuous), unless `constants.period` fixes the period, on
    the arm of the design `base` (default: the paper's). `improved_record` says what the
    arm contributed."""
    return _improved_rule(constants, control_period, base)[0]


def improved_record(
    constants: ImprovedConstants | None = None,
    control_period: float = 0.0,
    base: DesignSpec | None = None,
) -> dict:
    """What the period rule took from the arm: its frequencies, the period floor, the
    slow s-loop mode asked for and the one reached (Lambda is lowered to reached / rho when
    the arm's s-loop falls short)."""
    return _improved_rule(constants, control_period, base)[1]


def _period_numbers(c: ImprovedConstants, control_period: float, arm, record: dict) -> dict:
    """The numbers of the rule that need no design: T_d, omega_max, alpha (capped by the
    arm's slowest motor), the s-loop's cap and its compression, Lambda before the design."""
    floor = period_floor(arm, c.alpha_ratio)
    td = design_period(c.period if c.period > 0.0 else control_period, floor)
    omega = PERIOD_MARGIN / td
    alpha = c.alpha_ratio * omega
    # the cap of the s-loop, a fixed fraction of the motor loops' rate (s_loop_ratio /
    # alpha_ratio = 1/1.2), so that the cascade keeps its order when alpha is capped
    cap = c.s_loop_ratio * omega
    record.update(design_period=td, period_floor=floor)
    if arm is not None:
        frequencies = arm_frequencies(arm)
        record.update(frequencies)
        motor_cap = MOTOR_ALPHA_RATIO * min(frequencies["motor_rad_s"])
        if motor_cap < alpha:
            cap *= motor_cap / alpha
            alpha = motor_cap
        record["alpha_motor_cap"] = motor_cap
    compression = 1.0 / cap if c.lmi_rule == "compress" else 0.0
    if c.lmi_rule == "compress":
        lam = min(c.lam_max, 1.0 / (2.0 * c.rho * compression))
    else:
        lam = min(c.lam_max, alpha / (2.0 * c.rho))
    return {"td": td, "omega": omega, "alpha": alpha, "cap": cap, "compression": compression,
            "lam": lam}  # fmt: skip


def _gains(c: ImprovedConstants, numbers: dict, lam: float, h: float, arm) -> ImprovedGains:
    alpha = numbers["alpha"]
    n = 2 if arm is None else dyn.n_joints(arm)
    return ImprovedGains(
        design_period=numbers["td"],
        omega_max=numbers["omega"],
        lam=(lam,) * n,
        alpha1=alpha,
        alpha2=alpha,
        k_filter=c.filter_ratio * alpha,
        k_release=c.release_ratio * alpha,
        k_onset=c.onset_ratio * lam,
        k_reference=c.reference_ratio * c.onset_ratio * lam,
        k_smooth=c.smooth_ratio * alpha,
        # N m: the paper arm's width, on another arm scaled with its torques (1 N m is 1 %
        # of the paper's loads; on an arm 100x lighter it would make the estimate linear)
        switch_width=c.switch_width * (1.0 if arm is None else torque_scale(arm)),
        storage_weight=c.storage_weight,
        compression=numbers["compression"],
        lmi_rule=c.lmi_rule,
        state_weight=h,
    )


def _improved_rule(constants, control_period, base):
    c = ImprovedConstants() if constants is None else constants
    arm = None if base is None else base.params
    record: dict = {}
    numbers = _period_numbers(c, control_period, arm, record)
    compression, lam = numbers["compression"], numbers["lam"]
    if c.lmi_rule == "compress":
        target = c.rho * lam
        if c.design:  # the rule's design given as a file: its h and its slow mode
            given = load_design(c.design)
            h = _state_weight(given.spec)
            reach = float(s_loop_modes(given.P, c.operating_q2, given.spec, compression)[0])
        else:
            h = weight_for_slow_mode(target, compression, c.operating_q2, base)
            reach = slow_mode_reach(target, compression, c.operating_q2, base)
        record.update(slow_mode_target=target, slow_mode_reached=reach, state_weight=h)
        if reach < target:
            # the arm's s-loop cannot give rho Lambda at the operating pose within the
            # range of h: the e-loop is slowed to keep the cascade's order
            lam = reach / c.rho
        record["lam"] = lam
    else:
        h = 0.0
    return _gains(c, numbers, lam, h, arm), record


#: 1/s: the slowest e-loop the improved law is run with. Its rule lowers Lambda when the
#: arm's s-loop cannot reach rho Lambda; below this, an error of 0.1 rad (the paper's pulse
#: throws the arm by 0.06 to 0.09 rad) would take more than the paper's perturbed recovery
#: target, 0.6 s, to fall below 1e-3 rad: ln(100) / 0.6 = 7.7 1/s.
IMPROVED_LAM_MIN = math.log(100.0) / 0.6


def chain_s_loop_modes(P, M, K, D, compression: float = 0.0) -> np.ndarray:
    """The s-loop's modes (1/s, ascending) of an arm of n joints at a pose whose mass matrix
    is M (at rest, nominal): the eigenvalues of B2 (D^T D)^-1 B2^T P, B2 = M^-1 K, each
    compressed lambda -> lambda / (1 + c lambda) by the improved law."""
    B2 = np.linalg.solve(np.asarray(M, float), np.asarray(K, float))
    lam = np.sort(np.linalg.eigvals(B2 @ np.linalg.solve(D.T @ D, B2.T) @ P).real)
    return lam / (1.0 + compression * lam)


def chain_rule(constants: ImprovedConstants | None, control_period: float, arm):
    """(numbers, record) of the period rule on an arm of n joints before its design: the
    same T_d, alpha, cap, compression and Lambda as the planar arm's rule. The design is
    then the arm's sampled design with the s-loop weighted to the cap at the operating pose
    (`sim.chain_arm`), and `chain_gains` closes the rule with the slow mode it reaches."""
    c = ImprovedConstants() if constants is None else constants
    record: dict = {}
    return _period_numbers(c, control_period, arm, record), record


def chain_gains(constants, control_period, arm, P, D, q_operating) -> tuple[ImprovedGains, dict]:
    """The improved law's numbers on an arm of n joints with its design (P, D): Lambda
    lowered to the slow compressed s-loop mode at the operating pose over rho when that
    mode falls short of rho Lambda (as the planar rule does)."""
    c = ImprovedConstants() if constants is None else constants
    numbers, record = chain_rule(c, control_period, arm)
    lam = numbers["lam"]
    M = np.asarray(dyn.mass_matrix(np.asarray(q_operating, float), arm), float)
    K = np.asarray(dyn.stiffness_matrix(arm), float)
    modes = chain_s_loop_modes(P, M, K, np.asarray(D, float), numbers["compression"])
    target = c.rho * lam
    reach = float(modes[0])
    record.update(slow_mode_target=target, slow_mode_reached=reach, s_loop_modes=modes.tolist())
    if c.lmi_rule == "compress" and reach < target:
        lam = reach / c.rho
    record["lam"] = lam
    return _gains(c, numbers, lam, numbers["cap"], arm), record


def improved_design(gains: ImprovedGains, base: DesignSpec | None = None) -> LmiDesign:
    """The H-infinity design the improved law uses: the "compress" rule's state weight, or
    the rate-bound rule's design (of `base`, default the paper's)."""
    if gains.lmi_rule == "compress":
        return design_for_weight(gains.state_weight, base)
    return design_for_period(gains.design_period, base)


def improved_gain(gains: ImprovedGains, base: DesignSpec | None = None) -> HinfGain:
    """What the improved law needs from its design (`improved_design`)."""
    return HinfGain.from_design(improved_design(gains, base))


def period_design_spec(
    period: float, rule: str = "compress", base: DesignSpec | None = None
) -> DesignSpec:
    """The design spec `fjr lmi --period T` solves: `base` (default the paper's) with the
    state weight of the rule for T."""
    base = DesignSpec() if base is None else base
    if rule == "rate_bound":
        return period_spec(period, base)[0]
    h = improved_gains(ImprovedConstants(period=design_period(period))).state_weight
    return _with_state_weight(base, h)


def period_summary(
    design: LmiDesign, period: float, rule: str = "compress", gains: ImprovedGains | None = None
) -> str:
    """What the rule gives for `period`: the design's s-loop modes and the law's numbers
    (`gains`: the rule's numbers on another arm than the paper's, `improved_gains`)."""
    if gains is None:
        gains = improved_gains(ImprovedConstants(lmi_rule=rule, period=design_period(period)))
    td = gains.design_period
    rates = s_loop_rates(design.P, design.spec)
    c = gains.compression
    fitted = rates / (1.0 + c * rates)
    slow = s_loop_modes(design.P, math.pi / 2, design.spec, c)
    start = s_loop_modes(design.P, 0.0, design.spec, c)
    if c > 0:
        s_line = (
            f"; compressed (1/c = {1 / c:.4g} 1/s): fastest {fitted.max():.4g} 1/s "
            f"(x T_d = {fitted.max() * td:.3g}); at q2 = pi/2 {slow[0]:.4g} and "
            f"{slow[1]:.4g} 1/s, at q2 = 0 {start[0]:.4g} and {start[1]:.4g} 1/s "
            f"(h = {gains.state_weight:.4g})"
        )
    else:
        s_line = (
            f" (x T_d = {rates.max() * td:.3g}); at q2 = pi/2 {slow[0]:.4g} and "
            f"{slow[1]:.4g} 1/s, at q2 = 0 {start[0]:.4g} and {start[1]:.4g} 1/s"
        )
    return "\n".join(
        [
            f"period rule ({rule}): T = {period:g} s -> design period T_d = {td:g} s, "
            f"omega_max = beta / T_d = {gains.omega_max:.4g} 1/s (beta = {PERIOD_MARGIN:g})",
            f"  s-loop of P: fastest mode {rates.max():.4g} 1/s over q2" + s_line,
            f"  law: Lambda = {gains.lam[0]:.4g}, alpha1 = alpha2 = {gains.alpha1:.4g}, "
            f"k_f = {gains.k_filter:.4g}, k_rel = {gains.k_release:.4g}, "
            f"k_on = {gains.k_onset:.4g} (1/s)",
        ]
    )


# --------------------------------------------------------------------------- #
# What the compression keeps of the L2 bound: the inequality at sampled states
# --------------------------------------------------------------------------- #


def compressed_hji_worst(P, gamma, spec: DesignSpec, states, compression, h=None) -> float:
    """The largest eigenvalue, over `states` (`design.certificate.sample_states`), of the
    dissipation inequality of the compressed law (module docstring), for the design's
    z = H s + D u_r, or with H = [h I; 0] when `h` is given (nominal model: the
    controller's; the states' uncertainty factors are not used)."""
    M, C, K = state_matrices(states["q2"], states["dq"], spec.params)
    H, D = spec.H_matrix, spec.D_matrix
    if h is not None:
        H = diagonal_weights(h, _input_weight(spec))[0]
        H = np.asarray(H, float)
    R = D.T @ D
    m_inv = np.linalg.inv(M)
    A, B1, B2 = -m_inv @ C, -m_inv, m_inv @ K
    B2t = np.swapaxes(B2, -1, -2)
    X = B2 @ np.linalg.solve(R, B2t) @ P
    G = np.linalg.solve(R, B2t) @ P @ np.linalg.inv(np.eye(2) + compression * X)
    PA, PB1, cross = P @ A, P @ B1, P @ B2 @ G
    out = (
        PA + np.swapaxes(PA, -1, -2) + PB1 @ np.swapaxes(PB1, -1, -2) / gamma**2 + H.T @ H
        - cross - np.swapaxes(cross, -1, -2) + np.swapaxes(G, -1, -2) @ R @ G
    )  # fmt: skip
    return float(np.max(np.linalg.eigvalsh(0.5 * (out + np.swapaxes(out, -1, -2)))))


def sampled_gamma(P, spec: DesignSpec, compression: float, h=None, bisections: int = 60) -> float:
    """The smallest gamma for which `compressed_hji_worst` <= 0 at the spec's sampled states
    (its `n_samples` and `seed`, plus the box corners), by bisection on [1e-2, 1e4]; inf if
    even 1e4 fails."""
    states = sample_states(spec, spec.n_samples, spec.seed)
    lo, hi = 1e-2, 1e4
    if compressed_hji_worst(P, hi, spec, states, compression, h) > 0:
        return math.inf
    for _ in range(bisections):
        mid = math.sqrt(lo * hi)
        if compressed_hji_worst(P, mid, spec, states, compression, h) <= 0:
            hi = mid
        else:
            lo = mid
    return hi
