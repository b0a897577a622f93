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
"""

from __future__ import annotations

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


def uniform_open(bits):
    """Uniform (0, 1) doubles from uint64 bits: 52 mantissa bits, offset by half a step."""
    one = jax.lax.bitcast_convert_type(
        (bits >> 12) | jnp.uint64(0x3FF0000000000000), jnp.float64
    )  # in [1, 2)
    return one - (1.0 - 2.0**-53)


def normal(key, shape) -> jax.Array:
    """Standard normal float64 draws of `shape` from `key` (inversion of 52-bit uniforms)."""
    return ndtri(uniform_open(jax.random.bits(key, shape, jnp.uint64)))
