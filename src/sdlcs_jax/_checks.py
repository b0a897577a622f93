r"""The CI probability checks of a `checks.toml`: its schema, and running a whole file.

A file holds one or more `[[check]]` tables:

```toml
[[check]]
plan = "plans/sliding_box_miqpcc_d0.1.json"   # relative to the TOML file
delta = 0.1          # optional: default the plan's own Delta (required for nominal/ERM/CCC)
confidence = 0.95    # optional
max_samples = 200000 # optional (the budget)
seed = 0             # optional; per-plan random numbers are derived from it and the plan
events = "all"       # optional: "all" or "terminal"
rng = "threefry"     # optional: the generator (default: `run_checks`' rng, `sdlcs check --rng`)
expect = "PASS"      # PASS, FAIL or INCONCLUSIVE
note = "..."         # optional, free text
```

**Family-wise control.** Each entry's verdict is wrong with probability at most
$\alpha = 1 -$ confidence; over $m$ entries the chance of at least one wrong verdict is bounded
only by $\min(1, m\alpha)$ (42 entries at 95 %, each at its worst case and independent:
$1 - 0.95^{42} = 0.88$). With
`familywise="bonferroni"` every entry is tested at $\alpha / m$, so by the union bound the
probability of any wrong verdict in the file is at most $\alpha$ (of each entry's own
confidence, the smallest). Holm's step-down is not offered: here every entry decides between
two directions (PASS or FAIL), a correct decision in one entry carries no evidence about the
others, and with such directional decisions a step-down can exceed $\alpha$ (by about
$\alpha^2$ when two plans sit at their bound); Bonferroni is what this structure permits.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

from ._errors import SDLCSError
from ._limits import MAX_SAMPLES as MAX_SAMPLES  # (a checks file's limits: the CLI's)
from ._limits import MAX_SEED as MAX_SEED
from ._options import EVENTS, FAMILYWISE, RNGS, Events, Familywise, Rng, check_choice
from ._sequential import FAIL, INCONCLUSIVE, PASS

if TYPE_CHECKING:  # the verifier (and JAX) load only when checks run
    from ._verify import CheckResult

DEFAULT_BUDGET = 200_000
VERDICTS = (PASS, FAIL, INCONCLUSIVE)
_KEYS = {"plan", "delta", "confidence", "max_samples", "seed", "events", "rng", "expect", "note"}


class ChecksFileError(SDLCSError, ValueError):
    """A checks file is malformed; the message names the file, the entry and the field."""


@dataclasses.dataclass(frozen=True)
class CheckSpec:
    """One `[[check]]` entry, validated."""

    plan: Path  # resolved against the checks file's folder
    expect: str
    delta: float | None = None
    confidence: float = 0.95
    max_samples: int = DEFAULT_BUDGET
    seed: int = 0
    events: Events = "all"
    note: str = ""
    rng: Rng | None = None  # the entry's generator; None: the one the run is given


@dataclasses.dataclass(frozen=True)
class CheckOutcome:
    """A check's result beside its expectation."""

    spec: CheckSpec
    result: "CheckResult"
    confidence_used: float  # after the family-wise correction

    @property
    def as_expected(self) -> bool:
        return self.result.verdict == self.spec.expect

    @property
    def contradicts(self) -> bool:
        """A decided verdict (PASS or FAIL) other than the expected one."""
        return not self.as_expected and self.result.verdict != INCONCLUSIVE

    def to_dict(self) -> dict:
        out = self.result.to_dict()
        out.update(
            {
                "plan": str(self.spec.plan),
                "expect": self.spec.expect,
                "as_expected": self.as_expected,
                "confidence_requested": self.spec.confidence,
                "note": self.spec.note,
            }
        )
        return out


