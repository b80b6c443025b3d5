"""`fjr export`: the scenario's controller as standalone C99 for a drive."""

from __future__ import annotations

from fjr_drake.cli.common import load_scenario, out_dir

__all__ = ["add_parser", "command"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export",
        help="the scenario's sampled controller as standalone C99 (one header, one source)",
        description="Write the scenario's controller (its law, design and constants, sampled "
        "as its realism section says: control_period, speed, speed_filter, delay_samples, "
        "torque_limit) as OUT/NAME.h and OUT/NAME.c: NAME_init and NAME_step, no allocation, "
        "only <math.h> (docs/deploy.md).",
    )
    p.add_argument(
        "--scenario", required=True, help="scenario YAML with realism.control_period > 0"
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--name", default="fjr_controller", help="file and function prefix (default %(default)s)"
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="also compile the files with cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic",
    )
    p.set_defaults(func=command)


def command(args) -> int:
    import subprocess

    from fjr_drake.codegen.export import STRICT_FLAGS, describe, write_controller
    from fjr_drake.codegen.tape import compiler
    from fjr_drake.errors import CompilerNotFound
    from fjr_drake.sim.diagram import discrete_law

    scenario, _ = load_scenario(args.scenario)
    if not scenario.realism.sampled:
        raise ValueError(
            f"{args.scenario}: realism.control_period is 0 (a continuous controller); a drive "
            "samples: set realism.control_period (s), e.g. 1.0e-3"
        )
    out = out_dir(args.out)
    law = discrete_law(scenario)
    about = [f"scenario: {args.scenario} (controller: {scenario.controller})", *describe(law)]
    header, source = write_controller(law, out, args.name, about)
    print(f"wrote {header} and {source}: {scenario.controller}, period {law.sampling.period:g} s")
    if args.check:
        cc = compiler()
        if cc is None:
            raise CompilerNotFound("--check")
        done = subprocess.run(
            [cc, *STRICT_FLAGS, "-c", str(source), "-o", str(out / f"{args.name}.o")],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            raise ValueError(f"{source} does not compile: {done.stderr.strip()[:500]}")
        (out / f"{args.name}.o").unlink()
        print(f"  compiles with {cc} {' '.join(STRICT_FLAGS)}")
    return 0
