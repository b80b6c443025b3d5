"""The fused loop: plant and controller evaluated in one compiled call, N arms at once.

The modular diagram (`fjr_drake.sim.diagram`) evaluates the plant and the
controller in two Python systems; each derivative evaluation of a stiff
4 s run costs two Python callbacks. `FusedArmLoop` replaces the two with one
LeafSystem whose derivative is one call of a C function traced from the *same*
pure functions (`model.dynamics.state_derivative` and the controller's law;
`codegen.functions.loop_function`).

It also takes a batch: N plants with their own parameters (all under the
same nominal controller, reference and disturbance) advance in one Drake
simulation, so a Monte Carlo block costs about as many Python callbacks as a
single run (`sim.batched.simulate_batch`).

`SteppedArmLoop` is the same loop with fewer Python callbacks still: the arms
are discrete states advanced, in one periodic discrete update, by compiled
code (`codegen.stepper`: the same traced loop under an error-controlled
Runge-Kutta in C, the controller evaluated at every stage, so the model is
the continuous loop, not a sampled one), the way `MultibodyPlant` advances
itself in discrete mode. One callback per period (50 ms) replaces ~4
derivative evaluations per integrator step; the log samples of each period
are a discrete state, which the system's own periodic publish event records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, DiscreteStateIndex, LeafSystem

from fjr_drake.codegen.functions import (
    controller_state_size,
    loop_function,
)
from fjr_drake.codegen.stepper import (
    METHODS,
    N_OPTIONS,
    S_T,
    S_X,
    disturbance_pieces,
    log_width,
    stepper_function,
)
from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.improved import initial_observer_state
from fjr_drake.laws.reference import reference_size
from fjr_drake.model import dynamics as dyn
from fjr_drake.model.dynamics import n_joints
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.designs import improved_rule
from fjr_drake.scenario.scenario import FusedSpec, Scenario

__all__ = [
    "METHOD_MAX_STEP",
    "METHOD_TOLERANCE",
    "STEPPER_CHOICE",
    "FusedArmLoop",
    "SteppedArmLoop",
    "StepperSettings",
]


def _controller_constants(scenario: Scenario):
    """What the loop's controller is traced with: its constants, or the improved law's
    numbers from its period rule (`scenario.designs.improved_rule`)."""
    if scenario.controller == "baseline":
        return scenario.baseline
    if scenario.controller == "improved":
        return improved_rule(scenario)[0]
    return scenario.backstepping


def _initial_loop_states(scenario: Scenario, params: list[ArmParams], nz: int) -> np.ndarray:
    """(n, 4q + nz): each arm at rest at the static equilibrium of q0; z = 0, or the
    improved law's observers set from that first measurement (its bumpless start, as
    its LeafSystem's initialization event does)."""
    q0 = np.asarray(scenario.trajectory.q0, float)
    # the improved law's numbers once, not per arm (on a chain its rule costs ~60 ms)
    gains = _controller_constants(scenario) if scenario.controller == "improved" else None
    rows = []
    for p in params:
        x0 = dyn.static_equilibrium(q0, p)
        z0 = np.zeros(nz)
        if gains is not None:
            z0 = np.asarray(initial_observer_state(x0, scenario.nominal, gains), float)
        rows.append(np.concatenate([x0, z0]))
    return np.array(rows)