def read_checks(path: str | Path) -> list[CheckSpec]:
    """Read and validate a checks file; every error names the file, entry and field."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ChecksFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise ChecksFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ChecksFileError(f"{path}: not valid TOML: {exc}") from None
    extra = set(data) - {"check"}
    if extra:
        raise ChecksFileError(
            f"{path}: unknown top-level key(s) {sorted(extra)}; expected [[check]]"
        )
    entries = data.get("check")
    if not isinstance(entries, list) or not entries:
        raise ChecksFileError(f"{path}: expected one or more [[check]] tables")
    return [_spec(path, i, c) for i, c in enumerate(entries)]


def _spec(path: Path, i: int, c: dict) -> CheckSpec:
    where = f"{path}: check[{i}]"
    unknown = set(c) - _KEYS
    if unknown:
        raise ChecksFileError(f"{where}: unknown key(s) {sorted(unknown)}")
    for key in ("plan", "expect"):
        if key not in c:
            raise ChecksFileError(f"{where}: missing key {key!r}")
    if not isinstance(c["plan"], str) or not c["plan"]:
        raise ChecksFileError(
            f"{where}.plan: expected a path relative to {path.name}, got {_shown(c['plan'])}"
        )
    if c["expect"] not in VERDICTS:
        raise ChecksFileError(
            f"{where}.expect: expected PASS, FAIL or INCONCLUSIVE, got {_shown(c['expect'])}"
        )
    for key, lo, hi in (("max_samples", 1, MAX_SAMPLES), ("seed", 0, MAX_SEED)):
        value = c.get(key, lo)
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            raise ChecksFileError(
                f"{where}.{key}: expected an integer in [{lo}, {hi:_}], got {_shown(value)}"
            )
    for key in ("delta", "confidence"):
        v = c.get(key, 0.5)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 1:
            raise ChecksFileError(f"{where}.{key}: expected a number in (0, 1), got {_shown(v)}")
    if c.get("events", "all") not in EVENTS:
        raise ChecksFileError(
            f"{where}.events: expected one of {EVENTS}, got {_shown(c['events'])}"
        )
    if "rng" in c and c["rng"] not in RNGS:
        raise ChecksFileError(f"{where}.rng: expected one of {RNGS}, got {_shown(c['rng'])}")
    if not isinstance(c.get("note", ""), str):
        raise ChecksFileError(f"{where}.note: expected a string, got {_shown(c['note'])}")
    return CheckSpec(
        plan=path.parent / c["plan"],
        expect=c["expect"],
        delta=None if "delta" not in c else float(c["delta"]),
        confidence=float(c.get("confidence", 0.95)),
        max_samples=int(c.get("max_samples", DEFAULT_BUDGET)),
        seed=int(c.get("seed", 0)),
        events=c.get("events", "all"),
        note=c.get("note", ""),
        rng=c.get("rng"),
    )


def _shown(value: object) -> str:
    """A value of a checks file as TOML writes it (a string quoted, true/false), cut short."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = json.dumps(value)
    elif isinstance(value, dict):
        text = "a table"
    else:
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def corrected_confidence(confidence: float, entries: int, familywise: Familywise) -> float:
    """The per-entry confidence that gives the file `confidence` family-wise (see above)."""
    check_choice("familywise", familywise, FAMILYWISE)
    if familywise == "none":
        return confidence
    return 1.0 - (1.0 - confidence) / entries


def run_checks(
    specs: list[CheckSpec],
    plans: list,
    *,
    familywise: Familywise = "none",
    progress: bool | None = None,
    rng: Rng = "threefry",
) -> list[CheckOutcome]:
    """Run every check (plans already loaded and validated, in the order of `specs`); `rng`
    is the generator of the entries that name none."""
    from ._verify import check

    check_choice("familywise", familywise, FAMILYWISE)
    check_choice("rng", rng, RNGS)
    out = []
    for spec, plan in zip(specs, plans, strict=True):
        conf = corrected_confidence(spec.confidence, len(specs), familywise)
        result = check(
            plan,
            spec.delta,
            confidence=conf,
            max_samples=spec.max_samples,
            seed=spec.seed,
            events=spec.events,
            progress=progress,
            rng=spec.rng or rng,
        )
        out.append(CheckOutcome(spec, result, conf))
    return out


def family_error_bound(outcomes: list[CheckOutcome]) -> float:
    """The union bound on P(some verdict in the file is wrong): the sum of the entries' alpha."""
    return min(1.0, math.fsum(1.0 - o.confidence_used for o in outcomes))
