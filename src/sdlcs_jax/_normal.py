r"""Standard normal draws in float64 by exact inversion: Wichura's AS 241 (PPND16).

$z = \Phi^{-1}(u)$ with $u = (m + 1/2)\,2^{-52}$ from 52 random mantissa bits, so
$u \in (0, 1)$ and the tails reach $|z| \approx 8.1$. AS 241 is accurate to about 1e-16
relative; the transform avoids `erfinv` and integer-to-float conversion. Measured on the
2-core CPU: 52 M vs 40 M normals/s for `jax.random.normal` (float64), and the cartpole
verifier 1.23x faster with it (A/B in one process). On a quiet machine the threefry bits
cost about 6.4 ns per normal and the transform about 3.8 ns (97 M normals/s in all). Tried
and not kept: one shared Horner evaluation for the central and first tail branch with the
far tail under `lax.cond` (bit-identical, but 97 M/s as well: XLA already overlaps the
branches), and Philox4x32-10 written in jnp (slower than threefry: 77 vs 101 M words/s).

SplitMix64 (`rng="splitmix64"`, an option; threefry stays the default). The bits of output
$i$ are Stafford's "Mix13" finaliser of $s + (i + 1)\,\gamma \bmod 2^{64}$ with the golden
gamma $\gamma$ = 0x9E3779B97F4A7C15: exactly the sequential SplitMix64 generator of Steele,
Lea & Flood (OOPSLA 2014; Java's `SplittableRandom`) seeded with $s$, which passes TestU01's
BigCrush (ibid.). Written in jnp it costs two 64-bit multiplies (vectorised with AVX-512DQ),
three shifts and three xors per 64 bits, against threefry's twenty rounds. Its normals are
inverted by `ndtri_block`: `ndtri_fast` (the same AS 241 with one division instead of three,
and the tail's logarithm by `vector_log`, fdlibm's algorithm in vector arithmetic, within
1 ulp, instead of XLA's float64 `log`, which on the CPU is a scalar libm call per element),
whose far tail (s > 5) is evaluated only in a block that has such a value. None of this is
bit-identical to `ndtri` once compiled (XLA fuses the forms differently: 1-ulp differences in
about 5 % of values), so the default keeps `ndtri` and every stored number; the option
`rng="threefry_fast"` is the default's threefry bits with `ndtri_block`. See
docs/generators.md for how the verifier assigns the counter ranges, and the measurements.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

# Wichura (1988), Applied Statistics 37, 477-484, algorithm AS 241, coefficients of PPND16.
_A = (3.387132872796366608, 133.14166789178437745, 1971.5909503065514427,
      13731.693765509461125, 45921.953931549871457, 67265.770927008700853,
      33430.575583588128105, 2509.0809287301226727)  # fmt: skip
_B = (1.0, 42.313330701600911252, 687.1870074920579083, 5394.1960214247511077,
      21213.794301586595867, 39307.89580009271061, 28729.085735721942674,
      5226.495278852545925)  # fmt: skip
_C = (1.42343711074968357734, 4.6303378461565452959, 5.7694972214606914055,
      3.64784832476320460504, 1.27045825245236838258, 0.24178072517745061177,
      0.0227238449892691845833, 7.7454501427834140764e-4)  # fmt: skip
_D = (1.0, 2.05319162663775882187, 1.6763848301838038494, 0.68976733498510000455,
      0.14810397642748007459, 0.0151986665636164571966, 5.475938084995344946e-4,
      1.05075007164441684324e-9)  # fmt: skip
_E = (6.6579046435011037772, 5.4637849111641143699, 1.7848265399172913358,
      0.29656057182850489123, 0.026532189526576123093, 0.0012426609473880784386,
      2.71155556874348757815e-5, 2.01033439929228813265e-7)  # fmt: skip
_F = (1.0, 0.59983220655588793769, 0.13692988092273580531, 0.0148753612908506148525,
      7.868691311456132591e-4, 1.8463183175100546818e-5, 1.4215117583164458887e-7,
      2.04426310338993978564e-15)  # fmt: skip


def _poly(c, r):
    acc = c[-1]
    for a in reversed(c[:-1]):
        acc = acc * r + a
    return acc


def ndtri(p):
    r"""$\Phi^{-1}(p)$ for $p \in (0, 1)$ (AS 241; branch-free, every lane computes both)."""
    q = p - 0.5
    r = 0.180625 - q * q
    central = q * _poly(_A, r) / _poly(_B, r)
    s = jnp.sqrt(-jnp.log(jnp.minimum(p, 1.0 - p)))
    tail = jnp.where(
        s <= 5.0, _poly(_C, s - 1.6) / _poly(_D, s - 1.6), _poly(_E, s - 5.0) / _poly(_F, s - 5.0)
    )
    return jnp.where(jnp.abs(q) <= 0.425, central, jnp.where(q < 0, -tail, tail))


def ndtri_fast(p):
    r"""$\Phi^{-1}(p)$ by AS 241 as `ndtri`, with one division instead of three (each branch's
    numerator and denominator selected per lane first) and the tail's logarithm by
    `vector_log`. Accurate as `ndtri` (to about 1e-16 relative, tests/test_rng.py), not
    bit-identical to it: the SplitMix64 option's inversion."""
    q = p - 0.5
    r = 0.180625 - q * q
    s = jnp.sqrt(-vector_log(jnp.minimum(p, 1.0 - p)))
    near = s <= 5.0
    t = jnp.where(near, s - 1.6, s - 5.0)
    tail_num = jnp.where(near, _poly(_C, t), _poly(_E, t))
    tail_den = jnp.where(near, _poly(_D, t), _poly(_F, t))
    central = jnp.abs(q) <= 0.425
    num = jnp.where(central, q * _poly(_A, r), jnp.where(q < 0, -tail_num, tail_num))
    den = jnp.where(central, _poly(_B, r), tail_den)
    return num / den


