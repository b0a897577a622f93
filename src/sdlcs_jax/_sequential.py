r"""The sequential check's test: two one-sided beta-mixture confidence sequences.

**The statistic.** Let $X_1, X_2, \dots$ be i.i.d. Bernoulli($p$) (a sample violates or not),
$S_n = \sum_{i \le n} X_i$, and $\pi = \mathrm{Beta}(a, b)$ with mean $\Delta$,
$a = c$, $b = c (1 - \Delta) / \Delta$ (`concentration` $c$: the prior weighs as much as
$c / \Delta$ samples). For a level $q \in (0, 1)$ let $\pi_q^-$ and $\pi_q^+$ be $\pi$
restricted to $(0, q)$ and to $(q, 1)$, and

$$E^-_n(q) = \int \Big(\tfrac{x}{q}\Big)^{S_n} \Big(\tfrac{1-x}{1-q}\Big)^{n - S_n}
\,d\pi_q^-(x), \qquad E^+_n(q) = \text{the same with } \pi_q^+ .$$

**Theorem (the guarantee).** For every $p \ge q$, $E^-_n(q)$ is a non-negative
supermartingale with $E^-_0 = 1$ (a martingale at $p = q$); for every $p \le q$, so is
$E^+_n(q)$. *Proof:* for one $x < q$ the factor of one sample has mean
$p x / q + (1 - p)(1 - x)/(1 - q) = 1 + (p - q)(x - q) / (q (1 - q)) \le 1$ when $p \ge q$;
a mixture of such products keeps the property (Fubini). By Ville's inequality,
$\Pr_p(\exists n: E^-_n(q) \ge 1/\alpha) \le \alpha$ for $p \ge q$, and likewise $E^+$ for
$p \le q$.

**The test.** After each look, PASS when $E^-_n(\Delta) \ge 1/\alpha$, FAIL when
$E^+_n(\Delta) \ge 1/\alpha$ ($\alpha = 1 -$ confidence). A PASS is wrong only when $p > \Delta$,
and then it needs $E^-(\Delta)$ to cross $1/\alpha$: probability $\le \alpha$. A FAIL is wrong
only when $p \le \Delta$: probability $\le \alpha$ by the same argument. Because Ville's bound
holds for all $n$ at once, this is true for *any* look schedule and any stopping rule, however
often one looks, and for a budget chosen or enlarged afterwards: re-running with the same seed
and a larger budget replays the same samples and continues the same test. Re-running with new
seeds until a PASS appears is a different matter: each run is a fresh chance of an error, and
the guarantee is void.

**The interval at the stopping time.** $U_n = \sup\{q: E^-_n(q) < 1/\alpha\}$ and
$L_n = \inf\{q: E^+_n(q) < 1/\alpha\}$. Since $U_n < p$ means $E^-_n(p) \ge 1/\alpha$,
$\Pr_p(\exists n: U_n < p) \le \alpha$: $U$ is an upper confidence bound valid at every $n$
simultaneously, hence at the (random) stopping time; $L$ likewise from below; $[L, U]$ covers
$p$ with probability at least $1 - 2\alpha$ at the stopping time. The verdict is consistent
with it: PASS exactly when $U \le \Delta$ would be decided at $\Delta$, FAIL when $L \ge \Delta$.

**Why this one.** The concentration $c = 30$ was chosen by exact dynamic programming over the
look schedule (`benchmarks/check_power.py`, JSON in `benchmarks/results/check_power.json`,
tables in docs/check.md): it decides right with probability at least 0.9 at $p = 0.8\Delta$
and at $p = 1.25\Delta$ within a budget of 300 / 340 / 360 samples per $1/\Delta$ at
$\Delta$ = 0.2 / 0.02 / 0.002, where the previous check (a two-sided mixture with $a = 1$,
looking after every chunk) needed 440 / 520 / 520. At $\Delta = 0.002$, 200k samples and
$p = 0.9\Delta$ it passes with probability 0.31 where the previous check passed with 0.098.
The fixed-$n$ one-sided rule at the same error needs 160-200 / $\Delta$, but only at a sample
count fixed in advance, and it never stops early.

Howard, Ramdas, McAuliffe and Sekhon, "Time-uniform, nonparametric, nonasymptotic confidence
sequences" (Ann. Statist. 2021) give the one-sided beta-binomial mixture boundaries; Robbins
(1970) the mixture method.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from scipy import signal, special, stats

PASS = "PASS"
FAIL = "FAIL"
INCONCLUSIVE = "INCONCLUSIVE"

#: Samples per look unit: the verifier's random-number block, so every look ends on a block.
LOOK_UNIT = 1024
#: Ratio between consecutive looks (in blocks): looks at ceil(r^j) blocks, j = 0, 1, ...
LOOK_RATIO = 2**0.25
#: The prior's weight in expected violations at p = Delta (see the module docstring).
DEFAULT_CONCENTRATION = 30.0


def look_schedule(max_samples: int) -> tuple[int, ...]:
    r"""The sample counts at which the sequential check looks, up to `max_samples`.

    Fixed in samples: $1024 \lceil r^j \rceil$ for $r = 2^{1/4}$ (every look about 19 % after
    the previous), then `max_samples` itself. It depends on nothing else: not the device count,
    not the chunk size, not the machine.
    """
    if isinstance(max_samples, bool) or not isinstance(max_samples, (int, np.integer)):
        raise ValueError(f"max_samples: expected a positive integer, got {max_samples!r}")
    if max_samples < 1:
        raise ValueError(f"max_samples: expected a positive integer, got {max_samples!r}")
    looks: list[int] = []
    j = 0
    while True:
        n = LOOK_UNIT * math.ceil(LOOK_RATIO**j - 1e-9)
        if n >= max_samples:
            break
        if not looks or n > looks[-1]:
            looks.append(n)
        j += 1
    return (*looks, int(max_samples))


class Decision(NamedTuple):
    """The sequential test's state after n samples."""

    verdict: str  # PASS, FAIL or INCONCLUSIVE (not decided yet / budget spent)
    log_evidence: float  # log E at Delta for the side the data lean to; decides at >= threshold
    threshold: float  # log(1 / alpha)


