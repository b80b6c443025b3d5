"""The fused engine: plant and controller evaluated in one compiled call, N arms at once.

The modular diagram (`fjr_drake.diagram`) evaluates the plant and the
controller in two Python systems; each derivative evaluation of a stiff
4 s run costs two Python callbacks, and a run takes ~20,000 evaluations.
This engine replaces the two with one LeafSystem, `FusedArmLoop`, whose
derivative is one call of a C function traced from the *same* pure
functions (`dynamics.state_derivative` and the controller law; see
`fjr_drake.codegen`). The trajectory source, the disturbance source and the
1 ms loggers are the same Drake systems as in the modular diagram.

It also takes a batch: N plants with their own parameters (all under the
same nominal controller, reference and disturbance) advance in one Drake
simulation, so a Monte Carlo chunk costs about as many Python callbacks as a
single run. tests/test_fast.py checks it against the modular engine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import TrajectorySource, VectorLogSink

from fjr_drake import dynamics as dyn
from fjr_drake.codegen import Compiled, Tape, compile_tape
from fjr_drake.compiled import N_PARAMS, cache_key
from fjr_drake.controllers.backstepping import HinfGain, backstepping_torque
from fjr_drake.controllers.baseline import baseline_torque
from fjr_drake.disturbance import make_disturbance
from fjr_drake.params import ArmParams
from fjr_drake.plant import ParamsView
from fjr_drake.scenario import Scenario
from fjr_drake.trajectory import REFERENCE_DERIVATIVES, make_trajectory

_CACHE: dict[str, Compiled] = {}


def loop_function(scenario: Scenario, gain: HinfGain | None, nominal: ArmParams) -> Compiled:
    """C function [x (8), z (nz), reference (10), tau_ext (2), params (15)] ->
    [xdot (8), zdot (nz), tau (2)]; z is the baseline's integral state (nz = 2) or empty."""
    baseline = scenario.controller == "baseline"
    constants = scenario.baseline if baseline else scenario.backstepping
    key = cache_key(scenario.controller, nominal, constants)
    key += cache_key(gain) if gain is not None else ""
    if key in _CACHE:
        return _CACHE[key]
    tape = Tape()
    x = tape.inputs(8)
    z = tape.inputs(2) if baseline else np.zeros(0)
    ref, ext, par = tape.inputs(10), tape.inputs(2), tape.inputs(N_PARAMS)
    if baseline:
        tau, zdot = baseline_torque(x, ref, z, nominal, scenario.baseline)
    else:
        tau, _ = backstepping_torque(x, ref, nominal, gain, scenario.backstepping)
        zdot = np.zeros(0)
    xdot = dyn.state_derivative(x, tau, ParamsView(par), ext)
    _CACHE[key] = compile_tape(tape, list(xdot) + list(zdot) + list(tau), "fjr_loop")
    return _CACHE[key]


