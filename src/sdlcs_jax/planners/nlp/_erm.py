r"""The expected residual of the min-function NCP under a Gaussian residual, in closed form.

For a deterministic $x$ and $y \sim \mathcal N(\mu, \sigma^2)$, with $t = (x - \mu)/\sigma$,

$$\mathbb E[\min(x, y)^2] = x^2 (1 - \Phi(t)) + (\sigma^2 + \mu^2)\Phi(t)
- \sigma (x + \mu)\varphi(t),$$

the same as $x^2 + (\sigma^2 + \mu^2 - x^2)\Phi(t) - \sigma(x + \mu)\varphi(t)$, written with
$1 - \Phi(t) = \Phi(-t)$ so that no $x^2 - x^2\Phi(t)$ cancellation occurs. At $\sigma = 0$ it is
$\min(x, \mu)^2$. Its derivatives are short and stay finite as $\sigma \to 0$:

$$\partial_x = 2x\,\Phi(-t),\quad \partial_\mu = 2(\mu\Phi(t) - \sigma\varphi(t)),\quad
\partial_\sigma = 2(\sigma\Phi(t) - x\varphi(t)),$$

so the JAX version carries them as a custom JVP (exact, and safe at $\sigma = 0$, where the
automatic derivative of the closed form would divide by zero).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtr

from ..._types import Array, Float

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def _t_phi(x, mu, sigma):
    """$t$, $\\Phi(t)$, $\\Phi(-t)$ and $\\varphi(t)$, with $t = \\pm\\infty$ at $\\sigma = 0$."""
    positive = sigma > 0
    safe = jnp.where(positive, sigma, 1.0)
    # sigma = 0: y = mu surely; x == mu gives t = -inf, i.e. min = x = mu either way.
    t = jnp.where(positive, (x - mu) / safe, jnp.where(x > mu, jnp.inf, -jnp.inf))
    pdf = jnp.exp(-0.5 * jnp.square(jnp.where(jnp.isfinite(t), t, 0.0))) * _INV_SQRT_2PI
    pdf = jnp.where(jnp.isfinite(t), pdf, 0.0)
    return ndtr(t), ndtr(-t), pdf


@jax.custom_jvp
def _erm(x, mu, sigma):
    cdf, sf, pdf = _t_phi(x, mu, sigma)
    return jnp.square(x) * sf + (jnp.square(sigma) + jnp.square(mu)) * cdf - sigma * (x + mu) * pdf


@_erm.defjvp
def _erm_jvp(primals, tangents):
    x, mu, sigma = primals
    dx, dmu, dsigma = tangents
    cdf, sf, pdf = _t_phi(x, mu, sigma)
    value = jnp.square(x) * sf + (jnp.square(sigma) + jnp.square(mu)) * cdf - sigma * (x + mu) * pdf
    grad_x = 2.0 * x * sf
    grad_mu = 2.0 * (mu * cdf - sigma * pdf)
    grad_sigma = 2.0 * (sigma * cdf - x * pdf)
    return value, grad_x * dx + grad_mu * dmu + grad_sigma * dsigma


# One compiled kernel per input shape instead of a dozen eagerly compiled primitives.
_erm_jit = jax.jit(_erm)


def erm_expectation(x, mu, sigma) -> Float[Array, "..."]:
    r"""$\mathbb E[\min(x, y)^2]$ for deterministic $x$ and $y \sim \mathcal N(\mu, \sigma^2)$.

    The closed form of the module docstring, elementwise over broadcast inputs; exact
    derivatives of any order (first order by a custom JVP), finite at $\sigma = 0$.

    Arguments:
        x: the deterministic argument (for ERM, the contact force $\lambda_i$).
        mu: mean of $y$ (for ERM, $\bar y_i$).
        sigma: standard deviation of $y$, $\ge 0$ (0 gives $\min(x, \mu)^2$).

    Returns:
        The expectation, with the broadcast shape of the inputs.

    Example:
        >>> float(erm_expectation(0.0, 0.0, 1.0))  # E[min(0, Z)^2] = 1/2
        0.5
    """
    x, mu, sigma = jnp.broadcast_arrays(
        *(jnp.asarray(v, dtype=jnp.float64) for v in (x, mu, sigma))
    )
    return _erm_jit(x, mu, sigma)


def erm_casadi(x, mu, sigma):
    r"""The same closed form on CasADi symbols ($\sigma > 0$ required: the NLP floors it).

    Arguments:
        x, mu, sigma: CasADi expressions (or numbers) of equal shape.

    Returns:
        The CasADi expression of $\mathbb E[\min(x, y)^2]$.
    """
    import casadi as ca

    t = (x - mu) / sigma
    # CasADi has erf but no erfc; the x^2 (1 - Phi) term then loses relative (not absolute)
    # accuracy where Phi(t) is near 1, which is harmless in an objective.
    cdf = 0.5 * (1.0 + ca.erf(t / math.sqrt(2.0)))
    sf = 0.5 * (1.0 - ca.erf(t / math.sqrt(2.0)))
    pdf = ca.exp(-0.5 * t**2) * _INV_SQRT_2PI
    return x**2 * sf + (sigma**2 + mu**2) * cdf - sigma * (x + mu) * pdf