#: The far tail's bound for `ndtri_block`: where min(p, 1 - p) >= NEAR_MIN, s < 5 in AS 241
#: (-log(NEAR_MIN) = 25 - log 2), so only the central and the first tail branch apply.
NEAR_MIN = 2.0 * math.exp(-25.0)


def ndtri_near(p):
    r"""`ndtri_fast` without AS 241's far tail (s > 5): valid only where
    $\min(p, 1 - p) \ge$ `NEAR_MIN` (to about 1e-16 relative there, tests/test_rng.py)."""
    q = p - 0.5
    r = 0.180625 - q * q
    t = jnp.sqrt(-vector_log(jnp.minimum(p, 1.0 - p))) - 1.6
    tail_num, tail_den = _poly(_C, t), _poly(_D, t)
    central = jnp.abs(q) <= 0.425
    num = jnp.where(central, q * _poly(_A, r), jnp.where(q < 0, -tail_num, tail_num))
    den = jnp.where(central, _poly(_B, r), tail_den)
    return num / den


def ndtri_block(p):
    r"""$\Phi^{-1}$ of a whole block `p` at once: `ndtri_near` where every value of the block
    lies in [`NEAR_MIN`, 1 - `NEAR_MIN`], else `ndtri_fast` for the whole block. A block's
    numbers depend on that block alone (never on the chunk or device that computes it), the
    far tail stays exact, and the far branch's two polynomials are evaluated only in the
    blocks that need them (probability 2.4e-6 for the cartpole's 43,008 normals per block)."""
    far = jnp.any(jnp.minimum(p, 1.0 - p) < NEAR_MIN)
    return jax.lax.cond(far, ndtri_fast, ndtri_near, p)


# fdlibm's e_log.c (Sun Microsystems, 1993): ln 2 split in two, and the minimax polynomial of
# (log(1+f) - 2s - s^3 ...) in s = f / (2 + f), error below 1 ulp.
_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
_LG = (6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01,
       2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01,
       1.479819860511658591e-01)  # fmt: skip