class FusedArmLoop(LeafSystem):
    """N flexible-joint arms under the scenario's controller, as one system.

    Ports, for arms of q joints (the paper's: q = 2): input "reference" (5q), input
    "disturbance" (q: the torque, on the side or sides of the scenario's
    `disturbance.side`), output "state" (4q N, arm-major), output "tau" (q N).
    The N parameter sets are a numeric parameter (N times the plant's), like the plant's.
    """

    def __init__(self, scenario: Scenario, params: list[ArmParams], gain: HinfGain | None):
        super().__init__()
        if not params:
            raise ValueError("FusedArmLoop needs at least one parameter set")
        self.n = len(params)
        q = self.joints = n_joints(scenario.nominal)
        self.nz = controller_state_size(scenario.controller, q)
        constants = _controller_constants(scenario)
        self.function = loop_function(scenario.controller, scenario.nominal, constants, gain)
        spec = scenario.disturbance
        self._sides = np.repeat([float(spec.on_link), float(spec.on_motor)], q)
        x0 = _initial_loop_states(scenario, params, self.nz).ravel()
        self._param_index = self.DeclareNumericParameter(
            BasicVector(np.concatenate([p.to_vector() for p in params]))
        )
        self.DeclareContinuousState(BasicVector(x0), 0, 0, x0.size)
        self.reference_port = self.DeclareVectorInputPort("reference", reference_size(q))
        self.disturbance_port = self.DeclareVectorInputPort("disturbance", q)
        self.state_port = self.DeclareVectorOutputPort(
            "state",
            4 * q * self.n,
            self._calc_state,
            prerequisites_of_calc={self.all_state_ticket()},
        )
        self.tau_port = self.DeclareVectorOutputPort("tau", q * self.n, self._calc_tau)
        self.full_state_port = self.DeclareVectorOutputPort(
            "full_state",
            (4 * q + self.nz) * self.n,
            lambda context, output: output.SetFromVector(
                context.get_continuous_state_vector().CopyToVector()
            ),
            prerequisites_of_calc={self.all_state_ticket()},
        )
        self.width = 4 * q + self.nz
        self._inputs = np.zeros((self.n, self.function.n_in))
        self._outputs = np.zeros((self.n, self.function.n_out))
        self._call = self.function.bind(self._inputs, self._outputs)

    def _evaluate(self, context) -> np.ndarray:
        buf = self._inputs
        w = self.width
        buf[:, :w] = context.get_continuous_state_vector().CopyToVector().reshape(self.n, w)
        q = self.joints
        r = w + reference_size(q)
        buf[:, w:r] = self.reference_port.Eval(context)
        buf[:, r : r + 2 * q] = self._sides * np.tile(self.disturbance_port.Eval(context), 2)
        buf[:, r + 2 * q :] = (
            context.get_numeric_parameter(self._param_index).get_value().reshape(self.n, -1)
        )
        self._call()
        return self._outputs

    def DoCalcTimeDerivatives(self, context, derivatives):
        out = self._evaluate(context)
        derivatives.get_mutable_vector().SetFromVector(out[:, : self.width].ravel())

    def _calc_state(self, context, output):
        x = context.get_continuous_state_vector().CopyToVector().reshape(self.n, self.width)
        output.SetFromVector(x[:, : 4 * self.joints].ravel())

    def _calc_tau(self, context, output):
        output.SetFromVector(self._evaluate(context)[:, self.width :].ravel())


#: The compiled stepper's measured choice per controller (`StepperSettings.for_controller`):
#: (method, rtol = atol, longest step in s or None: the scenario's simulator.max_step_size).
#: The rule (class docstring): the cheapest of the measured configurations whose worst
#: tracking error on the paper's five plants is no larger than that of the explicit pair
#: the controller had before (docs/performance.md).
STEPPER_CHOICE = {
    "proposed": ("bdf", 1e-8, 0.1),
    "ce": ("bdf", 1e-7, None),
    "paper_robust": ("bs3", 1e-6, None),
    "baseline": ("dp5", 1e-6, None),
    "improved": ("bs3", 1e-6, None),
}
#: The default rtol = atol of a method a scenario names without its tolerances.
METHOD_TOLERANCE = {"bs3": 1e-6, "dp5": 1e-6, "bdf": 1e-8}
#: The default longest step of a method a scenario names (s; None: the scenario's
#: simulator.max_step_size, 10 ms). The stiff "bdf" is held by accuracy alone and its
#: steps at rest grow past the 10 ms that bound the explicit pairs; 0.1 s keeps them
#: short of the motions and pulses a scenario holds (measured on the paper's run, medians
#: of 15 interleaved rounds, load 2.9: bdf 1e-8 2.23 ms with 0.1 s, 2.27 ms with 10 ms;
#: bdf 1e-7 2.28 ms with 10 ms, but with 0.05 s its worst error on the five plants rose
#: past the explicit pair's, 1.3e-7 rad on the nominal plant alone).
METHOD_MAX_STEP = {"bs3": None, "dp5": None, "bdf": 0.1}


