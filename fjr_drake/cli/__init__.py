"""The `fjr` command line: one module per command, over the package's functions.

`main` (the `fjr` entry point) and `build_parser` are in `cli.main`; each command
(`run`, `paper`, `rates`, `l2gain`, `lmi`, `sweep`, `bench`) is its own module with
`add_parser(subparsers)` and `command(args)`, and `cli.common` holds the helpers they
share (output paths, loading a scenario, the errors reported in one line). Every
heavy import happens inside a command, so that `fjr --help` starts fast.
"""

from fjr_drake.cli.common import ERRORS
from fjr_drake.cli.main import build_parser, main
from fjr_drake.cli.sweep import CURVE_SAMPLES, curve_samples

__all__ = ["CURVE_SAMPLES", "ERRORS", "build_parser", "curve_samples", "main"]
