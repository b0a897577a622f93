"""Plan files: exact round trips, strict validation with precise messages, fuzzing."""

import copy
import dataclasses
import json
import math
import re
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import MALFORMED_FILES, input_plan, mutate
from helpers import PLAN_BASE as BASE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sdlcs_jax as sj
from sdlcs_jax import AffineModel, plan_from_inputs, systems
from sdlcs_jax._plan_io import (
    load_plan,
    parse_json,
    plan_from_dict,
    plan_to_dict,
    save_plan,
)
from sdlcs_jax._task import MAX_HORIZON

_plan, _mutate = input_plan, mutate


def _custom_plan():
    def model(p):
        return sj.lcs(
            A=[[1.0, 0.1], [0.0, 1.0]],
            B=[[0.0], [0.1]],
            C=[[0.0], [0.1]],
            D=[[1.0, 0.0]],
            E=[[0.0]],
            F=[[p["inv_k"]]],
            h=[p["gap"]],
        )

    system = sj.SDLCS(model, {"inv_k": 0.1, "gap": 0.2}, {"inv_k": 1e-3}, W=np.diag([1e-6, 0]))
    task = sj.Task(
        horizon=5,
        dt=0.1,
        x0=[0.0, 1.0],
        Q=np.eye(2),
        R=[[0.1]],
        u_min=[-1.0],
        u_max=None,
        constraints=[sj.upper(0, 0.5, 2, 0.05, "all", "pos")],
        epsilon=0.01,
        big_m=10.0,
        lambda_u=[5.0],
        delta=0.1,
    )
    return plan_from_inputs(system, task, np.full((5, 1), 0.3))


def _assert_same(a, b, where="plan"):
    """Every field of `a` equals `b`'s, walked from the dataclass fields (eqx.Module included),
    so that a field added to Plan, SDLCS, LCS, Task or StateConstraint is compared too: arrays
    exactly with their dtype, scalars exactly with their type. Models: the same benchmark
    function, or the same matrices at the nominal and at shifted parameters (a user's model
    reloads as the exact `AffineModel`)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), (where, type(a), type(b))
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, (np.ndarray, jax.Array)):
        assert isinstance(b, (np.ndarray, jax.Array)), where
        assert np.asarray(a).dtype == np.asarray(b).dtype, where
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (where, a, b)
        for key in a:
            _assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), (where, a, b)
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif callable(a):
        assert where.endswith(".model"), where
        if a is not b:  # a user's model, reloaded as its AffineModel
            assert isinstance(b, AffineModel), where
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert type(a) is type(b) and a == b, (where, a, b)
    if where == "plan":
        s, t = a.system, b.system
        if s.model is not t.model:
            shifted = {p: s.params[p] + 3 * std for p, std in s.param_std.items()}
            for params in (None, shifted):
                got, want = t.matrices(params).as_dict(), s.matrices(params).as_dict()
                for key in want:
                    np.testing.assert_allclose(got[key], want[key], rtol=1e-13, atol=1e-16)


def _block_wall(p):
    """A user's model: a block against a soft wall of uncertain stiffness and position."""
    z = jnp.zeros_like(p["m"])
    A, B, C, g = sj.euler(
        jnp.array([[z, z + 1], [z, z]]),
        jnp.array([[z], [1 / p["m"]]]),
        jnp.array([[z], [-1 / p["m"]]]),
        0.05,
    )
    return sj.lcs(
        A,
        B,
        C,
        jnp.array([[z - 1, z]]),
        jnp.zeros((1, 1)),
        jnp.array([[p["inv_k"]]]),
        jnp.array([p["d"]]),
        g,
    )