@dataclasses.dataclass(frozen=True)
class SequentialTest:
    r"""The anytime-valid test of $p \le \Delta$ (see the module docstring for the guarantee).

    Arguments:
        delta: the bound $\Delta$ in (0, 1).
        confidence: $1 - \alpha$; a PASS or a FAIL is wrong with probability at most $\alpha$.
        concentration: the prior's weight $c$ (Beta($c$, $c(1-\Delta)/\Delta$)).
    """

    delta: float
    confidence: float = 0.95
    concentration: float = DEFAULT_CONCENTRATION

    def __post_init__(self):
        for name, lo, hi in (("delta", 0.0, 1.0), ("confidence", 0.0, 1.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo < v < hi:
                raise ValueError(f"{name}: expected a number in (0, 1), got {v!r}")
        c = self.concentration
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not 0 < c < math.inf:
            raise ValueError(f"concentration: expected a positive number, got {c!r}")

    @property
    def prior(self) -> tuple[float, float]:
        """Beta(a, b) of the mixture: mean `delta`, weight `concentration` / `delta` samples."""
        c, d = float(self.concentration), float(self.delta)
        return c, c * (1.0 - d) / d

    @property
    def threshold(self) -> float:
        """log(1 / alpha)."""
        return math.log(1.0 / (1.0 - self.confidence))

    def log_evidence(self, k, n, q: float | None = None, *, side: str):
        r"""$\log E^-_n(q)$ (`side="pass"`: evidence that $p < q$) or $\log E^+_n(q)$ ("fail").

        `k` may be an array (vectorised over the violation count); `q` defaults to `delta`.
        """
        q = float(self.delta if q is None else q)
        a, b = self.prior
        k = np.asarray(k, dtype=np.float64)
        base = (
            special.betaln(a + k, b + n - k)
            - special.betaln(a, b)
            - k * math.log(q)
            - (n - k) * math.log1p(-q)
        )
        if side == "pass":
            mass = _log_betainc(a + k, b + n - k, q) - _log_betainc(a, b, q)
        elif side == "fail":
            mass = _log_betaincc(a + k, b + n - k, q) - _log_betaincc(a, b, q)
        else:
            raise ValueError(f"side: expected 'pass' or 'fail', got {side!r}")
        return base + mass

    def decide(self, k: int, n: int) -> Decision:
        """PASS, FAIL or INCONCLUSIVE after `k` violations in `n` samples."""
        _check_counts(k, n)
        thr = self.threshold
        if n == 0:
            return Decision(INCONCLUSIVE, 0.0, thr)
        side = "pass" if k < n * self.delta else "fail"
        ev = float(self.log_evidence(k, n, side=side))
        if ev >= thr:
            return Decision(PASS if side == "pass" else FAIL, ev, thr)
        return Decision(INCONCLUSIVE, ev, thr)

    def interval(self, k: int, n: int) -> tuple[float, float]:
        """$(L_n, U_n)$: each a one-sided bound at `confidence`, valid at any stopping time."""
        _check_counts(k, n)
        if n == 0:
            return 0.0, 1.0
        thr, phat = self.threshold, k / n

        def bound(side: str) -> float:
            # The evidence against q grows as q moves away from k/n; bisect its crossing.
            inside, outside = phat, (1.0 if side == "pass" else 0.0)
            if float(self.log_evidence(k, n, _clip(outside), side=side)) < thr:
                return outside
            for _ in range(200):
                mid = 0.5 * (inside + outside)
                if float(self.log_evidence(k, n, _clip(mid), side=side)) >= thr:
                    outside = mid
                else:
                    inside = mid
                if abs(outside - inside) <= 1e-12 * max(inside, 1e-300) + 1e-300:
                    break
            return outside

        return bound("fail"), bound("pass")

    def boundaries(self, looks) -> tuple[np.ndarray, np.ndarray]:
        """Per look n_j: PASS iff S <= a_j, FAIL iff S >= b_j (a_j = -1 / b_j = n_j + 1: never).

        The evidence for a side grows monotonically as k moves away from n Delta, so each
        boundary is found by bisection over k.
        """
        thr = self.threshold
        a, b = [], []
        for n in looks:
            n = int(n)
            mid = math.ceil(n * self.delta)  # k < n delta leans to PASS, k >= n delta to FAIL
            # a_j: the largest k < mid whose PASS evidence reaches thr
            lo, hi = -1, mid  # ev(lo) >= thr (or lo = -1), ev(hi) < thr (or hi = mid)
            if mid > 0 and self.log_evidence(0, n, side="pass") >= thr:
                lo = 0
                while hi - lo > 1:
                    m = (lo + hi) // 2
                    lo, hi = (m, hi) if self.log_evidence(m, n, side="pass") >= thr else (lo, m)
            a.append(lo)
            lo, hi = mid - 1, n + 1  # ev(hi) >= thr (or hi = n + 1), ev(lo) < thr
            if self.log_evidence(n, n, side="fail") >= thr:
                hi = n
                while hi - lo > 1:
                    m = (lo + hi) // 2
                    lo, hi = (lo, m) if self.log_evidence(m, n, side="fail") >= thr else (m, hi)
            b.append(max(hi, mid))
        return np.array(a), np.array(b)


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (modified Lentz; Numerical
    Recipes 6.4), converging fast for x < (a + 1) / (a + b + 2)."""
    tiny, eps = 1e-300, 1e-15
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 100_000):
        m2 = 2 * m
        for num in (
            m * (b - m) * x / ((qam + m2) * (a + m2)),
            -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)),
        ):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < eps:
            return h
    raise ArithmeticError(f"incomplete beta continued fraction did not converge: {a}, {b}, {x}")


def _log_betainc_tail(a: float, b: float, x: float) -> float:
    """log I_x(a, b) in the far lower tail, where scipy's value underflows."""
    if x <= 0.0:
        return -math.inf
    front = a * math.log(x) + b * math.log1p(-x) - special.betaln(a, b) - math.log(a)
    return front + math.log(_betacf(a, b, x))


def _log_betainc(a, b, x: float):
    """log I_x(a, b), accurate also where I_x underflows (vectorised over a, b)."""
    scalar = np.ndim(a) == 0 and np.ndim(b) == 0
    a, b = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (a, b))
    a, b = np.broadcast_arrays(a, b)
    v = special.betainc(a, b, x)
    with np.errstate(divide="ignore"):
        out = np.log(v)
    for i in np.flatnonzero(v < 1e-250):
        out.flat[i] = _log_betainc_tail(float(a.flat[i]), float(b.flat[i]), x)
    return float(out[0]) if scalar else out


def _log_betaincc(a, b, x: float):
    """log (1 - I_x(a, b)) = log I_{1-x}(b, a), accurate in the far upper tail."""
    return _log_betainc(b, a, 1.0 - x)


def _clip(q: float) -> float:
    return min(max(q, 1e-300), 1.0 - 1e-16)


def _check_counts(k, n) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"samples: expected a non-negative integer, got {n!r}")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= n:
        raise ValueError(f"violations: expected an integer 0 <= k <= n = {n}, got {k!r}")


