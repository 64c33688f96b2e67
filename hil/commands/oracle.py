"""``hil oracle``: the least max |y| the plant's physics allow on a scenario, as a run folder."""

from __future__ import annotations

import argparse
import math
import shlex
import sys

from hil.artefacts.folder import check_writable
from hil.commands._args import add_out_arguments, prepare_out
from hil.config.scenario import builtin_names, load_scenario
from hil.errors import ConfigError
from hil.plugins import resolve
from hil.sil.outputs import write_run

def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "oracle",
        parents=[common],
        help="the physical limit: the least max |y| any controller could reach on a scenario (optimal control)",
        description="Solve an optimal-control problem over the plant's own equations (docs/oracle.md) with "
        "full knowledge of the runway, wind and aircraft: the least max |y| of the centre of gravity while "
        "stopping at --decel. Says keepable (the main gears stay on the runway; the trajectory is re-flown "
        "on the rig's kernel, period by period), not_keepable (faster than any trajectory can decelerate, "
        "decided before any solve; or IPOPT finds the stop locally infeasible, or its optimum leaves the "
        "runway) or not_converged. Writes a run folder as hil sil does "
        "(metrics.json with oracle_* keys, timeseries.csv, recording.rrd, plot.png) and oracle.npz, the trajectory "
        "and its tracking gains, which hil sil --controller track:DIR follows in the rig's plant. Exit 0 with a "
        "verdict, 1 if the solver did not converge.",
        epilog=f"built-in scenarios: {', '.join(builtin_names())}",
    )
    p.add_argument("--scenario", required=True, help="a built-in scenario name or a TOML file")
    add_out_arguments(p, out_help="run folder to write (created if missing)")
    p.add_argument("--decel", type=float, default=None, metavar="MPS2",
                   help="mean deceleration to stop at (default: the scenario's braking.min_decel_mps2, or its "
                        "target_decel_mps2 if it has no floor)")  # fmt: skip
    p.add_argument("--warm", default="lqr", metavar="CONTROLLER",
                   help="the controller whose SIL run is the solver's first guess (default: lqr)")
    p.add_argument("--max-iter", type=int, default=400, metavar="N", help="IPOPT's iteration limit (default: 400)")
    p.add_argument("--hessian", choices=("limited-memory", "exact"), default="limited-memory",
                   help="IPOPT's Hessian: limited-memory (L-BFGS, default: a few seconds an iteration less) or exact")
    p.add_argument("--no-plot", action="store_true", help="skip plot.png (faster)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.oracle.problem import OracleOptions, horizon_periods, required_decel
    from hil.oracle.tracking import reference, write_reference
    from hil.oracle.witness import solve_and_witness

    if args.decel is not None and not 0.0 < args.decel < math.inf:
        raise ConfigError("--decel", "mps2", "a deceleration > 0 m/s^2", args.decel)
    if args.max_iter < 1:
        raise ConfigError("--max-iter", "max_iter", "a whole number >= 1", args.max_iter)
    warm = resolve(args.warm, "--warm").spec
    check_writable(args.out)
    scenario = load_scenario(args.scenario)
    run_id = prepare_out(args, shlex.join(["hil", *args.argv]))
    decel = required_decel(scenario, args.decel)
    n = horizon_periods(scenario, decel)
    print(f"hil oracle: {scenario.name}: stop at {decel:g} m/s^2 within {n} periods ({n * scenario.control_period_s:.2f} s); "
          f"first guess from {warm}; IPOPT, {args.hessian} Hessian, at most {args.max_iter} iterations", file=sys.stderr, flush=True)  # fmt: skip
    result, answer = solve_and_witness(scenario, OracleOptions(decel_mps2=args.decel, warm=warm, max_iter=args.max_iter,
                                                               hessian=args.hessian))  # fmt: skip
    solve_s = result.metrics["oracle_solve_s"]
    # the trajectory and its tracking gains, for --controller track:DIR (docs/oracle.md, "Following it"): worked out
    # before any file is written, so that a Ctrl-C leaves no answer at all rather than half of one
    ref = reference(scenario, answer.states, answer.inputs, source=str(args.out))
    files = write_run(result, args.out, run_id=run_id, plot=not args.no_plot)
    files["reference"] = write_reference(ref, args.out)
    m = result.metrics
    print(f"{scenario.name} / oracle: {m['oracle_verdict']} ({answer.status}, {answer.iterations} iterations, {solve_s:.1f} s) -> {args.out}")
    for key in ("oracle_objective", "oracle_margin_m", "oracle_decel_mps2", "oracle_decel_bound_mps2", "oracle_defect",
                "oracle_warm_max_lateral_m", "max_abs_lateral_m", "stop_distance_m", "mean_decel_mps2"):  # fmt: skip
        v = m.get(key)
        print(f"  {key:26s} {v:.4g}" if isinstance(v, float) else f"  {key:26s} {v}")
    for kind, path in files.items():
        print(f"  {kind:26s} {path}")
    return 1 if m["oracle_verdict"] == "not_converged" else 0