class FusedArmLoop(LeafSystem):
    """N flexible-joint arms under the scenario's controller, as one system.

    Ports: input "reference" (10), input "disturbance" (2), output "state"
    (8 N, arm-major: arm k is entries 8k .. 8k+7), output "tau" (2 N).
    The N parameter sets are a numeric parameter (15 N), like the plant's.
    """

    def __init__(self, scenario: Scenario, params: list[ArmParams], gain: HinfGain | None):
        super().__init__()
        if not params:
            raise ValueError("FusedArmLoop needs at least one parameter set")
        self.n = len(params)
        self.nz = 2 if scenario.controller == "baseline" else 0
        self.function = loop_function(scenario, gain, ArmParams())
        q0 = np.asarray(scenario.trajectory.q0, float)
        x0 = np.concatenate(
            [np.concatenate([dyn.static_equilibrium(q0, p), np.zeros(self.nz)]) for p in params]
        )
        self._param_index = self.DeclareNumericParameter(
            BasicVector(np.concatenate([p.to_vector() for p in params]))
        )
        self.DeclareContinuousState(BasicVector(x0), 0, 0, x0.size)
        self.reference_port = self.DeclareVectorInputPort(
            "reference", 2 * (REFERENCE_DERIVATIVES + 1)
        )
        self.disturbance_port = self.DeclareVectorInputPort("disturbance", 2)
        self.state_port = self.DeclareVectorOutputPort(
            "state", 8 * self.n, self._calc_state, prerequisites_of_calc={self.all_state_ticket()}
        )
        self.tau_port = self.DeclareVectorOutputPort("tau", 2 * self.n, self._calc_tau)
        self.full_state_port = self.DeclareVectorOutputPort(
            "full_state",
            (8 + self.nz) * self.n,
            lambda context, output: output.SetFromVector(
                context.get_continuous_state_vector().CopyToVector()
            ),
            prerequisites_of_calc={self.all_state_ticket()},
        )
        self._width = 8 + self.nz
        self._inputs = np.zeros((self.n, self.function.n_in))
        self._outputs = np.zeros((self.n, self.function.n_out))
        self._call = self.function.bind(self._inputs, self._outputs)

    def _evaluate(self, context) -> np.ndarray:
        buf = self._inputs
        w = self._width
        buf[:, :w] = context.get_continuous_state_vector().CopyToVector().reshape(self.n, w)
        buf[:, w : w + 10] = self.reference_port.Eval(context)
        buf[:, w + 10 : w + 12] = self.disturbance_port.Eval(context)
        buf[:, w + 12 :] = (
            context.get_numeric_parameter(self._param_index).get_value().reshape(self.n, N_PARAMS)
        )
        self._call()
        return self._outputs

    def DoCalcTimeDerivatives(self, context, derivatives):
        out = self._evaluate(context)
        derivatives.get_mutable_vector().SetFromVector(out[:, : self._width].ravel())

    def _calc_state(self, context, output):
        x = context.get_continuous_state_vector().CopyToVector().reshape(self.n, self._width)
        output.SetFromVector(x[:, :8].ravel())

    def _calc_tau(self, context, output):
        output.SetFromVector(self._evaluate(context)[:, self._width :].ravel())


@dataclass
class BatchResult:
    """Logs of N arms run together: t (T,), x (N, 8, T), tau (N, 2, T), reference (10, T)."""

    scenario: Scenario
    params: list[ArmParams]
    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    reference: np.ndarray
    disturbance: np.ndarray
    wall_s: float
    ok: bool
    error: str

    def result(self, k: int):
        """Arm k as a `SimResult`, so that metrics, plots and files work unchanged."""
        from fjr_drake.diagram import SimResult

        x = self.x[k]
        ok, error = self.ok, self.error
        if ok and not np.all(np.isfinite(x)):
            ok, error = False, "non-finite state"
        return SimResult(
            self.scenario, self.params[k], self.t, x, self.reference, self.tau[k],
            self.disturbance, wall_s=self.wall_s / len(self.params), ok=ok, error=error,
        )  # fmt: skip


#: Above this many state entries the log uses a VectorLogSink, not dense output:
#: Drake's dense output stores a matrix of Polynomial objects per step, whose
#: cost grows with the state size (measured: 100 arms 3.9 s dense, 1.7 s sink).
DENSE_LOG_MAX_STATES = 40


