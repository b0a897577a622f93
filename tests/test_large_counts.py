"""Sample counts past 2^31 (int64 block indices, totals and counts), checked on block ranges far
out without running the samples before them; and the CLI's crash status."""

import jax
import numpy as np
import pytest
from helpers import terminal_plan

from sdlcs_jax import _cli
from sdlcs_jax._cluster import count_blocks
from sdlcs_jax._normal import normal
from sdlcs_jax._plan_io import save_plan
from sdlcs_jax._rollout import BLOCK, _draw, block_key, make_spec, plan_arrays, record_block
from sdlcs_jax._verify import sample_key

PLAN = terminal_plan(0.3)  # violations frequent enough that every block has some
SPEC = make_spec(PLAN.system, PLAN.task, "all", count=False)  # one spec: one compile


def _key_data(k):
    return np.asarray(jax.random.key_data(k))


@pytest.mark.parametrize("b", [0, 5, 2**31 + 3, 2**32 - 1])
def test_block_key_below_2_32_is_todays_fold_in(b):
    """Catches: any change of the key of a block below 2^32 (every stored number would move)."""
    key = sample_key(PLAN, 0)
    assert np.array_equal(_key_data(block_key(key, b)), _key_data(jax.random.fold_in(key, b)))


def test_block_key_past_2_32_folds_in_the_high_word():
    """Catches: the high word dropped (block 2^32 + 5 drawing block 5's numbers, as a uint32
    cast would), or an int32 block index."""
    key = sample_key(PLAN, 0)
    b = 2**32 + 5
    want = jax.random.fold_in(jax.random.fold_in(key, 5), 1)
    assert np.array_equal(_key_data(block_key(key, b)), _key_data(want))
    spec = SPEC
    far, near = _draw(spec, key, b)[0], _draw(spec, key, 5)[0]
    assert not np.array_equal(np.asarray(far), np.asarray(near))
    ref = normal(want, (spec.normals_per_sample, BLOCK))[: far.shape[0]]
    assert np.array_equal(np.asarray(far), np.asarray(ref))


def _direct(first: int, end: int, samples: int) -> tuple[int, int]:
    """(valid, violations) of blocks first..end-1, one recorded block at a time."""
    spec = SPEC
    key, dyn = sample_key(PLAN, 0), plan_arrays(PLAN.task, PLAN.u, PLAN.z)
    valid = violations = 0
    for b in range(first, end):
        _, (*_, joint) = record_block(spec, key, b, dyn)
        lanes = max(0, min(BLOCK, samples - b * BLOCK))
        valid += lanes
        violations += int(np.asarray(joint)[:lanes].sum())
    return valid, violations


@pytest.mark.parametrize(
    "first, end, samples",
    [
        (2**21 + 7, 2**21 + 10, 3_000_000_000),  # samples 2^31 + 7168 .. (int32 overflowed)
        (2_929_686, 2_929_690, 3_000_000_000),  # the last blocks of 3e9: the last one half full
        (2**32 - 2, 2**32 + 1, 2**45),  # across block 2^32: low and high words
    ],
)
def test_block_range_past_2_31_equals_direct_computation(first, end, samples):
    """The chunk runner's counts of a far block range against the blocks recorded one by one.
    Catches: int32 block ids, first block or sample count (overflow at 2^31, as `sdlcs verify
    --samples 3000000000` did), the last partial block counted whole, the high word dropped in
    the chunk runner's keys."""
    counts, _, _ = count_blocks(PLAN, 0, first, end, samples, chunk_size=2 * BLOCK)
    valid, violations = _direct(first, end, samples)
    assert (int(counts.valid), int(counts.violations)) == (valid, violations)
    assert valid == min(samples, end * BLOCK) - first * BLOCK
    assert 0 < violations < valid


def test_crash_exits_4_with_one_line_and_traceback_only_verbose(tmp_path, capsys, monkeypatch):
    """Catches: a crash escaping main (Python's status 1, FAIL's), a crash mapped to 0/1/2/3,
    the traceback printed without --verbose, or not printed with it."""
    import sdlcs_jax._verify as verify_module

    def boom(*args, **kwargs):
        raise OverflowError("Python integer 3000000000 out of bounds for int32")

    monkeypatch.setattr(verify_module, "verify", boom)
    f = tmp_path / "p.json"
    save_plan(PLAN, f)
    assert _cli.EXIT_CRASH not in (0, 1, 2, 3)
    assert _cli.main(["verify", str(f), "--quiet"]) == _cli.EXIT_CRASH == 4
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "internal error: OverflowError: Python integer 3000000000" in err
    assert _cli.main(["verify", str(f), "--quiet", "--verbose"]) == 4
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "in boom" in err
    assert main_help_mentions_4(capsys)


def main_help_mentions_4(capsys) -> bool:
    assert _cli.main(["--help"]) == 0
    return "4 an internal error" in capsys.readouterr().out