def sequential_decision(
    k: int,
    n: int,
    delta: float,
    confidence: float = 0.95,
    *,
    concentration: float = DEFAULT_CONCENTRATION,
) -> Decision:
    r"""PASS ($p \le \Delta$), FAIL ($p > \Delta$) or INCONCLUSIVE after k violations in n.

    Valid at every n at once (anytime-valid; `SequentialTest` states the theorem): checking
    after every look and stopping at the first decision keeps each error probability at most
    $1 - $ `confidence`.
    """
    return SequentialTest(delta, confidence, concentration).decide(k, n)


class OperatingCharacteristics(NamedTuple):
    """Exact probabilities of a sequential test with per-look boundaries (see `exact_oc`)."""

    p_pass: float
    p_fail: float
    mean_samples: float


def exact_oc(looks, a, b, p: float) -> OperatingCharacteristics:
    r"""P(PASS), P(FAIL) and E[samples] of a test that stops at look $j$ with PASS if
    $S_{n_j} \le a_j$ and FAIL if $S_{n_j} \ge b_j$, when the samples are Bernoulli($p$).

    Exact dynamic programming over the looks: the sub-density of $S$ on the paths still
    running is convolved with the Binomial($n_j - n_{j-1}$, $p$) increment (truncated at 12
    standard deviations, below 1e-30 of mass) and split at the boundaries.
    """
    if not 0 <= p <= 1:
        raise ValueError(f"p: expected a probability in [0, 1], got {p!r}")
    lo, f = 0, np.array([1.0])
    prev, p_pass, p_fail, mean, running = 0, 0.0, 0.0, 0.0, 1.0
    for n, aj, bj in zip(looks, a, b, strict=True):
        dn = n - prev
        mu, sd = dn * p, math.sqrt(dn * p * (1 - p)) + 1.0
        klo, khi = max(0, int(mu - 12 * sd)), min(dn, int(mu + 12 * sd) + 1)
        inc = stats.binom.pmf(np.arange(klo, khi + 1), dn, p)
        g = np.maximum(
            signal.oaconvolve(f, inc) if len(f) * len(inc) > 1e5 else np.convolve(f, inc), 0
        )
        ks = lo + klo + np.arange(len(g))
        passes, fails = ks <= aj, ks >= bj
        p_pass += float(g[passes].sum())
        p_fail += float(g[fails].sum())
        keep = ~(passes | fails)
        stopped = running - float(g[keep].sum())
        mean += stopped * n
        idx = np.nonzero(keep)[0]
        prev = n
        if len(idx) == 0:
            running = 0.0
            break
        f = g[idx[0] : idx[-1] + 1]
        lo = int(ks[idx[0]])
        running = float(f.sum())
    mean += running * prev
    return OperatingCharacteristics(p_pass, p_fail, mean)


def fixed_n_boundaries(n: int, delta: float, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    r"""The most powerful fixed-n rule with each error at most `alpha` (one look at n):
    PASS iff $P_\Delta(S \le k) \le \alpha$, FAIL iff $P_\Delta(S \ge k) \le \alpha$, i.e. the
    one-sided Clopper-Pearson bound at level $1 - \alpha$ below / above $\Delta$."""
    a = int(stats.binom.ppf(alpha, n, delta))
    while a >= 0 and stats.binom.cdf(a, n, delta) > alpha:
        a -= 1
    b = int(stats.binom.isf(alpha, n, delta))
    while stats.binom.sf(b - 1, n, delta) > alpha:
        b += 1
    return np.array([a]), np.array([b])