@pytest.fixture(scope="module")
def planned():
    """Two real MIQPCC plans (SCIP) with every field set: non-zero Sigma0, Sigma_x and psi,
    sigma_y = "parametric", contact = "lcp", the planner's settings; the benchmark cartpole
    (finite input bounds) and a user's system (one-sided input bound, V != 0, two uncertain
    parameters, a constraint on given steps, Q != 0)."""
    from sdlcs_jax.planners import plan_miqpcc

    system, task = systems.get("cartpole_softwalls", 0.5, u_bound=6.0, sigma_y="parametric")
    cartpole = plan_miqpcc(
        system, task.replace(Sigma0=1e-8 * np.eye(4)), contact="lcp", time_limit=60
    )
    wall = sj.SDLCS(
        _block_wall,
        {"m": 1.0, "inv_k": 1 / 20.0, "d": 0.1},
        {"inv_k": 1e-4, "d": 1e-4},
        W=np.diag([5e-4**2, 1e-3**2]),
        V=[[1e-8]],
        name="block_wall",
        state_names=("position", "velocity"),
        input_names=("push",),
        contact_names=("wall",),
    )
    r = 0.1 / 40
    task = sj.Task(
        horizon=20,
        dt=0.05,
        x0=[0.0, 0.5],
        Sigma0=np.diag([1e-8, 2e-8]),
        Q=0.1 * np.eye(2),
        R=[[0.1]],
        u_min=[-1.0],
        u_max=None,
        constraints=(
            sj.upper(0, 0.14, 2, r, "running", "max_compression"),
            *sj.two_sided(0, 0.07, 0.11, 2, r, "terminal", "position_N"),
            *sj.two_sided(1, -0.05, 0.05, 2, r, "terminal", "velocity_N"),
            sj.StateConstraint((1.0, 0.5), 0.3, r, (3, 5), "mixed"),
        ),
        epsilon=0.005,
        big_m=100.0,
        lambda_u=[5.0],
        delta=0.1,
        sigma_y="parametric",
    )
    return {"cartpole": cartpole, "user": plan_miqpcc(wall, task, contact="lcp", time_limit=60)}


