"""The SplitMix64 option (`rng="splitmix64"`): the hash against a plain-Python reference and a
published known-answer vector, the vectorised logarithm and the fast inversion, the
blocks' counter ranges, the distribution of the verifier's samples against closed forms, and
determinism across chunk sizes, device counts and the cluster's split; the default untouched."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import N, analytic_moments, terminal_plan
from scipy import stats

from sdlcs_jax import _cli, trajectories, verify
from sdlcs_jax._normal import (
    ndtri,
    ndtri_fast,
    splitmix64_bits,
    splitmix64_normal,
    splitmix64_seed,
    uniform_open,
    vector_log,
)
from sdlcs_jax._plan_io import save_plan
from sdlcs_jax._rollout import BLOCK, _draw, make_spec
from sdlcs_jax._verify import sample_key

MASK = 2**64 - 1


def splitmix64_reference(seed: int, first: int, n: int) -> list[int]:
    """Vigna's splitmix64.c (the sequential generator), in plain Python integers: outputs
    first .. first + n - 1 of the generator whose state starts at `seed`."""
    x, out = (seed + first * 0x9E3779B97F4A7C15) & MASK, []
    for _ in range(n):
        x = (x + 0x9E3779B97F4A7C15) & MASK
        z = x
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        out.append(z ^ (z >> 31))
    return out


def test_splitmix64_known_answers():
    """Catches: a wrong multiplier or shift, output i taken at state seed + i*gamma (off by
    one), column-major order, a range start lost past 2^32 (a uint32 counter)."""
    # Rosetta Code, "Pseudo-random numbers/Splitmix64": seed 1234567
    published = [6457827717110365317, 3203168211198807973, 9817491932198370423,
                 4593380528125082431, 16408922859458223821]  # fmt: skip
    assert splitmix64_reference(1234567, 0, 5) == published
    got = np.asarray(splitmix64_bits(jnp.uint64(1234567), 0, (5,))).tolist()
    assert got == published
    seed, first = 0xDEADBEEF12345678, 2**40 + 7
    got = np.asarray(splitmix64_bits(jnp.uint64(seed), jnp.uint64(first), (3, 4)))
    assert got.ravel().tolist() == splitmix64_reference(seed, first, 12)


def test_vector_log_within_one_ulp_of_libm():
    """Over the inversion's whole tail range [2^-53, 1/2]. Catches: a wrong coefficient, the
    exponent not adjusted for m > sqrt(2), ln 2's low part dropped (errors of 1e-10)."""
    rng = np.random.default_rng(0)
    x = np.concatenate([
        np.exp(rng.uniform(np.log(2.0**-53), np.log(0.5), 400_000)),
        rng.uniform(0.25, 0.5, 100_000),
        [2.0**-53, 0.5, 0.25, np.sqrt(0.5), np.nextafter(np.sqrt(0.5), 1), 1e-10, 0.075],
    ])  # fmt: skip
    got = np.asarray(jax.jit(vector_log)(jnp.asarray(x)))
    ulp = np.abs(got - np.log(x)) / np.spacing(np.abs(np.log(x)))
    assert ulp.max() <= 1.0


def test_fast_inversion_matches_scipy_and_default_inversion():
    """`ndtri_fast` (one division, `vector_log`) to float64 accuracy, monotone, and within a
    few ulp of the default `ndtri` over 10^6 of the verifier's uniforms and the branch edges.
    Catches: a tail's sign or a branch's denominator mis-selected, the far tail's argument
    s - 5 replaced by s - 1.6."""
    p = np.concatenate(
        [np.linspace(1e-9, 1 - 1e-9, 20001), [2.0**-53, 1e-300, 1e-30, 1e-12, 0.5, 1 - 2.0**-53]]
    )
    got = np.asarray(jax.jit(ndtri_fast)(jnp.asarray(p)))
    ref = stats.norm.ppf(p)
    assert (np.abs(got - ref) / np.maximum(np.abs(ref), 1e-300)).max() < 5e-15
    assert np.all(np.diff(got[:20001]) > 0)
    bits = jax.random.bits(jax.random.key(5), (1_000_000,), jnp.uint64)
    edges = [2.0**-53, 1 - 2.0**-53, 0.075, 0.925, 0.5, np.exp(-25.0), 1 - np.exp(-25.0)]
    u = jnp.concatenate([uniform_open(bits), jnp.asarray(edges)])
    a, b = np.asarray(jax.jit(ndtri_fast)(u)), np.asarray(jax.jit(ndtri)(u))
    assert np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)) < 4e-15


