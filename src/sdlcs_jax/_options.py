"""The option names of sdlcs_jax, in one place: a `Literal` alias and the tuple of its values
for every choice a user makes by name, and the one check that names the field.

A module that takes one of these options annotates it with the alias and validates it with
`check_choice(field, value, TUPLE)`; nothing else spells the values out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, get_args

#: The planning methods (`make_plan`, `sdlcs plan --method`), in the order of the comparison.
Method = Literal["miqpcc", "nominal", "erm", "ccc"]
METHODS: tuple[Method, ...] = get_args(Method)

#: A plan's method: a planning method, or "open_loop" (inputs given by the user).
PlanMethod = Literal["miqpcc", "nominal", "erm", "ccc", "open_loop"]
PLAN_METHODS: tuple[PlanMethod, ...] = get_args(PlanMethod)

#: The methods whose plans promise no violation probability (their task's Delta is not a
#: promise: the nominal plan is noise-free, ERM and CCC bound no joint probability).
UNPROMISED_METHODS: tuple[Method, ...] = ("nominal", "erm", "ccc")

#: The MIQPCC's contact form: "paper" (the paper's epsilon band in contact) or "lcp"
#: (y-bar = 0 in contact, what the exact LCP gives noise-free).
Contact = Literal["paper", "lcp"]
CONTACT_FORMS: tuple[Contact, ...] = get_args(Contact)

#: The planner's state covariance: the paper's (lambda deterministic), or propagated along the
#: plan's own contact modes and re-planned to a fixed point of the modes.
SigmaX = Literal["paper", "modes"]
SIGMA_X_MODES: tuple[SigmaX, ...] = get_args(SigmaX)

#: The MIQPCC's policy: "none" (the paper's open-loop inputs) or "lqr" (TV-LQR feedback along
#: the plan's modes, the closed-loop covariance and input chance constraints; docs/feedback.md).
Feedback = Literal["none", "lqr"]
FEEDBACK_MODES: tuple[Feedback, ...] = get_args(Feedback)

#: The contact forces at which the closed-loop covariance evaluates the parametric spread of
#: C lambda and F lambda: "lambda_u" (the paper's worst case, the default) or "planned" (the
#: last plan's own forces lambda-bar_k, first order like the mode linearisation; docs/feedback.md).
FeedbackForces = Literal["lambda_u", "planned"]
FEEDBACK_FORCES: tuple[FeedbackForces, ...] = get_args(FeedbackForces)

#: The MIQP planner's first point: "solver" (a short first solve of the MIP solver, the
#: default), "erm" (the modes of the ERM NLP, the QP of those modes and a local search over
#: single mode flips) or "nominal" (the same from the noise-free NLP's modes, ERM's where
#: those are infeasible); `planners/miqp/_first_point.py`.
FirstPoint = Literal["solver", "erm", "nominal"]
FIRST_POINTS: tuple[FirstPoint, ...] = get_args(FirstPoint)

#: The named runs of the MIQP planner's race (`MIQPSettings.race`): each a child process with
#: its own first point ("solver", "erm", "nominal") and SCIP settings ("_optimality": SCIP's
#: optimality emphasis; "_seed": another random seed); `planners/miqp/_race.py`.
RaceRun = Literal[
    "solver", "erm", "nominal", "erm_optimality", "nominal_optimality", "nominal_seed"
]
RACE_RUNS: tuple[RaceRun, ...] = get_args(RaceRun)

#: The cvxpy solvers that take a mixed-integer QP (`sdlcs plan --solver`, any case), in the
#: order of `planners.miqp.MIQP_SOLVERS`, which also names their pip packages: spelled out here
#: so that `--help` lists them without importing cvxpy (tests/test_cli.py keeps the two equal).
MIQPSolver = Literal["SCIP", "GUROBI", "CPLEX", "XPRESS", "MOSEK", "COPT"]
MIQP_SOLVER_NAMES: tuple[MIQPSolver, ...] = get_args(MIQPSolver)

#: The MIQP's formulation of the contact modes: "big_m" (the paper's big-M rows, the default),
#: "hull" (the big-M rows plus each step's convex hull of its modes with the perspective of
#: the cost, a tighter relaxation with the same optimum; `planners/miqp/_hull.py`) or "auto"
#: ("hull" where the contact rows do not depend on the states, D = 0; else "big_m":
#: `planners/miqp/_hull.py`, `auto_formulation`).
Formulation = Literal["big_m", "hull", "auto"]
FORMULATIONS: tuple[Formulation, ...] = get_args(Formulation)

#: SCIP's branching order on the modes: "scip" (SCIP's own, the default) or "state_first"
#: (the modes of the channels whose gap depends on the state, rows of D that are not zero,
#: before the others: the dual manipulators' arm contacts before the friction modes; the same
#: optimum, fewer nodes; `planners/miqp/_strategy.py`, docs/planner.md).
Branching = Literal["scip", "state_first"]
BRANCHINGS: tuple[Branching, ...] = get_args(Branching)

#: The MIQP's mode counts (one integer per contact channel): off (False, the default), on
#: (True) or "auto" (on where the formulation taken is the hull, whose relaxation bounds them).
ModeCounts = Literal[False, True, "auto"]
MODE_COUNTS: tuple[ModeCounts, ...] = get_args(ModeCounts)

#: How `certify` re-plans under calibrated back-offs: "miqp" (a time-limited MIQP started
#: from the cheapest feasible candidate mode sequence) or "modes" (that sequence's convex QP).
Replan = Literal["miqp", "modes"]
REPLANS: tuple[Replan, ...] = get_args(Replan)

#: The reading of Sigma_y (a task setting): see `sdlcs_jax.planners.sigma_y`.
SigmaY = Literal["paper", "parametric", "full"]
SIGMA_Y_MODES: tuple[SigmaY, ...] = get_args(SigmaY)

#: Which constraints count towards a violation in the verifier.
Events = Literal["all", "terminal"]
EVENTS: tuple[Events, ...] = get_args(Events)

#: Family-wise control over the entries of a checks file (`sdlcs check --familywise`).
Familywise = Literal["none", "bonferroni"]
FAMILYWISE: tuple[Familywise, ...] = get_args(Familywise)

#: The steps a state chance constraint applies at, by name (or a tuple of step indices).
When = Literal["running", "terminal", "all"]
WHEN: tuple[When, ...] = get_args(When)

#: The state rows the ERM and CCC baselines keep as hard constraints on the mean.
StateConstraints = Literal["terminal", "all"]
STATE_CONSTRAINT_MODES: tuple[StateConstraints, ...] = get_args(StateConstraints)


#: The verifier's random-number generator: "threefry" (JAX's threefry2x32 keys, the default:
#: every stored number), "splitmix64" (SplitMix64 counters, faster) or "threefry_fast" (the
#: default's threefry bits, inverted by the faster `ndtri_block`); docs/generators.md.
Rng = Literal["threefry", "splitmix64", "threefry_fast"]
RNGS: tuple[Rng, ...] = get_args(Rng)


def check_choice(field: str, value: object, choices: Sequence[object]) -> None:
    """Raise `ValueError("<field>: expected one of <choices>, got <value>")` unless `value` is
    one of `choices`."""
    if value not in choices:
        raise ValueError(f"{field}: expected one of {tuple(choices)}, got {value!r}")
