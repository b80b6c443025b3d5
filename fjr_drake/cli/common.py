"""What every `fjr` command shares: the error kinds `main` reports in one line, the
output paths, and loading a scenario with its arm resolved."""

from __future__ import annotations

from pathlib import Path

from fjr_drake.errors import FjrError

__all__ = ["ERRORS", "arm_controllers", "load_scenario", "out_dir", "out_file"]


def _errors() -> tuple[type[BaseException], ...]:
    import yaml

    return (FjrError, ValueError, OSError, yaml.YAMLError)


#: The kinds of error that `main` reports in one line with exit status 2.
ERRORS = _errors()


def out_dir(path: str, option: str = "--out") -> Path:
    """The output directory `path`, made if missing; one-line errors if it cannot be."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option} {out} is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{option} {out}: cannot create the directory ({exc.strerror})") from None
    import os

    if not os.access(out, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {out}: the directory is not writable")
    return out


def out_file(path: str, option: str = "--out") -> Path:
    """The output file `path`: not a directory; its directory made if missing."""
    out = Path(path)
    if out.is_dir():
        raise ValueError(f"{option} {out} is a directory, not a file")
    out_dir(str(out.parent), f"{option} {out}: its directory")
    return out


def load_scenario(path: str, say=print, adjust=None):
    """(scenario, record): the file loaded, changed by `adjust(scenario) -> scenario` when
    given (a command's flags), and its arm resolved (`sim.arm.resolve_scenario`: a model
    file's parameters, the tuned constants, the arm's cached design), with what the arm
    brought printed; the paper's arm comes back as it is (record {})."""
    from fjr_drake.errors import InputFileError, one_line
    from fjr_drake.scenario.scenario import load_scenario
    from fjr_drake.sim.arm import arm_summary, resolve_scenario

    scenario = load_scenario(path)
    if adjust is not None:
        try:
            scenario = adjust(scenario)
        except ValueError as exc:
            raise InputFileError(f"{path}: {one_line(exc)}") from None
    record: dict = {}
    try:
        resolved = resolve_scenario(scenario, progress=say, record=record)
    except ValueError as exc:
        raise InputFileError(f"{path}: {one_line(exc)}") from None
    if record:
        say(arm_summary(record))
    return resolved, record


def arm_controllers(base, controllers: tuple, given: str, default: tuple) -> tuple:
    """`controllers` without `paper_robust` when the base scenario's arm is not the paper's
    (its bounding constants were measured on the paper's arm, `sim.arm.PAPER_ROBUST_REFUSAL`);
    asked for by name, refused."""
    if base is None or base.is_paper_arm or "paper_robust" not in controllers:
        return controllers
    if given != ",".join(default):
        from fjr_drake.sim.arm import PAPER_ROBUST_REFUSAL

        raise ValueError(f"--controllers: {PAPER_ROBUST_REFUSAL}")
    print("  (paper_robust keeps constants sized on the paper's arm: left out)")
    return tuple(c for c in controllers if c != "paper_robust")