def test_splitmix64_normals_are_standard_normal():
    """Moments, KS and tail frequencies at a fixed seed, 4-sigma bounds. Catches: uniforms
    from the low bits' half, a biased or scaled inversion."""
    z = np.asarray(splitmix64_normal(jnp.uint64(12345), 0, (400_000,)))
    assert z.dtype == np.float64
    assert abs(z.mean()) < 4 / np.sqrt(z.size)
    assert abs(z.var() - 1) < 4 * np.sqrt(2 / z.size)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    for t in (2.0, 3.0, 4.0):
        p = 2 * stats.norm.sf(t)
        assert abs(np.mean(np.abs(z) > t) - p) < 4 * np.sqrt(p / z.size) + 1e-6
    # no correlation between neighbours in the counter (lag 1 and the block's row stride)
    for lag in (1, BLOCK):
        r = np.corrcoef(z[:-lag], z[lag:])[0, 1]
        assert abs(r) < 4 / np.sqrt(z.size)


PLAN = terminal_plan(0.3)
SPEC = make_spec(PLAN.system, PLAN.task, "all", count=False, rng="splitmix64")
DRAW = jax.jit(lambda key, b: _draw(SPEC, key, b))  # b traced: an int64 block id


@pytest.mark.parametrize("b", [0, 3, 2**32 + 5, 2**40 + 1])
def test_blocks_tile_one_splitmix64_sequence(b):
    """Block b's normals are SplitMix64 outputs b R 1024 .. (b + 1) R 1024 - 1 of the plan's
    seed: the blocks' counter ranges are disjoint and adjacent, an int64 block id past 2^32
    keeps its high word. Catches: a range of another stride (overlapping blocks), a block id
    cast to 32 bits (block 2^32 + 5 = block 5)."""
    key = sample_key(PLAN, 0)
    R = SPEC.normals_per_sample
    theta, e0, w, v = DRAW(key, jnp.int64(b))
    got = np.concatenate([np.asarray(a).reshape(-1, BLOCK) for a in (theta, e0)] + [
        np.concatenate([np.asarray(w), np.asarray(v)], axis=1).reshape(-1, BLOCK)
    ])  # fmt: skip
    seed = int(np.asarray(splitmix64_seed(key)))
    first = (b * R * BLOCK) & MASK
    bits = np.array(splitmix64_reference(seed, first, R * BLOCK), dtype=np.uint64)
    want = np.asarray(jax.jit(ndtri_fast)(uniform_open(jnp.asarray(bits)))).reshape(R, BLOCK)
    # the same bits; the normals to a few ulp (XLA fuses the inversion differently in and out
    # of the rollout); another counter range would differ entirely
    np.testing.assert_allclose(got, want, rtol=4e-15, atol=1e-15)


def test_distinct_blocks_and_plans_draw_different_numbers():
    key = sample_key(PLAN, 0)
    draws = [np.asarray(DRAW(key, jnp.int64(b))[3]) for b in (0, 1, 2**32, 2**32 + 1)]
    for i in range(len(draws)):
        for j in range(i):
            assert not np.any(draws[i] == draws[j])  # no shared value at all
    other = np.asarray(DRAW(sample_key(PLAN, 1), jnp.int64(0))[3])
    assert not np.any(other == draws[0])


