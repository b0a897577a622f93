"""The block inversion `ndtri_block` (AS 241's far tail only in the blocks that need it), the
option `rng="threefry_fast"` (the default's threefry bits, that inversion), and the generator
of the sequential check (`check`, `run_checks`, a checks file's `rng`, `sdlcs check --rng`)."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import terminal_plan
from scipy import stats

import sdlcs_jax as sj
from sdlcs_jax import _cli
from sdlcs_jax._checks import ChecksFileError, read_checks, run_checks
from sdlcs_jax._normal import (
    NEAR_MIN,
    ndtri,
    ndtri_block,
    ndtri_fast,
    ndtri_near,
    normal,
    normal_fast,
    uniform_open,
)
from sdlcs_jax._rollout import _draw, make_spec
from sdlcs_jax._verify import sample_key

PLAN = terminal_plan(0.3)


def _rel(got, p):
    ref = stats.norm.ppf(p)
    return np.max(np.abs(np.asarray(got) - ref) / np.maximum(np.abs(ref), 1e-300))


def test_near_inversion_to_float64_accuracy_where_it_applies():
    """`ndtri_near` over [NEAR_MIN, 1 - NEAR_MIN] (its edges and the branch edges included)
    against scipy, monotone. Catches: a wrong coefficient, the tail's sign or argument."""
    lo = np.exp(np.linspace(np.log(NEAR_MIN), np.log(0.075), 20001))
    p = np.concatenate([lo, np.linspace(0.075, 0.925, 20001), 1 - lo[::-1], [0.5]])
    got = np.asarray(jax.jit(ndtri_near)(jnp.asarray(p)))
    assert _rel(got, p) < 5e-15
    assert np.all(np.diff(got[:-1]) >= 0)


@pytest.mark.parametrize("far", [2.0**-53, 1e-300, 1 - 2.0**-53, 1e-12])
def test_block_inversion_exact_in_a_block_with_a_far_tail_value(far):
    """One value past the near branch (s > 5) in a block of 40,000 ordinary ones: every value of
    the block to float64 accuracy. Catches: the block's test inverted or an `all` for `any`
    (the near branch alone is off by 5e-13 at 2^-53 and 1e-6 at 1e-300), the far bound
    NEAR_MIN dropped to 0."""
    bits = jax.random.bits(jax.random.key(3), (40_000,), jnp.uint64)
    p = np.array(uniform_open(bits))
    p[17] = far
    got = np.asarray(jax.jit(ndtri_block)(jnp.asarray(p)))
    assert _rel(got, p) < 5e-15
    assert abs(got[17] - stats.norm.ppf(far)) <= 5e-15 * abs(stats.norm.ppf(far))


def test_block_inversion_a_few_ulp_from_the_default_on_the_verifiers_uniforms():
    """10^6 of the verifier's uniforms (no far value among them: P = 5.6e-5 for the lot) and
    the branch edges: within a few ulp of `ndtri` and `ndtri_fast`."""
    bits = jax.random.bits(jax.random.key(5), (1_000_000,), jnp.uint64)
    edges = [0.075, 0.925, 0.5, NEAR_MIN, 1 - NEAR_MIN, np.exp(-20.0)]
    u = jnp.concatenate([uniform_open(bits), jnp.asarray(edges)])
    got = np.asarray(jax.jit(ndtri_block)(u))
    for ref in (jax.jit(ndtri)(u), jax.jit(ndtri_fast)(u)):
        ref = np.asarray(ref)
        assert np.max(np.abs(got - ref) / np.maximum(np.abs(ref), 1e-300)) < 4e-15


def test_threefry_fast_normals_are_the_defaults_to_a_few_ulp():
    """The same threefry bits per block as the default: `_draw` of every block within 4e-15 of
    the default's, relative or absolute (any other key would differ entirely). Catches:
    another key derivation (the plan's key without the block, the block's high word lost)."""
    key = sample_key(PLAN, 0)
    specs = {
        r: make_spec(PLAN.system, PLAN.task, "all", rng=r) for r in ("threefry", "threefry_fast")
    }
    for b in (0, 7, 2**32 + 7):
        draws = {
            r: np.concatenate(
                [
                    np.asarray(a).reshape(-1)
                    for a in jax.jit(lambda k, s=s, b=b: _draw(s, k, b))(key)
                ]
            )
            for r, s in specs.items()
        }
        # near 0 absolute: compiled in the rollout, XLA may round u's offset differently
        np.testing.assert_allclose(draws["threefry_fast"], draws["threefry"], 4e-15, 4e-15)
    z = np.asarray(normal_fast(jax.random.key(9), (200_000,)))
    np.testing.assert_allclose(z, np.asarray(normal(jax.random.key(9), (200_000,))), 4e-15, 4e-15)


@pytest.fixture(scope="module")
def fast_run():
    return sj.verify(PLAN, 40_000, seed=21, chunk_size=4096, rng="threefry_fast")