def vector_log(x):
    """log(x) for positive normal float64 `x` (no zeros, subnormals, infinities or NaNs), by
    fdlibm's algorithm in vector arithmetic: x = 2^k m with m in [sqrt(1/2), sqrt(2)),
    log(m) from s = (m-1)/(m+1). Within 1 ulp of libm (tests/test_normal.py)."""
    bits = jax.lax.bitcast_convert_type(x, jnp.uint64)
    k = (bits >> 52).astype(jnp.int64) - 1023
    m = jax.lax.bitcast_convert_type(
        (bits & jnp.uint64(0x000FFFFFFFFFFFFF)) | jnp.uint64(0x3FF0000000000000), jnp.float64
    )  # in [1, 2)
    big = m > 1.4142135623730951
    m = jnp.where(big, 0.5 * m, m)
    k = jnp.where(big, k + 1, k)
    f = m - 1.0  # exact (Sterbenz)
    s = f / (2.0 + f)
    dk = k.astype(jnp.float64)
    z = s * s
    w = z * z
    t1 = w * (_LG[1] + w * (_LG[3] + w * _LG[5]))
    t2 = z * (_LG[0] + w * (_LG[2] + w * (_LG[4] + w * _LG[6])))
    hfsq = 0.5 * f * f
    return dk * _LN2_HI - ((hfsq - (s * (hfsq + (t2 + t1)) + dk * _LN2_LO)) - f)


def uniform_open(bits):
    """Uniform (0, 1) doubles from uint64 bits: 52 mantissa bits, offset by half a step."""
    one = jax.lax.bitcast_convert_type(
        (bits >> 12) | jnp.uint64(0x3FF0000000000000), jnp.float64
    )  # in [1, 2)
    return one - (1.0 - 2.0**-53)


def normal(key, shape) -> jax.Array:
    """Standard normal float64 draws of `shape` from `key` (inversion of 52-bit uniforms)."""
    return ndtri(uniform_open(jax.random.bits(key, shape, jnp.uint64)))


def normal_fast(key, shape) -> jax.Array:
    """`normal`'s uniforms (the same threefry bits of `key`) inverted by `ndtri_block`: the
    option `rng="threefry_fast"`, within a few ulp of `normal` (tests/test_rng.py)."""
    return ndtri_block(_materialised(uniform_open(jax.random.bits(key, shape, jnp.uint64))))


def _materialised(u):
    """`u`, computed once into memory: without the barrier XLA re-computes the random bits in
    every fusion that reads them (twice in the rollout: the logarithm's division and the rest)."""
    return jax.lax.optimization_barrier(u)


#: SplitMix64's increment (the golden gamma) and the multipliers of its finaliser (Mix13).
SPLITMIX64_GAMMA = 0x9E3779B97F4A7C15
_MIX1, _MIX2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB


def splitmix64_mix(z):
    """SplitMix64's output function (Stafford's Mix13) of uint64 `z`, elementwise."""
    z = (z ^ (z >> 30)) * jnp.uint64(_MIX1)
    z = (z ^ (z >> 27)) * jnp.uint64(_MIX2)
    return z ^ (z >> 31)


def splitmix64_bits(seed, first, shape) -> jax.Array:
    """Outputs `first` .. `first + prod(shape) - 1` (row-major) of SplitMix64 seeded with the
    uint64 `seed`: output i is `mix(seed + (i + 1) * gamma)` mod 2^64, with no state carried
    from one output to the next (any range is computed directly)."""
    size = 1
    for d in shape:
        size *= d
    i = jnp.asarray(first, dtype=jnp.uint64) + jnp.arange(size, dtype=jnp.uint64).reshape(shape)
    gamma = jnp.uint64(SPLITMIX64_GAMMA)
    return splitmix64_mix(jnp.asarray(seed, dtype=jnp.uint64) + (i + jnp.uint64(1)) * gamma)


def splitmix64_seed(key) -> jax.Array:
    """The uint64 SplitMix64 seed of a JAX key: its first 64 threefry bits."""
    return jax.random.bits(key, (), jnp.uint64)


def splitmix64_normal(seed, first, shape) -> jax.Array:
    """Standard normal float64 draws of `shape` from SplitMix64 outputs `first` ..
    (the same 52-bit open uniforms as `normal`, inverted by `ndtri_block`)."""
    return ndtri_block(_materialised(uniform_open(splitmix64_bits(seed, first, shape))))
