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

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, DiscreteStateIndex, LeafSystem

from fjr_drake.codegen.functions import (
    controller_state_size,
    loop_function,
)
from fjr_drake.codegen.stepper import (
    N_OPTIONS,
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
from fjr_drake.scenario.scenario import Scenario

__all__ = ["FusedArmLoop", "SteppedArmLoop", "StepperSettings"]


def _controller_constants(scenario: Scenario):
    """What the loop's controller is traced with: its constants, or the improved law's
    numbers from its period rule (`scenario.designs.improved_rule`)."""
    if scenario.controller == "baseline":
        return scenario.baseline
    if scenario.controller == "improved":
        return improved_rule(scenario)[0]
    return scenario.backstepping


def _initial_loop_states(scenario: Scenario, params: list[ArmParams], nz: int) -> np.ndarray:
    """(n, 8 + nz): each arm at rest at the static equilibrium of q0; z = 0, or the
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


@dataclass(frozen=True)
class StepperSettings:
    """How `SteppedArmLoop` integrates: the Runge-Kutta pair (`codegen.stepper.TABLEAUX`),
    its tolerances, its first step and the update period.

    `for_controller` gives the measured choice: for each controller the cheapest
    (pair, decade of rtol = atol) whose tracking error on the paper's five plants
    stays well within 1e-6 rad of the RK5 1e-10 reference (a tenth of the fast
    paths' 1e-5 rad, for the perturbed plants of a sweep). Measured worst case
    over the five plants (`docs/performance.md`): backstepping laws, bs3 1e-6:
    1.1e-7 rad (bs3 1e-5: 9.7e-7; dp5 is no cheaper, its steps are held by the
    ~3000 rad/s modes like bs3's); baseline, dp5 1e-6: 4.8e-7 rad with 7,400
    evaluations (bs3 needs 1e-7 for 6.1e-7 rad, 11,700 evaluations); the improved
    law, bs3 1e-6: 1.25e-7 rad (bs3 1e-5: 9.2e-7, dp5 1e-6: 5.1e-7; docs/improved.md).
    The period
    changes no number (the steps never stop at it), only the cost: one Python
    callback and one log record per period."""

    method: str = "bs3"
    rtol: float = 1e-6
    atol: float = 1e-6
    h_init: float = 1e-4  # s, the first step to try
    period: float = 0.05  # s, rounded to a whole number of log periods

    @classmethod
    def for_controller(cls, controller: str) -> StepperSettings:
        """The measured default of `controller` (class docstring)."""
        return cls(method="dp5") if controller == "baseline" else cls()

    def describe(self) -> str:
        """What fixes the numbers (a sweep's identity): the pair and its tolerances."""
        return f"{self.method} rtol {self.rtol:g} atol {self.atol:g} h_init {self.h_init:g}"


class SteppedArmLoop(LeafSystem):
    """N flexible-joint arms under the scenario's controller, advanced by compiled code.

    Discrete state 0: the arms' integrators (`codegen.stepper`, n x state_size);
    discrete state 1: the log samples of the last period (n x m x 10: x[:8], tau),
    also the output port "log". A periodic discrete update (`period`) advances
    every arm until its integration covers the next update time; a periodic
    publish at the same times (and a forced one, for a last partial period)
    copies the samples into `recorded` (n x samples x 10, the first `filled`; a
    logger like `VectorLogSink`, without its per-record copy of the whole
    width, ~1 MB per period for 64 arms). The N parameter sets are a numeric
    parameter (15 N), as in `FusedArmLoop`. The reference and the disturbance
    are the scenario's, in closed form in the compiled code (`TrajectorySpec`,
    `DisturbanceSpec` edges, values and sides).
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
            settings = StepperSettings.for_controller(scenario.controller)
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
            scenario.simulator.max_step_size,
            scenario.divergence_bound,
            lp,
            settings.h_init,
            scenario.t_end,
        ]
        x0 = _initial_loop_states(scenario, params, self.nz)
        self._state = self.stepper.initial_state(x0, settings.h_init)
        self._params = np.array([p.to_vector() for p in params], float)
        self.log_width = log_width(q)
        self._log = np.zeros((self.n, self.samples_per_period, self.log_width))
        self._advance = self.stepper.bind(
            self.options, self.traj, self.breaks, self.ext, self._params, self._state, self._log
        )
        self.evaluations = 0
        self._param_index = self.DeclareNumericParameter(BasicVector(self._params.ravel()))
        self._integrators = self.DeclareDiscreteState(BasicVector(self._state.ravel()))
        self._log_index = self.DeclareDiscreteState(np.full(self._log.size, np.nan))
        # the grid index of the block's first sample, set by the update that wrote it: a
        # publish cannot infer it from its own time (a forced publish at t_end = 1.1 with
        # a 1/2240 s log period sits 4e-15 past the update time 22 x 0.05 and read as the
        # block before, recording the empty block over the full one)
        self._first_index = self.DeclareDiscreteState(np.zeros(1))
        self._lp = lp
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        count = int(np.floor(scenario.t_end / lp + 1e-9)) + 1
        # filled period by period (`filled` samples so far): np.empty, not np.full, spares
        # a first write of ~10 MB per 32 arms
        self.recorded = np.empty((self.n, count, self.log_width))
        # the grid's last sample is `final_sample`'s when it falls on t_end; otherwise
        # (t_end between two samples) the last block holds it like any other
        self._final_on_grid = abs(scenario.t_end - (count - 1) * lp) <= 1e-9 * lp
        self.filled = 0
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._record)
        self.DeclareForcedPublishEvent(self._record)
        self.log_port = self.DeclareStateOutputPort("log", DiscreteStateIndex(1))
        self.integrators_port = self.DeclareStateOutputPort("integrators", DiscreteStateIndex(0))

    def _update(self, context, discrete_state):
        t0 = context.get_time()
        self._state.ravel()[:] = context.get_discrete_state(0).get_value()
        self._params.ravel()[:] = context.get_numeric_parameter(self._param_index).get_value()
        self.evaluations += self._advance(t0, min(t0 + self.period, self.t_end))
        discrete_state.get_mutable_vector(0).SetFromVector(self._state.ravel())
        discrete_state.get_mutable_vector(1).SetFromVector(self._log.ravel())
        # the compiled loop's first sample of [t0, t1): ceil(t0 / lp - 1e-9)
        first = np.ceil(t0 / self._lp - 1e-9)
        discrete_state.get_mutable_vector(2).SetAtIndex(0, first)

    def _record(self, context):
        """The samples of the period before now (written by the update at its start)."""
        if context.get_time() <= 0.0:
            return  # nothing advanced yet
        m = self.samples_per_period
        first = int(context.get_discrete_state(2).get_value()[0])
        # a block holds samples before t_end only
        take = min(m, self.recorded.shape[1] - int(self._final_on_grid) - first)
        if take > 0:
            block = context.get_discrete_state(1).get_value().reshape(self.n, m, self.log_width)
            self.recorded[:, first : first + take] = block[:, :take]
            self.filled = max(self.filled, first + take)

    def integrator_states(self, context) -> np.ndarray:
        """(n, state_size): the arms' integrators in `context` (a copy)."""
        return context.get_discrete_state(0).CopyToVector().reshape(self.n, -1)

    def failure_times(self, context) -> np.ndarray:
        """(n,): the time each arm left the bound, NaN for the arms still running."""
        fail = self.integrator_states(context)[:, self.stepper.index["fail"]]
        return np.where(fail >= 0.0, fail, np.nan)

    def final_sample(self, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times reached (n,), x (n, 4q), tau (n, q)) at the end of each arm's integration."""
        state = self.integrator_states(context)
        params = context.get_numeric_parameter(self._param_index).CopyToVector()
        tau = self.stepper.tau(self.traj, self.breaks, self.ext, params.reshape(self.n, -1), state)
        return state[:, 0], state[:, 1 : 1 + 4 * self.joints], tau

    def statistics(self, context) -> dict:
        """Accepted and rejected steps and derivative evaluations, summed over the arms."""
        state = self.integrator_states(context)
        i = self.stepper.index
        return {k: int(state[:, i[k]].sum()) for k in ("steps", "rejects", "evals")}