def test_threefry_fast_counts_any_chunk_size_and_the_defaults(fast_run):
    """The counts do not depend on the chunk size, and (the same uniforms, normals to a few
    ulp) equal the default's at this seed; the report says which generator."""
    small = sj.verify(PLAN, 40_000, seed=21, chunk_size=1024, rng="threefry_fast")
    assert small.violations == fast_run.violations
    np.testing.assert_array_equal(small.per_constraint_step, fast_run.per_constraint_step)
    default = sj.verify(PLAN, 40_000, seed=21, chunk_size=4096)
    assert default.violations == fast_run.violations
    np.testing.assert_array_equal(default.per_constraint_step, fast_run.per_constraint_step)
    assert fast_run.to_dict()["rng"] == "threefry_fast" and "rng" not in default.to_dict()


_DEVICE_SCRIPT = """
import json, sys
sys.path.insert(0, {tests!r})
import sdlcs_jax as sj
sj.use_host_devices(2)
import jax
import helpers as tv
r = sj.verify(tv.terminal_plan(0.3), 40_000, seed=21, chunk_size=4096, rng="threefry_fast")
c = sj.check(tv.terminal_plan(0.03), 0.035, max_samples=60_000, seed=5, rng="splitmix64")
print(json.dumps({{"devices": len(jax.devices()), "violations": r.violations,
                   "per_step": r.per_step.tolist(), "check": [c.samples, c.violations]}}))
"""


def test_same_numbers_on_two_devices(fast_run, near_splitmix):
    """threefry_fast's counts and a splitmix64 check's samples and counts on two devices."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    script = _DEVICE_SCRIPT.format(tests=os.path.dirname(__file__))
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["devices"] == 2 and len(jax.devices()) != 2
    assert got["violations"] == fast_run.violations
    assert got["per_step"] == fast_run.per_step.tolist()
    assert got["check"] == [near_splitmix.samples, near_splitmix.violations]


# --- the sequential check's generator ---------------------------------------------------------


@pytest.fixture(scope="module")
def near_splitmix():
    """p = 0.03 against 0.035: several looks before a decision."""
    return sj.check(terminal_plan(0.03), 0.035, max_samples=60_000, seed=5, rng="splitmix64")


def test_check_draws_from_its_generator(near_splitmix):
    """A check's samples are the first of `verify`'s with the same seed and rng. Catches: the
    rng not reaching the check's runner (threefry counts at this seed differ)."""
    r = near_splitmix
    want = sj.verify(terminal_plan(0.03), r.samples, seed=5, rng="splitmix64")
    assert r.violations == want.violations and r.rng == "splitmix64"
    other = sj.verify(terminal_plan(0.03), r.samples, seed=5)
    assert other.violations != r.violations
    assert r.to_dict()["rng"] == "splitmix64"
    plain = sj.check(terminal_plan(0.005), 0.05, max_samples=5000, seed=5)
    assert "rng" not in plain.to_dict()  # a threefry result's JSON as it always was


def _checks_file(tmp_path, rngs):
    d = tmp_path / "plans"
    d.mkdir(exist_ok=True)
    sj.save_plan(terminal_plan(0.03), d / "near.json")
    body = "".join(
        '[[check]]\nplan = "plans/near.json"\ndelta = 0.035\nmax_samples = 60000\nseed = 5\n'
        + ("" if r is None else f'rng = "{r}"\n')
        + 'expect = "PASS"\n\n'
        for r in rngs
    )
    f = tmp_path / "checks.toml"
    f.write_text(body)
    return f


def test_checks_file_rng_field_and_cli_flag(tmp_path, capsys, near_splitmix):
    """`--rng` sets the generator of the entries without an rng field; an entry's field wins;
    the JSON records a non-default generator and a line says so. Catches: the flag or the
    field ignored, the field overriding the wrong way."""
    f = _checks_file(tmp_path, [None, "threefry"])
    specs = read_checks(f)
    assert [s.rng for s in specs] == [None, "threefry"]
    out = tmp_path / "c.json"
    code = _cli.main(["check", str(f), "--rng", "splitmix64", "--json", str(out), "--quiet"])
    assert code in (_cli.EXIT_OK, _cli.EXIT_FAIL, _cli.EXIT_UNDECIDED)
    first, second = json.loads(out.read_text())["results"]
    assert first["rng"] == "splitmix64" and "rng" not in second
    assert (first["samples"], first["violations"]) == (
        near_splitmix.samples,
        near_splitmix.violations,
    )
    plans = [sj.load_plan(s.plan) for s in specs]
    threefry = run_checks(specs[1:], plans[1:], progress=False)[0].result
    assert (second["samples"], second["violations"]) == (threefry.samples, threefry.violations)
    text = capsys.readouterr().out
    assert "Random numbers: splitmix64, threefry (docs/generators.md)" in text
    assert _cli.main(["check", str(f), "--rng", "philox"]) == _cli.EXIT_USAGE
    assert "argument --rng: invalid choice: 'philox'" in capsys.readouterr().err


def test_checks_file_rng_names_the_field(tmp_path):
    f = _checks_file(tmp_path, ["philox"])
    with pytest.raises(ChecksFileError, match=r"check\[0\]\.rng: expected one of"):
        read_checks(f)
    with pytest.raises(ValueError, match="rng: expected one of"):
        sj.check(PLAN, 0.3, max_samples=100, rng="philox")