@dataclass(frozen=True)
class StepperSettings:
    """How `SteppedArmLoop` integrates: the integrator (`codegen.stepper.METHODS`), its
    tolerances, the Runge-Kutta pairs' first step, the longest step and the update
    period.

    `for_controller` gives the measured choice (`STEPPER_CHOICE`): for each controller the
    fastest measured (method, decade of rtol = atol) whose worst tracking error on the
    paper's five plants (against RK5 at 1e-10) is no larger than that of the explicit pair
    it had before (chosen then as well within 1e-6 rad, a tenth of the fast paths' 1e-5
    rad); of two that cost the same within the noise, the more accurate. Measured
    (`docs/performance.md`; worst error over the five plants; time: the nominal run through
    `sim.batched.simulate_batch`, medians of 15 interleaved rounds, the log's 4,001 torques
    included, load about 3): the paper's law, bdf 1e-8 with steps up to 0.1 s: 3.1e-8 rad
    (2.1e-8 on the nominal plant), 2.23 ms (bdf 1e-7, 10 ms steps: 1.03e-7 rad, 2.28 ms; bdf
    1e-8, 10 ms steps: 2.5e-8 rad, 2.27 ms; bs3 1e-6, before: 1.08e-7 rad, 3,029 steps,
    9,314 evaluations, 2.7 ms at its fastest against bdf 1e-8's 1.8 ms; dp5 1e-6: 1.16e-7
    rad; bdf 1e-6: 1.15e-6 rad); Theorem 1 alone (ce), bdf 1e-7: 8.4e-8 rad, 1.62 ms (bs3
    1e-6: 1.06e-7 rad, 2.12 ms; these two from an earlier run: the compiled advance alone,
    the fastest of 7, load about 2); the baseline, dp5 1e-6: 4.8e-7 rad, 0.76 ms (bdf 1e-7:
    1.7e-6 rad; bdf 1e-8: 1.7e-7 rad, 1.44 ms); the improved law, bs3 1e-6: 1.25e-7 rad,
    1.82 ms (bdf 1e-7: 1.09e-7 rad in 6,549 evaluations against 10,945, yet 2.10 ms: its
    16-entry state makes the Newton algebra dear); III.C as written (paper_robust), bs3
    1e-6: 5.83 ms (bdf 1e-7: 8.49 ms, 11,277 steps: its switching terms hold every method's
    steps short; neither is within 1e-4 rad of RK5 there). The period changes no number (the
    steps never stop at it), only the cost: one Python callback per period."""

    method: str = "bs3"
    rtol: float = 1e-6
    atol: float = 1e-6
    h_init: float = 1e-4  # s, the Runge-Kutta pairs' first step to try
    # s, rounded to a whole number of log periods: 8 callbacks in 4 s (50 ms, 80
    # callbacks, cost 1.5 ms more per run, measured)
    period: float = 0.5
    # s, the longest step; None: the scenario's simulator.max_step_size (10 ms), which
    # the explicit pairs' stability holds them below anyway
    h_max: float | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"the stepper's method must be one of {METHODS}, got {self.method!r}")
        for name in ("rtol", "atol", "h_init", "period", "h_max"):
            value = getattr(self, name)
            if name == "h_max" and value is None:
                continue
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"the stepper's {name} must be > 0, got {value!r}")

    @classmethod
    def for_controller(cls, controller: str) -> StepperSettings:
        """The measured default of `controller` (`STEPPER_CHOICE`, class docstring)."""
        method, tol, h_max = STEPPER_CHOICE.get(controller, ("bs3", 1e-6, None))
        return cls(method=method, rtol=tol, atol=tol, h_max=h_max)

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> StepperSettings:
        """The scenario's `fused:` settings; what it leaves empty, the controller's choice,
        or for another method its defaults (`METHOD_TOLERANCE`, `METHOD_MAX_STEP`)."""
        spec = scenario.fused
        chosen = cls.for_controller(scenario.controller)
        if not spec.method or spec.method == chosen.method:
            method, tol, h_max = chosen.method, chosen.rtol, chosen.h_max
        else:
            method = spec.method
            tol, h_max = METHOD_TOLERANCE[method], METHOD_MAX_STEP[method]
        return cls(
            method=method, rtol=spec.rtol or tol, atol=spec.atol or tol,
            h_max=spec.max_step or h_max,
        )  # fmt: skip

    def spec(self) -> FusedSpec:
        """These settings as a scenario's `fused:` section."""
        return FusedSpec(self.method, self.rtol, self.atol, self.h_max or 0.0)

    def max_step(self, scenario: Scenario) -> float:
        """The longest step in `scenario`: `h_max`, else its simulator's max_step_size."""
        return scenario.simulator.max_step_size if self.h_max is None else self.h_max

    def describe(self) -> str:
        """What fixes the numbers (a sweep's identity): the method and its tolerances (and
        a Runge-Kutta pair's first step, a longest step of its own); `from_description`
        reads it back."""
        text = f"{self.method} rtol {self.rtol:g} atol {self.atol:g}"
        if self.method != "bdf":
            text += f" h_init {self.h_init:g}"
        return text if self.h_max is None else f"{text} h_max {self.h_max:g}"

    @classmethod
    def from_description(cls, text: str) -> StepperSettings:
        """The settings `describe` wrote (a sweep DB's): "bs3 rtol 1e-06 atol 1e-06 h_init
        0.0001", "bdf rtol 1e-07 atol 1e-07 h_max 0.1"."""
        words = text.split()
        try:
            values = {k: float(v) for k, v in zip(words[1::2], words[2::2], strict=True)}
            return cls(method=words[0], **values)
        except (IndexError, TypeError, ValueError):
            raise ValueError(
                f"unreadable stepper settings {text!r}: expected e.g. "
                "'bdf rtol 1e-07 atol 1e-07' or 'bs3 rtol 1e-06 atol 1e-06 h_init 0.0001'"
            ) from None


