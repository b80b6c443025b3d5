"""The `fjr` command line: thin argparse layer over the package's functions."""

from __future__ import annotations

import argparse
import sys


def _add_lmi(sub) -> None:
    p = sub.add_parser(
        "lmi", help="solve the vertex LMIs (19) and write the certified design as JSON"
    )
    p.add_argument("--scenario", help="YAML file with a `design:` section (optional)")
    p.add_argument("--gamma", type=float, help="override the design's gamma")
    p.add_argument("--solver", choices=["clarabel", "scs", "csdp"], help="override the solver")
    p.add_argument(
        "--backend",
        choices=["drake", "cvxpy"],
        default="drake",
        help="formulate the SDPs in Drake's MathematicalProgram (default) or in cvxpy",
    )
    p.add_argument("--out", required=True, help="path of the JSON file to write")
    p.set_defaults(func=_cmd_lmi)


def _cmd_lmi(args) -> int:
    from fjr_drake.lmi import cli_lmi

    return cli_lmi(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fjr", description="Robust backstepping H-infinity control of a flexible-joint arm."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_lmi(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"fjr {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