def _zero_leaves(value, where="plan") -> set[str]:
    """The array fields that are all zero (a round trip of zeros proves little)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return set().union(
            *(
                _zero_leaves(getattr(value, f.name), f"{where}.{f.name}")
                for f in dataclasses.fields(value)
            )
        )
    if isinstance(value, (np.ndarray, jax.Array)) and not np.any(np.asarray(value)):
        return {where}
    return set()


# The fields the planner's plans leave at zero, and why (every other array field is non-zero).
# Both are open-loop plans: their feedback gains plan.K are zero.
ZERO_FIELDS = {
    # the cartpole: no complementarity noise, no input in y, Q = 0 (MODELS.md), no drift
    "cartpole": {
        "plan.system.V",
        "plan.system.nominal.E",
        "plan.system.nominal.g",
        "plan.task.Q",
        "plan.K",
    },
    "user": {"plan.system.nominal.E", "plan.system.nominal.g", "plan.K"},
}


@pytest.mark.parametrize("name", ["cartpole", "user"])
def test_planner_plan_round_trips_every_field(planned, tmp_path, name):
    """A real planner plan through the file: every field of every dataclass compared.

    Catches (the reader mutated): sigma_y reset to "paper", a settings entry dropped,
    solve_time not read back, dt rounded, the state names reversed.
    """
    plan = planned[name]
    assert _zero_leaves(plan) == ZERO_FIELDS[name]
    assert plan.status == "optimal" and plan.task.sigma_y == "parametric"
    assert plan.settings["contact"] == "lcp" and len(plan.settings) > 10
    assert np.asarray(plan.z).any() and not np.asarray(plan.z).all()
    _assert_round_trip(plan, tmp_path)


def _assert_round_trip(plan, tmp_path):
    """Saved and loaded, the plan is the same in every field, and the reloaded plan's file is
    byte-identical."""
    path = tmp_path / "p.json"
    save_plan(plan, path)
    back = load_plan(path)
    _assert_same(plan, back)
    save_plan(back, tmp_path / "q.json")
    assert (tmp_path / "q.json").read_text() == path.read_text()


@pytest.mark.parametrize("make", [_plan, _custom_plan, lambda: _plan("dual_manipulators")])
def test_round_trip_is_exact(tmp_path, make):
    _assert_round_trip(make(), tmp_path)


def test_custom_system_reloads_as_exact_affine_model(tmp_path):
    plan = _custom_plan()
    save_plan(plan, tmp_path / "c.json")
    back = load_plan(tmp_path / "c.json")
    shifted = {"inv_k": 0.1 + 5e-3}
    a = plan.system.matrices(shifted).as_dict()
    b = back.system.matrices(shifted).as_dict()
    for key in a:
        np.testing.assert_allclose(b[key], a[key], rtol=1e-14, atol=1e-16)
    assert json.loads((tmp_path / "c.json").read_text())["system"]["kind"] == "affine"


def test_benchmark_kind(tmp_path):
    save_plan(_plan(), tmp_path / "b.json")
    data = json.loads((tmp_path / "b.json").read_text())
    assert data["format"] == "sdlcs-plan/1" and data["system"]["kind"] == "benchmark"
    assert data["task"]["u_min"] == [None]  # unbounded input, as JSON null


@pytest.mark.parametrize("text, message", MALFORMED_FILES)
def test_malformed_file_names_file_and_field(tmp_path, text, message):
    f = tmp_path / "x.json"
    f.write_text(text)
    with pytest.raises(sj.PlanFileError, match=rf"^{re.escape(str(f))}: {message}"):
        load_plan(f)


def test_nan_in_settings_named():
    data = _mutate(BASE, ("plan", "settings", "beta"), "@")
    text = json.dumps(data).replace('"beta": "@"', '"beta": [1, NaN]')
    with pytest.raises(sj.PlanFileError, match=r"f: plan\.settings\.beta\[1\]: expected a finite"):
        plan_from_dict(parse_json(text, "f"), "f")


def test_duplicate_keys_and_garbage_rejected(tmp_path):
    f = tmp_path / "d.json"
    f.write_text('{"format": "sdlcs-plan/1", "format": "x"}')
    with pytest.raises(sj.PlanFileError, match="duplicate key"):
        load_plan(f)
    f.write_text("\x80\x81 not json")
    with pytest.raises(sj.PlanFileError, match=f"{f}: "):
        load_plan(f)
    with pytest.raises(sj.PlanFileError, match="cannot read"):
        load_plan(tmp_path / "missing.json")


def test_stored_plans_load():
    # the stricter checks (x[0] = x0 to the solver's tolerance, every Sigma_x[k] PSD) accept
    # every plan the planners wrote
    files = sorted((Path(__file__).parents[1] / "verify" / "plans").glob("*.json"))
    assert len(files) >= 30
    for f in files:
        plan = load_plan(f)
        np.testing.assert_allclose(plan.x[0], plan.task.x0, rtol=1e-6, atol=1e-6)


# --- fuzzing: random edits of a valid plan never escape as anything but PlanFileError ---------


def _get(data, path):
    for key in path:
        data = data[key]
    return data


def _nodes(data, prefix=()):
    """Paths to every object, list and value in `data` (a few positions of each long list)."""
    yield prefix
    if isinstance(data, dict):
        for k, v in data.items():
            yield from _nodes(v, prefix + (k,))
    elif isinstance(data, list) and data:
        for i in sorted({0, len(data) // 2, len(data) - 1}):
            yield from _nodes(data[i], prefix + (i,))


NODES = list(_nodes(BASE))
LEAVES = [p for p in NODES if not isinstance(_get(BASE, p), (dict, list))]
TEXT = (json.dumps(BASE, indent=1) + "\n").encode()
SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),  # unbounded, but rarely beyond 2**128
    st.integers(-(10**400), 10**400),  # mostly beyond float64
    st.sampled_from([2**63, 2**64 + 1, MAX_HORIZON + 1, 10**9, 0, -1]),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([1.7976931348623157e308, -1e308, 1e300, 5e-324, -0.0]),
    st.text(max_size=5),
)
VALUES = st.recursive(
    SCALARS,
    lambda kids: st.one_of(
        st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=4), kids, max_size=3)
    ),
    max_leaves=8,
)
# replace a value by another scalar; replace a node (a whole object or list, or a value) by any
# JSON, delete it, or add a key (to an object) or an element (to a list), at any depth
EDITS = st.one_of(
    st.tuples(st.just("replace"), st.sampled_from(LEAVES), SCALARS, st.just("")),
    st.tuples(
        st.sampled_from(("replace", "delete", "add")),
        st.sampled_from(NODES),
        VALUES,
        st.one_of(st.sampled_from(["format", "u", "x0", "risk"]), st.text(max_size=6)),
    ),
)
# truncate, flip bits of a byte, overwrite a byte with JSON syntax, insert bytes, cut bytes
TEXT_EDITS = st.tuples(
    st.sampled_from(("truncate", "flip", "syntax", "insert", "cut")),
    st.integers(0, len(TEXT)),
    st.integers(1, 255),
    st.binary(min_size=1, max_size=4),
)
FUZZ = settings(
    max_examples=200,
    deadline=None,
    derandomize=True,  # the same examples on every run: CI is deterministic
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def _edit(data, edit):
    kind, path, value, key = edit
    if kind == "replace" and not path:
        return value
    data = copy.deepcopy(data)
    if kind == "add":
        node = data
        for k in path:
            node = node[k]
        if isinstance(node, dict):
            node[key] = value
        else:
            node.append(value)  # AttributeError on a scalar: the caller skips this edit
        return data
    return _mutate(data, path, value, delete=kind == "delete")


def _edit_text(text: bytes, edit) -> bytes:
    kind, at, byte, chunk = edit
    at = min(at, len(text))
    if kind == "truncate":
        return text[:at]
    if kind == "insert":
        return text[:at] + chunk + text[at:]
    if kind == "cut":
        return text[:at] + text[at + byte % 16 :]
    if at == len(text):
        return text
    new = text[at] ^ byte if kind == "flip" else b'{}[],:"-.e0 tnfNI'[byte % 17]
    return text[:at] + bytes([new]) + text[at + 1 :]


def _loads_or_fails_cleanly(text: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "fuzz.json"
        f.write_bytes(text)
        try:
            plan = load_plan(f)
        except sj.PlanFileError as exc:
            assert str(exc).startswith(f"{f}: "), exc
            return
    # what the loader accepts is a valid plan: it is written and read back unchanged
    _assert_same(plan, plan_from_dict(json.loads(json.dumps(plan_to_dict(plan)))))


@FUZZ
@given(st.lists(EDITS, min_size=1, max_size=3))
def test_fuzzed_structure_fails_cleanly(edits):
    data = BASE
    for edit in edits:
        try:
            data = _edit(data, edit)
        except (KeyError, IndexError, TypeError, AttributeError):
            continue  # the path no longer exists after an earlier edit
    _loads_or_fails_cleanly(json.dumps(data).encode())


@FUZZ
@given(st.lists(TEXT_EDITS, min_size=1, max_size=3))
def test_fuzzed_text_fails_cleanly(edits):
    text = TEXT
    for edit in edits:
        text = _edit_text(text, edit)
    _loads_or_fails_cleanly(text)


def test_fuzz_edits_reach_the_known_crashes():
    # the edits above can produce the inputs that once escaped as OverflowError / MemoryError
    assert ("task", "epsilon") in NODES and ("task", "horizon") in NODES
    assert ("arrays", "Sigma_x", 0) in NODES and ("plan", "settings") in NODES
    for value in (10**400, MAX_HORIZON + 1):
        data = _edit(BASE, ("replace", ("task", "horizon"), value, ""))
        with pytest.raises(sj.PlanFileError, match=r"task\.horizon: expected a positive integer"):
            plan_from_dict(data, "f")


def test_plan_inputs_outside_bounds_rejected():
    system, task = systems.get("cartpole_softwalls", delta=0.1)
    u = np.zeros((task.horizon, 1))
    u[4, 0] = 3.5
    with pytest.raises(ValueError, match=r"Plan\.u: u\[4, 0\] = 3\.5 outside the task's input"):
        plan_from_inputs(system, task, u)


def test_plan_replace_validates_like_a_new_plan():
    stored = Path(__file__).resolve().parents[1] / "verify" / "plans"
    plan = load_plan(stored / "sliding_box_miqpcc_d0.1.json")
    other = plan.replace(status="time_limit", settings={**plan.settings, "note": "x"})
    assert other.status == "time_limit" and other.settings["note"] == "x"
    np.testing.assert_array_equal(other.u, plan.u)
    with pytest.raises(TypeError, match=r"Plan.replace: unknown field\(s\) \['colour'\]"):
        plan.replace(colour="red")
    with pytest.raises(ValueError, match="Plan.method"):
        plan.replace(method="magic")


def test_plans_pickle_for_the_users_processes():
    """A stored plan (nested settings) survives pickle and deepcopy whole: the same file
    bytes, equal and hashable settings, still read-only, the same verification counts.
    Catches: the read-only settings refusing pickle's item-by-item rebuild ("Plan settings
    are read-only"), a rebuild into a plain (writable, unhashable) dict."""
    import pickle

    stored = Path(__file__).resolve().parents[1] / "verify" / "plans"
    plan = load_plan(stored / "sliding_box_miqpcc_d0.1.json")
    assert any(isinstance(v, dict) for v in plan.settings.values())  # nested: the hard case
    for back in (pickle.loads(pickle.dumps(plan)), copy.deepcopy(plan)):
        assert json.dumps(plan_to_dict(back)) == json.dumps(plan_to_dict(plan))
        assert back.setting_items == plan.setting_items
        assert hash(back.setting_items) == hash(plan.setting_items)
        nested = next(v for v in back.settings.values() if isinstance(v, dict))
        with pytest.raises(TypeError, match="read-only"):
            nested["x"] = 1
    again = pickle.loads(pickle.dumps(plan))
    assert sj.verify(again, 2048, seed=0).violations == sj.verify(plan, 2048, seed=0).violations