class SteppedArmLoop(LeafSystem):
    """N flexible-joint arms under the scenario's controller, advanced by compiled code.

    Discrete state: the arms' integrators (`codegen.stepper`, n x state_size), also the
    output port "integrators". A periodic discrete update (`period`) advances every arm
    until its integration covers the next update time, and the compiled code writes the
    log samples of that interval in place into `recorded` (n x 5q x samples for arms of
    q joints: x[:4q] and tau, each signal's samples contiguous; the first `filled`
    written), a logger like `VectorLogSink` without its per-record copies (the samples
    went through a discrete state and a publish before: 0.3 ms more per run, measured).
    The update is a function of the context, so writing the samples it computes is
    idempotent. The N parameter sets are a numeric parameter (N times the plant's), as in
    `FusedArmLoop`. The reference and the disturbance are the scenario's, in closed form
    in the compiled code (`TrajectorySpec`, `DisturbanceSpec` edges, values and sides).
    """

    def __init__(
        self,
        scenario: Scenario,
        params: list[ArmParams],
        gain: HinfGain | None,
        settings: StepperSettings | None = None,
    ):
        super().__init__()
        if not params:
            raise ValueError("SteppedArmLoop needs at least one parameter set")
        if settings is None:
            settings = StepperSettings.for_scenario(scenario)
        self.settings = settings
        self.n = len(params)
        q = self.joints = n_joints(scenario.nominal)
        self.nz = controller_state_size(scenario.controller, q)
        self.width = 4 * q + self.nz
        self.stepper = stepper_function(
            scenario.controller,
            scenario.nominal,
            _controller_constants(scenario),
            gain,
            settings.method,
        )
        lp = scenario.log_period
        self.samples_per_period = max(1, round(settings.period / lp))
        self.period = self.samples_per_period * lp
        self.t_end = scenario.t_end
        spec = scenario.trajectory
        self.traj = np.array([*spec.q0, *spec.qf, spec.t0, spec.duration], float)
        self.breaks, self.ext = disturbance_pieces(scenario.disturbance, scenario.t_end, q)
        self.options = np.zeros(N_OPTIONS)
        self.options[:] = [
            settings.rtol,
            settings.atol,
            settings.max_step(scenario),
            scenario.divergence_bound,
            lp,
            settings.h_init,
            scenario.t_end,
        ]
        x0 = _initial_loop_states(scenario, params, self.nz)
        self._state = self.stepper.initial_state(x0, settings.h_init)
        self._params = np.array([p.to_vector() for p in params], float)
        count = int(np.floor(scenario.t_end / lp + 1e-9)) + 1
        # written interval by interval (`filled` samples so far): np.empty, not np.full,
        # spares a first write of ~10 MB per 32 arms
        self.log_width = log_width(q)
        self.recorded = np.empty((self.n, self.log_width, count))
        self._advance = self.stepper.bind(
            self.options, self.traj, self.breaks, self.ext, self._params, self._state,
            self.recorded,
        )  # fmt: skip
        self.evaluations = 0
        self.filled = 0
        self._lp = lp
        self._param_index = self.DeclareNumericParameter(BasicVector(self._params.ravel()))
        self._integrators = self.DeclareDiscreteState(BasicVector(self._state.ravel()))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.integrators_port = self.DeclareStateOutputPort("integrators", DiscreteStateIndex(0))

    def _update(self, context, discrete_state):
        t0 = context.get_time()
        t1 = min(t0 + self.period, self.t_end)
        self._state.ravel()[:] = context.get_discrete_state(0).get_value()
        self._params.ravel()[:] = context.get_numeric_parameter(self._param_index).get_value()
        self.evaluations += self._advance(t0, t1)
        discrete_state.get_mutable_vector(0).SetFromVector(self._state.ravel())
        # the samples the compiled code wrote: k lp < t1, k < count (ceil(t1 / lp - 1e-9))
        written = min(self.recorded.shape[2], int(np.ceil(t1 / self._lp - 1e-9)))
        self.filled = max(self.filled, written)

    def integrator_states(self, context) -> np.ndarray:
        """(n, state_size): the arms' integrators in `context` (a copy)."""
        return context.get_discrete_state(0).CopyToVector().reshape(self.n, -1)

    def failure_times(self, context, state: np.ndarray | None = None) -> np.ndarray:
        """(n,): the time each arm left the bound, NaN for the arms still running (`state`:
        `integrator_states(context)` when read already)."""
        state = self.integrator_states(context) if state is None else state
        fail = state[:, self.stepper.index["fail"]]
        return np.where(fail >= 0.0, fail, np.nan)

    def final_sample(
        self, context, state: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times reached (n,), x (n, 4q), tau (n, q)) at the end of each arm's integration
        (`state`: `integrator_states(context)` when read already)."""
        state = self.integrator_states(context) if state is None else state
        params = context.get_numeric_parameter(self._param_index).get_value()
        self._params.ravel()[:] = params
        tau = self.stepper.tau(self.traj, self.breaks, self.ext, self._params, state)
        return state[:, S_T], state[:, S_X : S_X + 4 * self.joints], tau

    def statistics(self, context) -> dict:
        """Accepted and rejected steps and derivative evaluations (4,001 of them the log's
        torques on a 4 s run), summed over the arms; for "bdf" also its Jacobians and
        factorisations."""
        state = self.integrator_states(context)
        i = self.stepper.index
        names = ["steps", "rejects", "evals"] + (["jacs", "lus"] if "jacs" in i else [])
        return {k: int(state[:, i[k]].sum()) for k in names}
