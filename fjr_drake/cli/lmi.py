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
    from fjr_drake.model.dynamics import is_chain

    start = time.perf_counter()
    arm_scenario = _arm_scenario(args) if args.arm else None
    if arm_scenario is not None and is_chain(arm_scenario.nominal):
        return _chain_command(args, arm_scenario, start)
    spec = load_design_spec(args.scenario) if args.scenario else DesignSpec()
    arm_design, gains = None, None
    if arm_scenario is not None:
        spec, arm_design, gains = _arm_spec(args, spec, arm_scenario)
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


def _chain_command(args, scenario, start: float) -> int:
    """`fjr lmi --arm FILE` on an arm of n joints: its sampled design (the one `fjr run`
    uses, from the cache or computed), or with --period the improved law's for that
    period; solved again when --solver or --gamma ask for another than the cached one.
    Prints the design and its sampled certificate; writes the design as JSON."""
    import dataclasses
    import time

    from fjr_drake.design.sampled import solve_sampled_design
    from fjr_drake.scenario.designs import chain_improved_rule, scenario_design

    if args.scenario:
        raise ValueError(
            "--scenario with --arm on an arm of n joints: its design section holds the "
            "two-link arms' vertex design; leave out --scenario (the arm's design: keys "
            "are in the --arm file)"
        )
    if args.backend != "drake":
        raise ValueError(
            "--backend cvxpy: an arm of n joints is designed by LMIs at sampled states, "
            "formulated in Drake's MathematicalProgram only; leave out --backend"
        )

    out = out_file(args.out)
    n = scenario.nominal.n
    if args.period is None:
        design, path = scenario_design(scenario), scenario.design.file
        what = "the arm's design (the paper's law)"
    else:
        (gains, design, rule), path = chain_improved_rule(scenario), scenario.improved.design
        what = f"the improved law's design for T = {args.period:g} s"
    print(f"arm of {args.arm}: {n} joints; {what}: {path}")
    changes: dict = {}
    if args.solver and args.solver != design.spec.solver:
        changes["solver"] = args.solver
    if args.gamma is not None and args.gamma != design.gamma:
        changes["gamma"] = float(args.gamma)
    if changes:
        asked = ", ".join(f"--{k} {v}" for k, v in changes.items())
        print(f"solving it again with {asked} (the cached design is not replaced)")
        design = solve_sampled_design(dataclasses.replace(design.spec, **changes), _progress)
    print(design.summary())
    if args.period is not None:
        print(
            f"period rule: T_d = {1e3 * gains.design_period:.4g} ms, alpha1 = alpha2 = "
            f"{gains.alpha1:.4g} 1/s, Lambda = {gains.lam[0]:.4g} 1/s, s-loop cap "
            f"{1.0 / gains.compression:.4g} 1/s; slow compressed s-loop mode at q_f "
            f"{rule['slow_mode_reached']:.4g} 1/s (asked {rule['slow_mode_target']:.4g})"
        )
    if not args.no_compare:
        print(
            "  (no comparison on the sector polytopes: they are a construction of the two-link arm)"
        )
    out.write_text(design.to_json())
    print(f"wrote {out} ({time.perf_counter() - start:.2f} s)")
    return 0


def _progress(message: str) -> None:
    """A long design's progress (what `resolve_scenario` and the design say while they
    work), without the summary of the arm that `load_scenario` prints after."""
    if not message.startswith("arm"):
        print(message, flush=True)


def _arm_scenario(args):
    """The `--arm` file's scenario, resolved (its design from the cache or computed, with
    progress), with --solver and --gamma as its design.solver and design.gamma and, with
    --period, the improved law's design for that period."""
    import dataclasses

    from fjr_drake.sim.arm import arm_model
    from fjr_drake.systems.chain_file import ChainModel

    def adjust(sc):
        if sc.is_paper_arm:
            raise ValueError("--arm: the file has no `arm:` other than the paper's")
        if isinstance(arm_model(sc), ChainModel):
            # a chain's design is solved again with them (`_chain_command`), not resolved so
            return _with_period(sc)
        design = dataclasses.replace(
            sc.design,
            solver=args.solver or sc.design.solver,
            gamma=sc.design.gamma if args.gamma is None else float(args.gamma),
        )
        return _with_period(dataclasses.replace(sc, design=design))

    def _with_period(sc):
        if args.period is None:
            return sc
        improved = dataclasses.replace(sc.improved, period=args.period, lmi_rule=args.rule)
        return dataclasses.replace(sc, controller="improved", improved=improved)

    return load_scenario(args.arm, say=_progress, adjust=adjust)[0]


def _arm_spec(args, spec, arm_scenario):
    """(spec, design or None, the period rule's numbers or None) for `--arm FILE` of a
    two-link arm (`arm_scenario`, `_arm_scenario`): with `--scenario`, the scenario's
    design section on the arm; else the arm's own design by the rules (the one its runs
    use, with --gamma and --solver as its design.gamma and design.solver), or with
    `--period` the improved law's design for that period on it."""
    import dataclasses

    from fjr_drake.sim.arm import design_bounds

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
