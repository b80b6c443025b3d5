"""What every `fjr` command shares: the parser class and help format of the commands,
the error kinds `main` reports in one line, the output paths, and loading a scenario
with its arm resolved."""

from __future__ import annotations

import argparse
from pathlib import Path

from fjr_drake.errors import FjrError

__all__ = [
    "CONTROLLER_HELP",
    "ERRORS",
    "CommandParser",
    "HelpFormatter",
    "arm_controllers",
    "load_scenario",
    "out_dir",
    "out_file",
]

#: What each controller name means, for every option that offers them (the names are
#: `scenario.scenario.CONTROLLERS`).
CONTROLLER_HELP = (
    "proposed: the paper's law (Theorem 1 with the robust terms of III.C); "
    "paper_robust: III.C as written; ce: Theorem 1 alone (certainty equivalence, no "
    "robust terms); baseline: PID + flexible-joint feedforward; improved: the paper's "
    "design with disturbance observers, designed for a control period (the one to deploy)"
)


class HelpFormatter(argparse.HelpFormatter):
    """argparse's help with each option's default shown, `(default: X)`, unless its help
    already says it or there is none to show (no value, a flag, a subcommand's option
    whose default comes from before the subcommand)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (
            "default" in text
            or not action.option_strings
            or action.default in (None, False, argparse.SUPPRESS)
        ):
            return text
        return f"{text} (default: %(default)s)"


class CommandParser(argparse.ArgumentParser):
    """The parser of a command (`fjr COMMAND`) and of its subcommands: the help format
    above, and `--debug` accepted after the command too (`fjr run ... --debug`)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        # SUPPRESS: not given here keeps the value `fjr --debug COMMAND` set (or False)
        self.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,
            help="show the traceback of an error",
        )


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
