"""`fjr bench`: time the closed loop side by side with its peers."""

from __future__ import annotations

from fjr_drake.cli.common import out_file

__all__ = ["add_parser", "command"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="time the closed loop side by side: the Drake paths, CasADi/CVODES, scipy",
        description="Time one 4 s run of the paper's nominal case by every path (the default "
        "modular diagram, the fused engine, CasADi/CVODES interpreted and compiled, scipy), "
        "in interleaved rounds (medians), with each path's error against an RK5 reference; "
        "then a sweep of --samples samples by `fjr sweep` beside a CasADi sweep. Prints the "
        "table (and the stages as they start, on stderr); about 30 s on 2 cores.",
    )
    p.add_argument("--json", help="write the results as JSON to this path")
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds per path (median)")
    p.add_argument(
        "--samples", type=int, default=1000, help="sweep samples (0: no sweep comparison)"
    )
    p.add_argument("--workers", type=int, default=2, help="workers of both sweeps")
    p.add_argument("--python", action="store_true", help="also time the all-Python engine")
    p.add_argument("--no-scipy", action="store_true", help="skip scipy's solve_ivp")
    p.add_argument(
        "--before", action="store_true", help="also sweep with --engine batched (the old path)"
    )
    p.set_defaults(func=command)


def command(args) -> int:
    import json
    import sys
    import time

    from fjr_drake.studies.bench import bench_table, run_bench

    if args.repeats < 1 or args.samples < 0 or args.workers < 1:
        raise ValueError("--repeats and --workers must be >= 1 and --samples >= 0")
    start = time.perf_counter()

    def say(message: str) -> None:  # progress on stderr: the table alone on stdout
        print(f"bench [{time.perf_counter() - start:5.1f} s] {message}", file=sys.stderr)

    results = run_bench(
        say=say,
        repeats=args.repeats,
        include_python=args.python,
        sweep_samples=args.samples,
        scipy=not args.no_scipy,
        workers=args.workers,
        before=args.before,
    )
    print(bench_table(results))
    if args.json:
        out_file(args.json, "--json").write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0
