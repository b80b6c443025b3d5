"""fjr_drake: robust backstepping H-infinity control of flexible-joint arms, on Drake.

The package is layered; each layer imports only the ones below it:

    cli        the `fjr` command line
    studies    the paper's experiment, the rate study, the benchmark, the sweeps
    output     tables, figures, the animation, JSON helpers
    analysis   metrics, the empirical L2 gain, targets, a run's row
    sim        the diagram factory, the engines, `simulate`, results
    systems    the Drake LeafSystems (plant, controllers, fused loop, realism, multibody)
    codegen    the tracer and the compiled plant, laws and loop
    scenario   scenarios, signals, the realism spec, uncertainty models
    design     the H-infinity design: the vertex LMIs (19) and their certificate
    laws       the control laws as pure functions
    model      parameters, equations (13)-(14), jets
    errors     every exception

The main entry points are importable from here: `ArmParams`, `FlexibleJointArm`,
`Scenario`, `simulate`, `compute_metrics`, `solve_design`. They are loaded on
first use, so that `import fjr_drake.model` stays free of `pydrake.systems`.
"""

from __future__ import annotations

import importlib
import os

# Every matrix of the package is small (2 x 2 to 8 x 8, or stacks of them), where a
# multi-threaded BLAS only adds the hand-offs between its threads: on 2 shared cores
# OpenBLAS's threads made the design's adversarial search (scipy's L-BFGS-B, 24 starts)
# 25 to 40 times slower than one thread (1.5 to 3.4 s against 0.06 to 0.09 s, measured
# under a load of 5.5), and `fjr paper`'s numbers are the same with one thread. Set before
# numpy is loaded (it reads it then); a value the user set is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__all__ = [
    "ArmParams",
    "FlexibleJointArm",
    "FlexibleJointArm_",
    "Scenario",
    "compute_metrics",
    "simulate",
    "solve_design",
]
__version__ = "0.1.0"

_EXPORTS = {
    "ArmParams": "fjr_drake.model.params",
    "FlexibleJointArm": "fjr_drake.systems.plant",
    "FlexibleJointArm_": "fjr_drake.systems.plant",
    "Scenario": "fjr_drake.scenario.scenario",
    "compute_metrics": "fjr_drake.analysis.metrics",
    "simulate": "fjr_drake.sim.simulate",
    "solve_design": "fjr_drake.design.sdp",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fjr_drake' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
