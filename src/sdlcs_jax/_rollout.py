r"""Vectorised Monte Carlo rollouts of an open-loop plan: the verifier's performance core.

Layout. Samples come in fixed *blocks* of `BLOCK` lanes. Within a block every array keeps the
sample axis last (`x` is `(nx, S)`), the steps run in a `lax.scan`, and every matrix-vector
product is unrolled over its static non-zero entries, so that XLA fuses a whole step into a
few vectorised loops. Blocks are mapped with `lax.map` (memory O(block)) and the block axis
is sharded over `jax.devices()` with `jax.shard_map`.

Randomness. Block `b` draws all its normals from `fold_in(key(seed), b)` (threefry bits,
inverted exactly by `_normal.normal`): the numbers of sample `i` depend only on the seed and
on `i`, never on the chunk size or the device count. Block indices, sample counts and counts
are int64 (`block_key` folds in the high word of a block past 2^32). The option
`rng="splitmix64"` (`RolloutSpec.rng`) draws block `b` from SplitMix64 counters instead, and
`rng="threefry_fast"` inverts threefry's bits faster (docs/generators.md); the same properties
hold.

Per-sample matrices. The model is evaluated per sample (`vmap(system.matrices)`), exactly as
the physics says; only the entries that vary with the uncertain parameters are used per
sample, the others are compile-time constants. An entry is taken as constant only when the
model is verified to be affine in the uncertain parameters (then the sensitivities' zeros are
exact); otherwise every entry is used per sample.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from . import lcp
from ._counts import Counts as Counts
from ._lcs import contact_modes
from ._normal import normal, normal_fast, splitmix64_normal, splitmix64_seed
from ._rollout_algebra import add as _add
from ._rollout_algebra import dense_const as _dense_const
from ._rollout_algebra import lcp_matrix as _lcp_matrix
from ._rollout_algebra import matvec as _matvec
from ._rollout_algebra import vector as _vector
from ._rollout_spec import RolloutSpec as RolloutSpec
from ._rollout_spec import acting_channels as acting_channels
from ._rollout_spec import make_spec as make_spec
from ._rollout_spec import nominal_spec as nominal_spec
from ._rollout_spec import select_solver as select_solver
from ._task import Task

#: Samples per random-number block (part of the meaning of a seed; do not change lightly).
BLOCK = 1024


# --- one block ------------------------------------------------------------------------------


def block_key(key, block):
    """The key of block `block` (an int64 index): `fold_in(key, block)` for a block below 2^32
    (`fold_in` takes uint32 data: bit-identical to the derivation of every stored number), and
    for a block past it the low word folded in, then the high word."""
    b = jnp.asarray(block, dtype=jnp.int64)
    lo = (b & 0xFFFFFFFF).astype(jnp.uint32)
    hi = (b >> 32).astype(jnp.uint32)
    k = jax.random.fold_in(key, lo)
    return lax.cond(hi == 0, lambda: k, lambda: jax.random.fold_in(k, hi))


def draw_normals(spec: RolloutSpec, key, block):
    """All normals of a block, split into parameters, x0, w and v (sample axis last).

    threefry: from `block_key(key, block)`. splitmix64: SplitMix64 outputs
    `block * R * BLOCK` .. `(block + 1) * R * BLOCK - 1` (R normals per sample) of the seed
    `splitmix64_seed(key)`: the blocks tile one SplitMix64 sequence without overlap (distinct
    counters below 2^64: `Runner` refuses sample counts past that; docs/generators.md).
    threefry_fast: threefry's bits of `block_key(key, block)`, inverted by `ndtri_block`."""
    R, lanes = spec.normals_per_sample, BLOCK
    if spec.rng == "splitmix64":
        first = jnp.asarray(block, dtype=jnp.int64).astype(jnp.uint64) * jnp.uint64(R * lanes)
        n = splitmix64_normal(splitmix64_seed(key), first, (R, lanes))
    elif spec.rng == "threefry_fast":
        n = normal_fast(block_key(key, block), (R, lanes))
    else:
        n = normal(block_key(key, block), (R, lanes))
    nu_, r0 = len(spec.unc_names), spec.L0.shape[1]
    rw, rv, N = spec.Lw.shape[1], spec.Lv.shape[1], spec.horizon
    theta = n[:nu_]
    e0 = n[nu_ : nu_ + r0]
    rest = n[nu_ + r0 :].reshape(N, rw + rv, lanes)
    return theta, e0, rest[:, :rw], rest[:, rw:]