def simulate_batch(
    scenario: Scenario, params: list[ArmParams], gain: HinfGain | None = None
) -> BatchResult:
    """Simulate N plants (one per parameter set) under the scenario's controller.

    For a few arms the log is Drake's dense output of the integrator
    (`StartDenseIntegration`), resampled on the scenario's uniform `log_period`
    grid: a `VectorLogSink` with a publish period stops the integrator at every
    sample (4,000 stops in 4 s), which caps the step at 1 ms although the error
    control allows ~1.6 ms (the scenario's `max_step_size` still applies). For
    larger batches a `VectorLogSink` is cheaper (`DENSE_LOG_MAX_STATES`). The
    run is advanced to each disturbance edge in turn so that no step straddles
    a discontinuity. The torque, reference and disturbance are evaluated on the
    grid from the same functions afterwards.
    """
    from fjr_drake.diagram import load_gain

    if scenario.realism.enabled:
        raise ValueError(
            "the fused/batched engine models no sampling, saturation or sensors: "
            "run realism scenarios with engine auto, compiled or python (sweep --engine drake)"
        )
    if scenario.controller == "proposed" and gain is None:
        gain = load_gain(scenario)
    builder = DiagramBuilder()
    loop = builder.AddNamedSystem("arms", FusedArmLoop(scenario, list(params), gain))
    trajectory = make_trajectory(scenario.trajectory, scenario.t_end)
    disturbance_traj = make_disturbance(scenario.disturbance, scenario.t_end)
    reference = builder.AddNamedSystem(
        "reference", TrajectorySource(trajectory, output_derivative_order=REFERENCE_DERIVATIVES)
    )
    disturbance = builder.AddNamedSystem("disturbance", TrajectorySource(disturbance_traj))
    builder.Connect(reference.get_output_port(), loop.reference_port)
    builder.Connect(disturbance.get_output_port(), loop.disturbance_port)
    use_dense = loop.full_state_port.size() <= DENSE_LOG_MAX_STATES
    sink = None
    if not use_dense:
        sink = builder.AddNamedSystem(
            "state_log", VectorLogSink(loop.full_state_port.size(), scenario.log_period)
        )
        builder.Connect(loop.full_state_port, sink.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    reasons: list[str] = []
    start = time.perf_counter()
    n = len(params)
    loop_context = loop.GetMyContextFromRoot(simulator.get_context())

    def monitor(root_context):
        x = loop_context.get_continuous_state_vector().CopyToVector()
        if not np.abs(x).max() <= scenario.divergence_bound:  # also catches NaN
            reasons.append(f"diverged at t = {root_context.get_time():.4f} s")
        elif time.perf_counter() - start > scenario.max_wall_s * n:
            reasons.append(f"wall-clock budget of {scenario.max_wall_s * n:g} s spent")
        else:
            return EventStatus.Succeeded()
        return EventStatus.ReachedTermination(loop, reasons[-1])

    simulator.set_monitor(monitor)
    integrator = simulator.get_mutable_integrator()
    stops = scenario.disturbance.edges(scenario.t_end)
    reached = 0.0
    try:
        simulator.Initialize()
        if use_dense:
            integrator.StartDenseIntegration()
        for stop in [*stops, scenario.t_end]:
            status = simulator.AdvanceTo(stop)
            reached = simulator.get_context().get_time()
            if reasons or status.reason() != status.ReturnReason.kReachedBoundaryTime:
                break
    except RuntimeError as exc:
        reasons.append(str(exc).strip().splitlines()[-1][:300])
    if use_dense:
        dense = integrator.StopDenseIntegration()
        count = int(np.floor(reached / scenario.log_period + 1e-9)) + 1
        grid = np.arange(count) * scenario.log_period
        if dense is not None and dense.get_number_of_segments() > 0:
            states = dense.vector_values(np.minimum(grid, dense.end_time()))
        else:
            x_now = loop_context.get_continuous_state_vector().CopyToVector()
            states = np.tile(x_now[:, None], count)
    else:
        log = sink.GetLog(sink.GetMyContextFromRoot(simulator.get_context()))
        grid, states = log.sample_times(), log.data()
        count = grid.size
    ref = np.vstack(
        [trajectory.vector_values(grid)]
        + [
            trajectory.derivative(k).vector_values(grid)
            for k in range(1, REFERENCE_DERIVATIVES + 1)
        ]
    )
    dist = disturbance_traj.vector_values(grid)
    width = loop._width
    rows = np.zeros((count * n, loop.function.n_in))
    s = states.reshape(n, width, count)
    rows[:, :width] = s.transpose(2, 0, 1).reshape(-1, width)
    rows[:, width : width + 10] = np.repeat(ref.T, n, axis=0)
    rows[:, width + 10 : width + 12] = np.repeat(dist.T, n, axis=0)
    rows[:, width + 12 :] = np.tile(np.array([p.to_vector() for p in params]), (count, 1))
    tau = loop.function.batch(rows)[:, width:].reshape(count, n, 2).transpose(1, 2, 0)
    wall = time.perf_counter() - start
    return BatchResult(
        scenario, list(params), grid, s[:, :8, :], tau, ref, dist,
        wall_s=wall, ok=not reasons, error=reasons[-1] if reasons else "",
    )  # fmt: skip
