"""The `sdlcs` argument parser: every command, its options and its `--help`."""

from __future__ import annotations

import argparse
import textwrap

from .._options import (
    BRANCHINGS,
    CONTACT_FORMS,
    EVENTS,
    FAMILYWISE,
    FEEDBACK_FORCES,
    FEEDBACK_MODES,
    FIRST_POINTS,
    FORMULATIONS,
    METHODS,
    MIQP_SOLVER_NAMES,
    REPLANS,
    RNGS,
    SIGMA_X_MODES,
    SIGMA_Y_MODES,
)
from ._common import (
    CONTACT_MODEL_HELP,
    Parser,
    contact_model_arg,
    delta_arg,
    delta_z_arg,
    gap_arg,
    horizon_arg,
    integer_arg,
    nonneg_arg,
    positive_arg,
    samples_arg,
    seconds_arg,
    seed_arg,
    time_limit_arg,
    unit_arg,
)

RNG_HELP = (
    "random-number generator: threefry (default; every stored number), splitmix64 "
    "(SplitMix64 counters: fastest on the CPU, other samples of the same distribution) or "
    "threefry_fast (threefry's bits, a faster inversion: the default's samples to a few ulp); "
    "docs/generators.md"
)

EXAMPLES = {
    "plan": "sdlcs plan sliding_box --delta 0.1 -o verify/plans/sliding_box_miqpcc_d0.1.json",
    "verify": "sdlcs verify verify/plans --samples 100000 --json report.json",
    "report": "sdlcs report verify/plans -o report",
    "check": "sdlcs check verify/checks.toml",
    "compare": "sdlcs compare cartpole_softwalls --samples 100000 --out docs/results",
    "systems": "sdlcs systems",
    "paper-plans": "sdlcs paper-plans --out verify/plans",
}


DESCRIPTION = """\
Chance-constrained plans for stochastic linear complementarity systems, and their honest
Monte Carlo verification.

  plan     solve the paper's MIQPCC (or a baseline) for a benchmark and store the plan
  verify   estimate each stored plan's violation probability with an exact interval
  report   verify plans and write a static HTML report with figures
  check    CI gate: sequential PASS/FAIL tests listed in a checks.toml
  compare  the paper's Tables I-III: every method, one verifier, one seed
  systems  the benchmark systems and every value the paper leaves unstated
  paper-plans  (re)generate the stored plans of verify/plans at the paper's settings

Exit status: 0 all good; 1 a plan FAILS (verify) or a decided verdict differs from the
expected one (check), or planning failed (plan); 2 unusable input (a malformed plan or checks
file, an unknown system, a bad option); 3 undecided: a plan is INCONCLUSIVE (verify) or a check
spent its budget without deciding where a decision was expected (check), and nothing failed;
4 an internal error (a crash: never a verdict's status; one line on stderr, the traceback
with --verbose, which every command takes); 141 stdout closed before all was written
(`sdlcs systems | head -1`): no message, the status of a process killed by SIGPIPE; 130
stopped by Ctrl-C (plan: the plan so far written where SCIP had one, status "interrupted";
any other command: "interrupted" on stderr).
"""


def parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    p = Parser(
        prog="sdlcs",
        description=DESCRIPTION,
        epilog="examples:\n" + "\n".join(f"  {v}" for v in EXAMPLES.values()),
        formatter_class=fmt,
    )
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, help_, description, verbose="on an internal error, print the traceback"):
        # --verbose on every command, each its own action (argparse's `parents` would share
        # one action object between the commands, and a command's own --verbose resolving
        # the conflict would strip the option string from all of them)
        cmd = sub.add_parser(
            name,
            help=help_,
            description=textwrap.dedent(description),
            epilog=f"example:\n  {EXAMPLES[name]}",
            formatter_class=fmt,
        )
        cmd.add_argument("--verbose", action="store_true", help=verbose)
        return cmd

    pl = add(
        "plan",
        "plan a benchmark and write the plan file",
        """\
        Plan SYSTEM at joint violation probability DELTA and write a self-contained plan
        file (JSON, format sdlcs-plan/1). Methods: miqpcc (the paper's chance-constrained
        MIQP, default), nominal (noise-free contact-implicit MIQP), erm (Drnach and Zhao
        2021), ccc (Drnach, Zhang and Zhao 2021).""",
        verbose="the solvers' own logs (CVXPY, SCIP) on stdout; the traceback of an internal error",
    )
    pl.add_argument("system", help="benchmark name (see `sdlcs systems`)")
    pl.add_argument("--delta", type=delta_arg, required=True, help="joint violation probability")
    pl.add_argument(
        "--method",
        default="miqpcc",
        choices=METHODS,
        help="planning method: miqpcc (the paper's, default), nominal, erm or ccc (see above)",
    )
    pl.add_argument(
        "--solver",
        default="SCIP",
        metavar="NAME",
        help=f"cvxpy MIQP solver for miqpcc and nominal: {', '.join(MIQP_SOLVER_NAMES)} (any "
        "case; default SCIP; another must be installed: its error names the pip package); erm "
        "and ccc use IPOPT",
    )
    pl.add_argument(
        "--time-limit",
        type=time_limit_arg,
        default=60.0,
        metavar="SECONDS",
        help="solver time limit in all (default 60, as paper-plans; 'none': no limit); at the "
        "limit the best plan found is written with its gap (status time_limit)",
    )
    pl.add_argument("--mip-gap", type=gap_arg, default=1e-4, help="relative MIP gap (1e-4)")
    pl.add_argument("--beta", type=nonneg_arg, default=1e3, help="ERM weight (erm, ccc)")
    pl.add_argument(
        "--delta-z",
        type=delta_z_arg,
        default=0.5,
        help="CCC risk Delta_z (ccc; in [0.5, 1): below 0.5 no contact is possible)",
    )
    pl.add_argument(
        "--sigma-y",
        choices=SIGMA_Y_MODES,
        default=None,
        help="the covariance of the contact residual y the planner takes: paper (default: "
        "C lambda and F lambda random at the worst case lambda_u, plus V), parametric (every "
        "uncertain parameter's effect on y, plus V) or full (parametric plus D Sigma_x D^T); "
        "docs/planner.md",
    )
    pl.add_argument(
        "--contact",
        choices=CONTACT_FORMS,
        default="paper",
        help="contact form: the paper's epsilon band, or y = 0 as the exact LCP",
    )
    pl.add_argument(
        "--sigma-x",
        choices=SIGMA_X_MODES,
        default="paper",
        help="state covariance: the paper's (lambda deterministic), or along the plan's own "
        "contact modes, re-planned to a fixed point (miqpcc)",
    )
    pl.add_argument(
        "--feedback",
        choices=FEEDBACK_MODES,
        default="none",
        help="none: the paper's open-loop inputs; lqr: a policy, inputs planned with TV-LQR "
        "gains along the plan's modes (closed-loop covariance, input chance constraints; "
        "miqpcc; docs/feedback.md)",
    )
    pl.add_argument(
        "--feedback-forces",
        choices=FEEDBACK_FORCES,
        default=None,
        help="with --feedback lqr: the contact forces at which the closed-loop covariance "
        "takes the parametric spread of C lambda and F lambda: lambda_u (the default, the "
        "paper's worst case) or planned (the last plan's own forces; docs/feedback.md)",
    )
    pl.add_argument(
        "--first-point",
        choices=FIRST_POINTS,
        default="solver",
        help="the MIQP's first incumbent: SCIP's own short solve (default), or the modes of "
        "the ERM / noise-free NLP improved by a local search over mode flips, no MIP solver "
        "(miqpcc, nominal; docs/planner.md)",
    )
    pl.add_argument(
        "--threads",
        type=integer_arg("a positive integer", 1, 64),
        default=1,
        help="SCIP threads: 1 (default), or N > 1 for SCIP's concurrent solve (N solvers race; "
        "miqpcc, nominal)",
    )
    pl.add_argument(
        "--formulation",
        choices=FORMULATIONS,
        default="big_m",
        help="the MIQP's contact modes: big_m (the paper's rows, default) or hull (plus each "
        "step's convex hull of its modes and the cost's perspective: a tighter relaxation, "
        "the same optimum; proves the sliding box with --first-point erm --mode-counts, "
        "slows the dual manipulators) or auto (hull where the contact rows do not depend on "
        "the states, the sliding box; big_m elsewhere); miqpcc, nominal; docs/planner.md",
    )
    counts = pl.add_mutually_exclusive_group()
    counts.add_argument(
        "--mode-counts",
        action="store_const",
        const=True,
        default=False,
        dest="mode_counts",
        help="add one integer per contact channel, its count of active steps (with "
        "--formulation hull bounded from the first incumbent's cost before the solve); "
        "SCIP's presolve off (miqpcc, nominal; docs/planner.md)",
    )
    counts.add_argument(
        "--mode-counts-auto",
        action="store_const",
        const="auto",
        dest="mode_counts",
        help="--mode-counts only where the hull is taken (with --formulation auto: the "
        "sliding box)",
    )
    pl.add_argument(
        "--branching",
        choices=BRANCHINGS,
        default="scip",
        help="SCIP's order of branching on the contact modes: scip (SCIP's own, default) or "
        "state_first (first the modes of the channels whose gap depends on the state, the "
        "rows of D that are not zero: the dual manipulators' arm contacts; then SCIP's own "
        "scores). Exact: only the search order changes. It helps where the proof is the "
        "exhaustion of the tree, as on the dual manipulators with --first-point erm: 0.42-0.66 "
        "of the nodes, median 0.86 of the time to the proof (15 of 16 runs faster), measured "
        "on a loaded 2-core machine; the box (no state-dependent gap) and the cartpole (every "
        "gap state-dependent) keep SCIP's order. SCIP only; miqpcc, nominal; docs/planner.md",
    )
    pl.add_argument(
        "--race",
        type=_race_arg,
        default=None,
        metavar="RUN,RUN",
        help="race SCIP runs with different settings, each in its own process, on the same "
        "MIQP; the first proof stops the others, the plan is the cheapest point of all with "
        "the best bound of all (off by default; e.g. --race erm,nominal: the two first "
        "points; runs: " + ", ".join(_race_runs()) + "; miqpcc, nominal; docs/planner.md)",
    )
    pl.add_argument("--u-bound", type=positive_arg, default=None, help="override the input bound")
    pl.add_argument(
        "--lambda-u",
        type=positive_arg,
        nargs="+",
        default=None,
        metavar="L",
        help="lambda upper bound, one value or one per channel",
    )
    pl.add_argument("--horizon", type=horizon_arg, default=None, help="override the horizon N")
    pl.add_argument("-o", "--output", required=True, help="plan file to write")
    pl.add_argument(
        "--quiet", action="store_true", help="no progress and no summary line (errors only)"
    )
    cg = pl.add_argument_group(
        "certified plans (miqpcc)",
        "--certify: calibrate the plan's back-offs on samples of calibration seeds, then "
        "certify P(violation) <= DELTA on fresh samples of an independent certificate seed "
        "(docs/certify.md). A plan that fails its certificate is not written (exit 1).",
    )
    cg.add_argument("--certify", action="store_true", help="calibrate and certify the plan")
    cg.add_argument(
        "--calibration-samples", type=samples_arg, default=50_000, help="per calibration (5e4)"
    )
    cg.add_argument("--calibration-seed", type=seed_arg, default=1, help="first calibration seed")
    cg.add_argument(
        "--certificate-samples", type=samples_arg, default=100_000, help="certificate rollouts"
    )
    cg.add_argument(
        "--certificate-seed",
        type=seed_arg,
        default=1_000_003,
        help="seed of the certificate's fresh samples (default 1000003); must not be a "
        "calibration seed (--calibration-seed + j for each re-plan j)",
    )
    cg.add_argument(
        "--certificate-method",
        choices=("clopper_pearson", "sequential"),
        default="clopper_pearson",
        help="clopper_pearson (default: the exact interval on all --certificate-samples) or "
        "sequential (the anytime-valid test of `sdlcs check`, stopping once decided; "
        "--certificate-samples is its budget)",
    )
    cg.add_argument(
        "--certify-iterations", type=horizon_arg, default=6, help="most re-plans of the loop (6)"
    )
    cg.add_argument(
        "--replan",
        choices=REPLANS,
        default="modes",
        help="how the loop re-plans: modes (the convex QP of the cheapest feasible known mode "
        "sequence; an MIQP only where none is feasible) or miqp (a time-limited MIQP from there)",
    )

    ve = add(
        "verify",
        "Monte Carlo verification of stored plans",
        """\
        Verify every plan file given (directories are searched for *.json). Prints one row
        per plan: the planned Delta, the estimated violation probability with its exact
        (Clopper-Pearson) interval, and the verdict: PASS if the interval lies below Delta,
        FAIL if above, INCONCLUSIVE otherwise; NO_DELTA for nominal, ERM and CCC plans,
        which promise no violation probability (test them with `sdlcs check` and a delta).
        Each plan draws its own random numbers, derived from --seed and the plan's content.
        Exit status 1 if any plan FAILS, else 3 if any is INCONCLUSIVE (raise --samples),
        else 0; 2 on unusable input.""",
    )
    ve.add_argument(
        "paths", nargs="+", metavar="PLAN_OR_DIR", help="plan files, or directories of them"
    )
    ve.add_argument("--samples", type=samples_arg, default=100_000, help="rollouts per plan (1e5)")
    ve.add_argument(
        "--seed",
        type=seed_arg,
        default=0,
        help="random seed (default 0; each plan draws its own numbers from it and its content)",
    )
    ve.add_argument(
        "--confidence", type=unit_arg, default=0.95, help="of the two-sided intervals (0.95)"
    )
    ve.add_argument(
        "--events",
        choices=EVENTS,
        default="all",
        help="which constraints count: all (default) or the terminal set",
    )
    ve.add_argument(
        "--json",
        dest="json_out",
        default=None,
        metavar="OUT",
        help="also write a JSON report (format sdlcs-report/1)",
    )
    ve.add_argument(
        "--recheck-certificate",
        action="store_true",
        help="re-run each certified plan's certificate samples and compare the counts "
        "(exit 1 on a mismatch)",
    )
    ve.add_argument(
        "--count-solutions",
        action="store_true",
        help="count LCPs with several solutions (slower; enumeration)",
    )
    ve.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="also write the HTML report of `sdlcs report` to DIR (exact contact model only)",
    )
    ve.add_argument(
        "--contact-model",
        type=contact_model_arg,
        default=None,
        metavar="MODEL",
        help=CONTACT_MODEL_HELP,
    )
    ve.add_argument(
        "--rng",
        choices=RNGS,
        default="threefry",
        help=RNG_HELP,
    )
    ve.add_argument("--quiet", action="store_true", help="no progress bars")
    where = ve.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="count the samples on the Dask cluster of this scheduler, e.g. tls://host:8786 "
        "(needs sdlcs_jax[cluster]; same numbers; see docs/cluster.md: never expose an "
        "unsecured scheduler)",
    )
    where.add_argument(
        "--local-cluster",
        type=integer_arg("a positive number of workers", 1, 1024),
        default=None,
        metavar="N",
        help="count the samples on a local Dask cluster of N worker processes (127.0.0.1 only)",
    )

    rp = add(
        "report",
        "verify plans and write a static HTML report",
        """\
        Verify every plan file given (directories are searched for *.json) as `sdlcs
        verify` does, and write a self-contained HTML report to DIR: DIR/index.html lists
        the plans, FAILs first, and plots the obtained against the planned Delta; a page
        per plan shows the sampled trajectories against the state bounds, where and when
        the violations happen, the input and contact-force plans, mode agreement, the
        noise-free replay against the plan, and the plan's settings and provenance. It
        opens from the file: no server, no network. Every plan file is validated before
        any work; the report is written whole or not at all, and DIR must be new, empty
        or an earlier report. Needs matplotlib: pip install 'sdlcs_jax[report]'.
        Exit status 0 once written, FAILs included (gate CI with `sdlcs check`).""",
    )
    rp.add_argument(
        "paths", nargs="+", metavar="PLAN_OR_DIR", help="plan files, or directories of them"
    )
    rp.add_argument("-o", "--output", required=True, metavar="DIR", help="report directory")
    rp.add_argument("--samples", type=samples_arg, default=100_000, help="rollouts per plan (1e5)")
    rp.add_argument(
        "--seed",
        type=seed_arg,
        default=0,
        help="random seed (default 0; each plan draws its own numbers from it and its content)",
    )
    rp.add_argument("--quiet", action="store_true", help="no progress bars, no summary line")

    ch = add(
        "check",
        "run the sequential CI checks of a checks.toml",
        """\
        Each [[check]] entry names a plan (relative to the TOML file), the bound delta
        (default: the plan's Delta), confidence, max_samples, seed, events, rng (optional:
        the generator of its samples, default --rng) and the expected verdict (PASS, FAIL
        or INCONCLUSIVE). The anytime-valid sequential test
        looks at fixed sample counts (1024 * ceil(2^(j/4)), then max_samples) and stops as
        soon as it decides; a decision is wrong with probability at most 1 - confidence.
        Each row shows the samples and looks used and the confidence sequence's interval
        at the stopping time (each end a one-sided bound at the confidence, valid although
        the test stopped when it had decided).

        Exit status: 0 every verdict as expected; 1 a decided verdict (PASS or FAIL) differs
        from the expected one; 3 no contradiction, but an entry ran out of budget
        (INCONCLUSIVE) where a decision was expected: raise its max_samples and re-run with
        the same seed (that continues the same test, and keeps its guarantee). Do not
        re-run with new seeds until it passes: each new seed is a new chance of a wrong
        verdict, and the guarantee is void.""",
    )
    ch.add_argument("checks", help="path to checks.toml")
    ch.add_argument(
        "--familywise",
        choices=FAMILYWISE,
        default="none",
        help="bonferroni: test each of the m entries at (1 - confidence) / m, so that the "
        "probability of any wrong verdict in the file is at most 1 - confidence",
    )
    ch.add_argument(
        "--rng",
        choices=RNGS,
        default="threefry",
        help=RNG_HELP + "; for the entries without an rng field of their own",
    )
    ch.add_argument(
        "--json",
        dest="json_out",
        default=None,
        metavar="OUT",
        help="also write the results as JSON (format sdlcs-check/1)",
    )
    ch.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="also write a static HTML report: each entry's interval at the stopping time "
        "against its delta, MISMATCHes first (needs matplotlib)",
    )
    ch.add_argument("--quiet", action="store_true", help="no progress bars")

    co = add(
        "compare",
        "the paper's comparison table for one benchmark",
        """\
        Plan every method at the paper's settings (MIQPCC at the paper's Delta values, the
        nominal noise-free plan, ERM at beta = 1e3, 1e4, 1e5, CCC at Delta_z = 0.5), or
        load them from --plans (by the file names of `sdlcs paper-plans`; the missing ones
        are planned, up to --time-limit seconds per MIQP: minutes in all), verify each
        with the same sample count and seed, on all constraints and on the terminal set
        alone (as the paper judges its baselines), and write Markdown and JSON tables.""",
    )
    co.add_argument("system", help="benchmark name (see `sdlcs systems`)")
    co.add_argument("--samples", type=samples_arg, default=100_000, help="rollouts per plan (1e5)")
    co.add_argument(
        "--seed",
        type=seed_arg,
        default=0,
        help="random seed (default 0; each plan draws its own numbers from it and its content)",
    )
    co.add_argument("--plans", default=None, help="directory of stored plans to reuse")
    co.add_argument("--time-limit", type=seconds_arg, default=60.0, help="per MIQP solve [s] (60)")
    co.add_argument("--out", default=".", help="directory for <system>.md and <system>.json")
    co.add_argument(
        "--contact-model",
        type=contact_model_arg,
        default=None,
        metavar="MODEL",
        help=CONTACT_MODEL_HELP,
    )
    co.add_argument("--quiet", action="store_true", help="no progress bars")

    add("systems", "list the benchmark systems", "List the benchmarks and their chosen values.")

    pp = add(
        "paper-plans",
        "plan every benchmark at the paper's settings",
        """\
        Plan the three benchmarks at every Delta of the paper's tables (MIQPCC), the
        nominal noise-free plan and the baselines (ERM at beta = 1e3, 1e4, 1e5; CCC at
        Delta_z = 0.5), writing one plan file each, named
        <system>_<method>[_lcp]_<d|b|z><value>.json (<system>_nominal[_lcp].json for the
        nominal plan; _lcp: contact="lcp"). This is how verify/plans is made.""",
    )
    pp.add_argument("--out", default="verify/plans", help="directory (default verify/plans)")
    pp.add_argument(
        "--systems",
        nargs="+",
        default=None,
        metavar="SYSTEM",
        help="benchmarks to plan (default all three; see `sdlcs systems`)",
    )
    pp.add_argument(
        "--methods",
        nargs="+",
        default=list(METHODS),
        choices=METHODS,
        help="methods to plan (default all four)",
    )
    pp.add_argument(
        "--contacts",
        nargs="+",
        default=list(CONTACT_FORMS),
        choices=CONTACT_FORMS,
        help="MIQPCC and nominal contact forms to plan (default both)",
    )
    pp.add_argument("--time-limit", type=seconds_arg, default=60.0, help="per MIQP solve [s] (60)")
    pp.add_argument("--quiet", action="store_true", help="no line per plan written")
    return p


def _race_runs() -> tuple[str, ...]:
    from .._options import RACE_RUNS

    return RACE_RUNS


def _race_arg(text: str) -> tuple[str, ...]:
    """`--race erm,nominal`: two or more different run names."""
    runs = tuple(r.strip() for r in text.split(",") if r.strip())
    bad = [r for r in runs if r not in _race_runs()]
    if bad or len(runs) < 2 or len(set(runs)) != len(runs):
        raise argparse.ArgumentTypeError(
            f"expected two or more different runs of {', '.join(_race_runs())} separated "
            f"by commas, got {text!r}"
        )
    return runs