_draw = draw_normals  # the old name (the tests and benchmarks use it)


def plan_arrays(task: Task, u, z, K=None, xbar=None) -> dict:
    """The dynamic (traced) inputs of a rollout: u, planned modes z, x0 and bounds b.

    With gains `K` (N, nu, nx) and the planned means `xbar` (N+1, nx), the rollout applies
    the policy `clip(u_k + K_k (x_k - xbar_k), u_min, u_max)` (the keys "K", "xbar", "u_lo",
    "u_hi"); without them (or with K = 0 passed as None) the open-loop rollout, compiled
    without the feedback branch.
    """
    _, b, _, _ = task.constraint_arrays()
    out = {
        "u": jnp.asarray(u, dtype=jnp.float64),
        "z": jnp.asarray(z, dtype=bool),
        "x0": jnp.asarray(task.x0, dtype=jnp.float64),
        "b": jnp.asarray(b, dtype=jnp.float64),
    }
    if K is not None:
        out["K"] = jnp.asarray(K, dtype=jnp.float64)
        out["xbar"] = jnp.asarray(np.asarray(xbar)[: task.horizon], dtype=jnp.float64)
        out["u_lo"] = jnp.asarray(task.u_min, dtype=jnp.float64)
        out["u_hi"] = jnp.asarray(task.u_max, dtype=jnp.float64)
    return out


