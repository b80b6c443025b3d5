"""`fjr lmi`: solve the vertex LMIs (19) and write the certified design."""

from __future__ import annotations

from fjr_drake.cli.common import load_scenario, out_file

__all__ = ["add_parser", "command", "polytope_table"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "lmi",
        help="solve the vertex LMIs (19) and write the certified design as JSON",
        description="Solve the 8 vertex LMIs (19) of the H-infinity design (the largest "
        "lambda_min(Q) at the fixed gamma), certify it (at the vertices, at 10,000 random "
        "states of the box and by a local search for the worst state) and write it as JSON, "
        "the file a scenario's `design:` names; beside it the same design on the tighter "
        "sector polytopes. A few seconds.",
    )
    p.add_argument("--scenario", help="YAML file with a `design:` section (optional)")
    p.add_argument(
        "--arm",
        help="a scenario YAML with an `arm:` (e.g. scenarios/acrobot_flexible.yaml): design "
        "for that arm; without --scenario, by the tuning rules (d, h, gamma) and the bounds "
        "from its trajectory and disturbance, the design `fjr run` uses (cached)",
    )
    p.add_argument("--gamma", type=float, help="override the design's gamma")
    p.add_argument("--solver", choices=["clarabel", "scs", "csdp"], help="override the solver")
    p.add_argument(
        "--backend",
        choices=["drake", "cvxpy"],
        default="drake",
        help="formulate the SDPs in Drake's MathematicalProgram or in cvxpy",
    )
    p.add_argument(
        "--period",
        type=float,
        help="design for this sampling period T in s: the improved law's period rule (the "
        "rule a scenario's realism.control_period goes through; 0: continuous, designed for "
        "1 kHz); prints the law's numbers for T",
    )
    p.add_argument(
        "--rule",
        choices=["compress", "rate_bound"],
        default="compress",
        help="with --period: compress (the state weight h that makes the slow s-loop mode "
        "fast enough, the fast one capped in the law) or rate_bound (the design whose "
        "fastest s-loop mode is <= beta / T)",
    )
    p.add_argument(
        "--no-compare",
        action="store_true",
        help="skip the side-by-side design on the sector polytopes (same solver; a few "
        "seconds with clarabel, minutes with csdp)",
    )
    p.add_argument("--out", required=True, help="path of the JSON file to write")
    p.set_defaults(func=command)


def command(args) -> int:
    import dataclasses
    import time

    from fjr_drake.design.sdp import solve_design
    from fjr_drake.design.spec import DesignSpec, load_design_spec

    start = time.perf_counter()
    spec = load_design_spec(args.scenario) if args.scenario else DesignSpec()
    arm_design, gains = None, None
    if args.arm:
        spec, arm_design, gains = _arm_spec(args, spec)
    if args.period is not None and arm_design is None:
        from fjr_drake.design.period import period_design_spec

        spec = period_design_spec(args.period, args.rule, spec)
    changes: dict = {}
    if args.gamma is not None:
        changes.update(gamma=float(args.gamma), rule="max_lambda_min")
    if args.solver:
        changes["solver"] = args.solver
    if changes and arm_design is None:
        spec = dataclasses.replace(spec, **changes)
    out = out_file(args.out)
    # a DesignError is reported by `main`; the arm's own designs were solved above (by its
    # rules, with --gamma and --solver as its design.gamma and design.solver)
    design = arm_design or solve_design(spec, args.backend)
    print(design.summary())
    if args.period is not None:
        from fjr_drake.design.period import period_summary

        print(period_summary(design, args.period, args.rule, gains))
    extra = {}
    if not args.no_compare:
        from fjr_drake.design.sdp import compare_polytopes

        extra["polytope_comparison"] = compare_polytopes(design.spec, backend=args.backend)
        print(polytope_table(extra["polytope_comparison"]))
    out = design.save(out, extra=extra)
    print(f"wrote {out} ({time.perf_counter() - start:.2f} s)")
    return 0


def _arm_spec(args, spec):
    """(spec, design or None, the period rule's numbers or None) for `--arm FILE`: with
    `--scenario`, the scenario's design section on the arm; else the arm's own design by
    the rules (the one its runs use, with --gamma and --solver as its design.gamma and
    design.solver), or with `--period` the improved law's design for that period on it."""
    import dataclasses

    from fjr_drake.sim.arm import design_bounds

    def adjust(sc):
        if sc.is_paper_arm:
            raise ValueError("--arm: the file has no `arm:` other than the paper's")
        design = dataclasses.replace(
            sc.design,
            solver=args.solver or sc.design.solver,
            gamma=sc.design.gamma if args.gamma is None else float(args.gamma),
        )
        sc = dataclasses.replace(sc, design=design)
        if args.period is not None:
            improved = dataclasses.replace(sc.improved, period=args.period, lmi_rule=args.rule)
            sc = dataclasses.replace(sc, controller="improved", improved=improved)
        return sc

    arm_scenario, _ = load_scenario(args.arm, say=lambda _msg: None, adjust=adjust)
    if args.scenario:
        if args.period is not None:
            raise ValueError(
                "--period with --arm designs the arm's improved law from the arm's own "
                "design: leave out --scenario"
            )
        return dataclasses.replace(spec, params=arm_scenario.nominal), None, None
    from fjr_drake.scenario.designs import improved_rule, scenario_design

    b = design_bounds(arm_scenario)
    print(
        f"arm of {args.arm}: bounds |dq| <= ({b['dq_max'][0]:g}, {b['dq_max'][1]:g}) "
        f"rad/s from the motion peak ({b['motion_peak_rad_s'][0]:.3g}, "
        f"{b['motion_peak_rad_s'][1]:.3g}) and the pulse kick "
        f"({b['pulse_kick_rad_s'][0]:.3g}, {b['pulse_kick_rad_s'][1]:.3g}) rad/s"
    )
    if args.period is None:
        design = scenario_design(arm_scenario)
        return design.spec, design, None
    gains, design = improved_rule(arm_scenario)
    return design.spec, design, gains


def polytope_table(rows: list[dict]) -> str:
    """The design on each vertex set (`design.sdp.compare_polytopes`) as a text table."""
    lines = [
        "  vertex set           vertices  gamma_min  lambda_min(Q)  gain (q2=0)  gain max"
        "  worst (9) sampled  adversarial"
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"  {r['polytope']:20s} {r['vertices']:8d}  not solved: {r['error'][:60]}")
            continue
        lines.append(
            f"  {r['polytope']:20s} {r['vertices']:8d}  {r['gamma_min']:9.4f}  "
            f"{r['lambda_min_q']:13.4f}  {r['gain_norm']:11.5f}  {r['gain_norm_max']:8.5f}  "
            f"{r['worst_sampled_eig']:17.4f}  {r['adversarial_eig']:11.4f}"
        )
    return "\n".join(lines)
