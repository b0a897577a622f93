"""The paper's tables as data: its Monte Carlo results, the settings of every row, and the
name of each row's plan file."""

from __future__ import annotations

from collections.abc import Iterable

from .. import systems
from .._options import CONTACT_FORMS, METHODS, Contact, Method

#: The paper's Monte Carlo results (1000 samples): obtained Delta per setting (MIQPCC: per
#: planned Delta; ERM: per beta; CCC: per Delta_z).
PAPER_RESULTS = {
    "cartpole_softwalls": {
        "miqpcc": {0.5: 0.190, 0.2: 0.147, 0.1: 0.085, 0.02: 0.020},
        "erm": {1e3: 0.75, 1e4: 1.0, 1e5: 1.0},
        "ccc": {0.5: 0.91},
    },
    "sliding_box": {
        "miqpcc": {0.5: 0.080, 0.1: 0.051, 0.01: 0.027, 0.002: 0.010},
        "erm": {1e3: 1.0, 1e4: 1.0, 1e5: 1.0},
        "ccc": {0.5: 0.91},
    },
    "dual_manipulators": {
        "miqpcc": {0.5: 0.419, 0.4: 0.317, 0.3: 0.257, 0.2: 0.217},
        "erm": {1e3: 1.0, 1e4: 1.0, 1e5: 1.0},
        "ccc": {0.5: 1.0},
    },
}
#: The ERM weights of the paper's tables.
PAPER_BETAS = (1e3, 1e4, 1e5)
#: CCC's Delta_z in the paper's tables.
CCC_DELTA_Z = 0.5
#: Task settings of the contact="lcp" variant that differ from the benchmark's defaults: the
#: cartpole needs more input authority when it cannot use the epsilon band as extra force
#: (measured: infeasible at 4 N, feasible from about 6 N).
LCP_VARIANT_TASK = {"cartpole_softwalls": {"u_bound": 6.0}}


def plan_filename(
    system: str, method: Method, value: float | None = None, contact: Contact = "paper"
) -> str:
    """`<system>_<method>[_lcp]_<d|b|z><value>.json`: d = Delta, b = beta, z = Delta_z.

    `_lcp` marks plans made with `contact="lcp"` (y-bar = 0 in contact). The nominal plan
    has no setting (it is noise-free, so Delta does not change it): `<system>_nominal[_lcp].json`,
    and `value` is ignored.
    """
    variant = "_lcp" if contact == "lcp" else ""
    if method == "nominal":
        return f"{system}_nominal{variant}.json"
    tag = {"miqpcc": "d", "erm": "b", "ccc": "z"}[method]
    return f"{system}_{method}{variant}_{tag}{value:g}.json"


def paper_settings(
    system: str,
    methods: Iterable[Method] = METHODS,
    contacts: Iterable[Contact] = CONTACT_FORMS,
) -> list[tuple[Method, float | None, Contact]]:
    """`(method, value, contact)` of the paper's table for `system`: MIQPCC and the nominal
    plan in each contact form of `contacts` (the nominal plan's value is None)."""
    out: list[tuple[Method, float | None, Contact]] = []
    contacts = tuple(contacts)
    for method in methods:
        if method == "miqpcc":
            deltas = systems.benchmark(system).paper_deltas
            out += [("miqpcc", d, c) for c in contacts for d in deltas]
        elif method == "nominal":
            out += [("nominal", None, c) for c in contacts]
        elif method == "erm":
            out += [("erm", b, "paper") for b in PAPER_BETAS]
        elif method == "ccc":
            out.append(("ccc", CCC_DELTA_Z, "paper"))
        else:
            raise ValueError(f"methods: unknown method {method!r}")
    return out