def _block(spec: RolloutSpec, key, block, dyn, n_total, record: bool):
    """Roll out one block of samples; returns `Counts` (and the trajectories when `record`)."""
    lanes = BLOCK
    theta_n, e0, w_n, v_n = _draw(spec, key, block)
    ones = jnp.ones((lanes,), dtype=jnp.float64)
    params = {
        name: spec.unc_mean[j] + spec.unc_std[j] * theta_n[j]
        for j, name in enumerate(spec.unc_names)
    }
    mats = jax.vmap(spec.model, out_axes=-1)(params) if params else None
    u = dyn["u"]
    x = [dyn["x0"][i] * ones for i in range(spec.nx)]
    if spec.L0.shape[1]:
        x = [_add(a, b) for a, b in zip(x, _dense_const(spec.L0, list(e0)), strict=True)]
    h = _vector(spec, mats, "h", ones)
    g = _vector(spec, mats, "g", ones)
    # F is fixed per sample over the horizon: its solver work (factorisations, minors) is
    # done once per block, outside the scan.
    lcp_state = spec.contact.init(spec.solver, _lcp_matrix(spec, mats))
    lane = jnp.asarray(block, dtype=jnp.int64) * lanes + jnp.arange(lanes, dtype=jnp.int64)
    valid = lane < n_total
    L = spec.G.shape[0]
    G = jnp.asarray(spec.G)
    bvec = dyn["b"][:, None]

    def violated(xk, k_active):
        X = jnp.stack(xk)  # (nx, S)
        return (~(G @ X <= bvec)) & k_active[:, None]  # NaN counts as a violation

    feedback = "K" in dyn  # static: the open-loop rollout compiles without this branch

    def policy(ubar, Kk, xbar_k, xk):
        """The clipped policy input per sample, and which inputs were clipped (nu, S)."""
        dx = [xk[i] - xbar_k[i] for i in range(spec.nx)]
        uk, sat = [], []
        for j in range(spec.nu):
            raw = ubar[j] + sum(Kk[j, i] * dx[i] for i in range(spec.nx))
            clipped = jnp.clip(raw, dyn["u_lo"][j], dyn["u_hi"][j])
            uk.append(clipped)
            sat.append((clipped != raw) & ~jnp.isnan(raw))  # a NaN is no saturation
        return uk, jnp.stack(sat) if sat else jnp.zeros((0, lanes), dtype=bool)

    def step(carry, inp):
        xk, any_l, n_failed, agree, multi = carry
        if feedback:
            ubar, wk, vk, k_active, zk, Kk, xbar_k = inp
            uk, sat = policy(ubar, Kk, xbar_k, xk)
        else:
            uk, wk, vk, k_active, zk = inp
        bad = violated(xk, k_active)  # (L, S)
        Eu = _matvec(spec, mats, "E", [uk[j] for j in range(spec.nu)]) if spec.nu else []
        Dx = _matvec(spec, mats, "D", xk)
        q = []
        for i in range(spec.nc):
            qi = _add(_add(Dx[i], Eu[i] if Eu else None), h[i])
            qi = qi + 0 * ones if qi is not None else 0 * ones
            q.append(qi)
        if spec.Lv.shape[1]:
            q = [_add(a, b) for a, b in zip(q, _dense_const(spec.Lv, list(vk)), strict=True)]
        sol = spec.contact.compute(spec.solver, lcp_state, jnp.stack(q))  # y: the gap
        lam = [sol.lam[i] for i in range(spec.nc)]
        Ax = _matvec(spec, mats, "A", xk)
        Bu = _matvec(spec, mats, "B", [uk[j] for j in range(spec.nu)]) if spec.nu else []
        Cl = _matvec(spec, mats, "C", lam)
        noise = _dense_const(spec.Lw, list(wk)) if spec.Lw.shape[1] else [None] * spec.nx
        x_next = []
        for i in range(spec.nx):
            xi = _add(_add(_add(_add(Ax[i], Bu[i] if Bu else None), Cl[i]), g[i]), noise[i])
            x_next.append(xi + 0 * ones if xi is not None else 0 * ones)
        ok = sol.result == lcp.RESULTS.successful
        contact = contact_modes(sol.y, spec.epsilon)  # (nc, S)
        agree = agree & (contact == zk[:, None])  # (nc, S)
        # -1 ("cannot tell") never counts; `Report` says None unless the solver counts
        multi = multi + jnp.sum((sol.stats["num_solutions"] > 1) & valid, dtype=jnp.int32)
        # the failed solves are counted per lane in the carry (one consumer of `ok`: XLA
        # copies the solve into each consumer of its result)
        out = (jnp.sum(bad & valid[None], axis=1), _event_any(spec, bad) & valid)
        if feedback:  # flags, counted once after the scan (no reduction per step)
            out = out + (sat,)
        if record:
            out = out + (jnp.stack(xk), sol.lam, sol.y)
        return (x_next, any_l | bad, n_failed + (~ok).astype(jnp.int32), agree, multi), out

    active = jnp.asarray(spec.active.T)  # (N+1, L)
    z = dyn["z"]
    init = (
        x,
        jnp.zeros((L, lanes), dtype=bool),
        jnp.zeros((lanes,), dtype=jnp.int32),
        jnp.ones((spec.nc, lanes), dtype=bool),
        jnp.zeros((), dtype=jnp.int32),
    )
    xs = (u, w_n, v_n, active[:-1], z) + ((dyn["K"], dyn["xbar"]) if feedback else ())
    (xN, any_l, n_failed, agree, multi), outs = lax.scan(step, init, xs)
    failed = n_failed > 0
    if feedback:  # the saturation flags (N, nu, S) sit after the first two outputs
        sat_flags, outs = outs[2], outs[:2] + outs[3:]
        saturated = jnp.sum(sat_flags & valid[None, None], axis=-1, dtype=jnp.int32)
    else:
        saturated = jnp.zeros((spec.horizon, spec.nu), dtype=jnp.int32)
    bad_N = violated(xN, active[-1])
    any_l = any_l | bad_N
    # (N+1, L) samples violating constraint l at step k
    per_cs = jnp.concatenate([outs[0], jnp.sum(bad_N & valid[None], axis=1)[None]], axis=0)
    step_any = jnp.concatenate([outs[1], (_event_any(spec, bad_N) & valid)[None]], axis=0)
    events = jnp.asarray(spec.events)
    joint = (jnp.any(any_l & events[:, None], axis=0) | failed) & valid
    terminal = jnp.asarray(spec.terminal)
    joint_terminal = (jnp.any(any_l & terminal[:, None], axis=0) | failed) & valid
    counts = Counts(
        valid=jnp.sum(valid),
        violations=jnp.sum(joint),
        terminal_violations=jnp.sum(joint_terminal),
        lcp_failures=jnp.sum(failed & valid),
        failed_solves=jnp.sum(jnp.where(valid, n_failed, 0), dtype=jnp.sum(valid).dtype),
        mode_agree=jnp.sum(jnp.all(agree, axis=0) & valid),
        mode_agree_channel=jnp.sum(agree & valid[None], axis=1),
        mode_agree_acting=jnp.sum(
            jnp.all(agree | ~jnp.asarray(spec.acting)[:, None], axis=0) & valid
        ),
        multi_solution=multi,
        per_constraint=jnp.sum(any_l & valid[None], axis=1),
        per_step=jnp.sum(step_any, axis=1),
        per_constraint_step=per_cs,
        saturated=saturated,
    )
    if not record:
        return counts
    X = jnp.concatenate([outs[2], jnp.stack(xN)[None]], axis=0)  # (N+1, nx, S)
    return counts, (X, outs[3], outs[4], joint)


