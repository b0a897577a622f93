"""Power of the sequential check, by exact dynamic programming (no simulation).

For Delta in {0.2, 0.02, 0.002}, budgets {1e4, 1e5, 1e6} and true p / Delta in
{0.5, 0.8, 0.9, 1.0, 1.1, 1.25, 2}: P(PASS), P(FAIL) and the mean samples of

- `sequential`: today's check (`sdlcs_jax.SequentialTest`, one-sided beta mixtures with
  concentration 30, looks of `look_schedule`);
- `sequential_c1`: the same test with the concentration of the previous check's prior (1);
- `previous_2dev` / `previous_16dev`: the previous check (a two-sided beta-binomial mixture
  Beta(1, (1 - Delta) / Delta), threshold 1/alpha, a look after every chunk of 32 blocks of 1024
  per device: 65,536 samples on 2 devices, 524,288 on 16);
- `fixed_cp95`: `verify`'s fixed-n rule (PASS if the two-sided 95 % Clopper-Pearson interval
  lies below Delta, FAIL if above; each error <= 0.025);
- `fixed_onesided`: the most powerful fixed-n rule with each error <= 0.05 (the one-sided
  Clopper-Pearson bound), the reference a sequential test can at best approach at its budget.

And the target of issue 12: the smallest budget, in units of 1/Delta, at which each rule decides
right with probability >= 0.9 at both p = 0.8 Delta and p = 1.25 Delta.

Writes benchmarks/results/check_power.json. Usage:

    python benchmarks/check_power.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from _machine import machine
from scipy import special

from sdlcs_jax._sequential import (
    SequentialTest,
    exact_oc,
    fixed_n_boundaries,
    look_schedule,
)

ROOT = Path(__file__).resolve().parents[1]
ALPHA = 0.05
DELTAS = (0.2, 0.02, 0.002)
BUDGETS = (10_000, 100_000, 1_000_000)
RATIOS = (0.5, 0.8, 0.9, 1.0, 1.1, 1.25, 2.0)
MULTIPLES = tuple(range(100, 801, 20))  # budgets in units of 1 / Delta for the target search


def previous_boundaries(looks, delta: float, alpha: float):
    """The previous check: log M_n(Delta) >= log(1/alpha) for the Beta(1, (1-D)/D) mixture."""
    a0, b0 = 1.0, max((1.0 - delta) / delta, 1.0)
    thr = math.log(1 / alpha)

    def ev(k, n):
        return (
            special.betaln(a0 + k, b0 + n - k)
            - special.betaln(a0, b0)
            - k * math.log(delta)
            - (n - k) * math.log1p(-delta)
        )

    a, b = [], []
    for n in looks:
        k = np.arange(n + 1)
        e = ev(k, n)
        lo = (e >= thr) & (k < n * delta)
        hi = (e >= thr) & (k >= n * delta)
        a.append(int(k[lo].max()) if lo.any() else -1)
        b.append(int(k[hi].min()) if hi.any() else n + 1)
    return np.array(a), np.array(b)


def chunk_looks(budget: int, chunk: int) -> tuple[int, ...]:
    return (*range(chunk, budget, chunk), budget)


RULES = (
    "sequential",
    "sequential_c1",
    "previous_2dev",
    "previous_16dev",
    "fixed_cp95",
    "fixed_onesided",
)


def rule(name: str, delta: float, budget: int):
    """(looks, a, b) of one rule: PASS iff S <= a_j, FAIL iff S >= b_j at look j."""
    if name in ("sequential", "sequential_c1"):
        looks = look_schedule(budget)
        c = 1.0 if name == "sequential_c1" else SequentialTest(delta).concentration
        return (looks, *SequentialTest(delta, 1 - ALPHA, concentration=c).boundaries(looks))
    if name.startswith("previous"):
        looks = chunk_looks(budget, 65_536 if name == "previous_2dev" else 524_288)
        return (looks, *previous_boundaries(looks, delta, ALPHA))
    level = ALPHA / 2 if name == "fixed_cp95" else ALPHA
    return ((budget,), *fixed_n_boundaries(budget, delta, level))


def right_at_both(looks, a, b, delta: float) -> tuple[float, float]:
    low = exact_oc(looks, a, b, 0.8 * delta).p_pass
    high = exact_oc(looks, a, b, 1.25 * delta).p_fail
    return low, high


def target_budget(name: str, delta: float) -> dict:
    """The smallest multiple m (budget m / Delta) with P(right) >= 0.9 at 0.8 and 1.25 Delta."""
    for m in MULTIPLES:
        budget = int(math.ceil(m / delta))
        looks, a, b = rule(name, delta, budget)
        low, high = right_at_both(looks, a, b, delta)
        if low >= 0.9 and high >= 0.9:
            return {
                "multiple": m,
                "p_right_0.8": low,
                "p_right_1.25": high,
                "mean_samples_0.8": exact_oc(looks, a, b, 0.8 * delta).mean_samples,
                "mean_samples_1.25": exact_oc(looks, a, b, 1.25 * delta).mean_samples,
                "budget": budget,
            }
    return {"multiple": None, "searched_up_to": MULTIPLES[-1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="Delta = 0.002 and budget 1e5 only")
    args = ap.parse_args()
    deltas = (0.002,) if args.quick else DELTAS
    budgets = (100_000,) if args.quick else BUDGETS
    t0 = time.perf_counter()
    table = []
    for delta in deltas:
        for budget in budgets:
            for name in RULES:
                looks, a, b = rule(name, delta, budget)
                for r in RATIOS:
                    oc = exact_oc(looks, a, b, r * delta)
                    table.append(
                        {
                            "rule": name,
                            "delta": delta,
                            "budget": budget,
                            "p_over_delta": r,
                            "looks": len(looks),
                            "p_pass": oc.p_pass,
                            "p_fail": oc.p_fail,
                            "mean_samples": oc.mean_samples,
                        }
                    )
            print(f"delta {delta:g} budget {budget:,}: done", flush=True)
    targets = {
        name: {f"{d:g}": target_budget(name, d) for d in deltas}
        for name in ("sequential", "fixed_cp95", "fixed_onesided", "previous_2dev")
    }
    out = {
        "benchmark": "check_power",
        "method": "exact dynamic programming over the looks (sdlcs_jax._sequential.exact_oc)",
        "alpha": ALPHA,
        "machine": machine(),
        "wall_s": time.perf_counter() - t0,
        "table": table,
        "target_400_over_delta": targets,
    }
    path = ROOT / "benchmarks" / "results" / "check_power.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    for name, per in targets.items():
        print(name, {d: v.get("multiple") for d, v in per.items()})
    print(f"wrote {path} in {out['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