def test_verifier_probability_and_moments_match_closed_form():
    """The verifier's samples from SplitMix64 against the exact Gaussian answers: P = 0.1 for
    terminal_plan(0.1) and the analytic state moments. Catches: normals that are not N(0, 1)
    or not independent across the parameters, x0, w and v rows of a sample."""
    report = verify(terminal_plan(0.1), 200_000, seed=3, chunk_size=4096, rng="splitmix64")
    assert abs(report.probability - 0.1) < 4 * np.sqrt(0.1 * 0.9 / report.samples)
    assert report.rng == "splitmix64"
    traj = trajectories(terminal_plan(0.1), 20_000, seed=5, rng="splitmix64")["x"]
    means, covs = analytic_moments()
    S = traj.shape[0]
    for k in (1, N // 2, N):
        assert np.all(np.abs(traj[:, k].mean(0) - means[k]) < 4.5 * np.sqrt(np.diag(covs[k]) / S))
        var = np.outer(np.diag(covs[k]), np.diag(covs[k])) + covs[k] ** 2
        assert np.all(np.abs(np.cov(traj[:, k].T) - covs[k]) < 4.5 * np.sqrt(var / S) + 1e-15)


@pytest.fixture(scope="module")
def here():
    """This process's run of the device script's verification (1 device here)."""
    return verify(PLAN, 40_000, seed=21, chunk_size=4096, rng="splitmix64")


def test_same_numbers_any_chunk_size_and_other_than_threefry(here):
    small = verify(PLAN, 40_000, seed=21, chunk_size=1024, rng="splitmix64")
    assert small.violations == here.violations
    np.testing.assert_array_equal(small.per_constraint_step, here.per_constraint_step)
    other = verify(PLAN, 40_000, seed=21, chunk_size=4096)
    assert other.violations != here.violations  # another generator: other samples
    assert abs(other.probability - here.probability) < 5 * np.sqrt(0.3 * 0.7 / 40_000)
    flags = trajectories(PLAN, 3000, seed=21, rng="splitmix64")["violated"]
    first = verify(PLAN, 3000, seed=21, chunk_size=4096, rng="splitmix64")
    assert first.violations == int(flags.sum())


_DEVICE_SCRIPT = """
import json, sys
import jax
sys.path.insert(0, {tests!r})
import helpers as tv
from sdlcs_jax import verify
r = verify(tv.terminal_plan(0.3), 40_000, seed=21, chunk_size=4096, rng="splitmix64")
print(json.dumps({{"devices": len(jax.devices()), "violations": r.violations,
                   "per_step": r.per_step.tolist()}}))
"""


def test_same_numbers_on_two_devices(here):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    env["JAX_PLATFORMS"] = "cpu"
    script = _DEVICE_SCRIPT.format(tests=os.path.dirname(__file__))
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["devices"] == 2 and len(jax.devices()) != 2
    assert got["violations"] == here.violations
    assert got["per_step"] == here.per_step.tolist()


def test_counter_range_past_2_64_refused():
    """Samples whose counters would pass 2^64 (and wrap onto the first blocks') are refused
    before any work; threefry has no such limit."""
    R = SPEC.normals_per_sample
    limit = 2**64 // (BLOCK * R) * BLOCK
    with pytest.raises(ValueError, match=f"samples: rng='splitmix64' counts at most {limit}"):
        verify(PLAN, limit + 1, rng="splitmix64")
    with pytest.raises(ValueError, match="rng: expected one of"):
        verify(PLAN, 10, rng="philox")


def test_cli_rng_recorded_only_when_not_default(tmp_path, capsys):
    path = tmp_path / "p.json"
    save_plan(PLAN, path)
    docs = {}
    for rng in ("threefry", "splitmix64"):
        out = tmp_path / f"{rng}.json"
        _cli.main(["verify", str(path), "--samples", "5000", "--rng", rng, "--json", str(out),
                   "--quiet"])  # fmt: skip
        docs[rng] = json.loads(out.read_text())
    text = capsys.readouterr().out
    assert text.count("Random numbers: splitmix64") == 1
    plain, sm = (json.dumps(docs[r]) for r in ("threefry", "splitmix64"))
    assert '"rng"' not in plain and '"rng": "splitmix64"' in sm
    want = verify(PLAN, 5000, rng="splitmix64").violations
    assert f'"violations": {want},' in sm
    assert _cli.main(["verify", str(path), "--rng", "philox"]) == 2
    assert "argument --rng: invalid choice: 'philox'" in capsys.readouterr().err