def _event_any(spec, bad):
    return jnp.any(bad & jnp.asarray(spec.events)[:, None], axis=0)


# --- chunks over devices ----------------------------------------------------------------


def _mesh() -> Mesh:
    return Mesh(np.array(jax.devices()), ("samples",))


def chunk_counter(spec: RolloutSpec, blocks_per_device: int):
    """A jitted `(key, first_block, dyn, n_total) -> Counts` summed over one chunk of blocks
    (`first_block` and `n_total` int64: counts past 2^31 samples)."""
    mesh = _mesh()
    ndev = mesh.devices.size

    def per_device(block_ids, key, dyn, n_total):
        def work(bid):
            return _block(spec, key, bid, dyn, n_total, record=False)

        def one(bid):
            # Blocks wholly past the last sample (the tail of the last chunk) are skipped.
            empty = jax.tree.map(jnp.zeros_like, jax.eval_shape(work, bid))
            return lax.cond(bid * BLOCK < n_total, work, lambda _: empty, bid)

        counts = lax.map(one, block_ids)
        return jax.tree.map(lambda v: jnp.sum(v, axis=0)[None], counts)

    sharded = jax.shard_map(
        per_device,
        mesh=mesh,
        in_specs=(P("samples"), P(), P(), P()),
        out_specs=P("samples"),
        check_vma=False,  # per-block arrays mix device-varying and replicated values
    )

    @jax.jit
    def run(key, first_block, dyn, n_total):
        ids = first_block + jnp.arange(ndev * blocks_per_device, dtype=jnp.int64)
        counts = sharded(ids, key, dyn, n_total)
        return jax.tree.map(lambda v: jnp.sum(v, axis=0), counts)

    return run, ndev * blocks_per_device


def replayer(spec: RolloutSpec):
    """A jitted `dyn -> (x (N+1, nx), violates ())`: the noise-free replay of `nominal_spec`.

    `violates` is the rollout's own verdict: a counted constraint violated at a step where it
    applies, or a failed LCP.
    """
    nominal = nominal_spec(spec)

    @jax.jit
    def replay(dyn):
        _, (X, _, _, joint) = _block(nominal, jax.random.key(0), 0, dyn, 1, record=True)
        return X[..., 0], joint[0]

    return replay


@partial(jax.jit, static_argnums=0)
def record_block(spec: RolloutSpec, key, block, dyn):
    """Trajectories of one block: `(counts, (x (N+1,nx,S), lam (N,nc,S), y, joint (S,)))`."""
    return _block(spec, key, block, dyn, jnp.int64(2**63 - 1), record=True)
