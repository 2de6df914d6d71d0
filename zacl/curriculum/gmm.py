"""A jittable Gaussian mixture over state vectors: the ``gmm`` curriculum (an ablation).

After ALP-GMM (Portelas et al. 2020, "Teacher algorithms for curriculum learning of Deep RL
in continuously parameterized environments"): a mixture is fitted to the curriculum's
candidate states x (N, D), each component gets the mean score of the states it explains,
and new episode starts are drawn by picking a component with probability proportional to
its score (plus a uniform share over components) and sampling its Gaussian. Mapping a drawn
vector back to a valid env state happens elsewhere.

The mixture is a pytree (:class:`GMM`) plus pure functions:

1. :func:`fit`: weighted EM with a fixed number ``k`` of components and of iterations
   (``k`` and ``iters`` static), optionally warm-started from the previous fit;
2. :func:`with_scores`: each component's responsibility-weighted mean score;
3. :func:`sample`: component by :func:`component_probs`, then a Gaussian draw.

Covariances are diagonal: with D up to ~80 and a few thousand points, a full covariance
has D (D + 1) / 2 ~ 3200 parameters per component, as many as there are points; its
estimate is near-singular, needs heavy regularisation and a Cholesky factor per component
and iteration. A diagonal one has D parameters and stays well conditioned.

EM runs on the data standardised per dimension (by the weighted mean and standard
deviation of the valid rows), so ``reg`` is a variance floor relative to each dimension's
variance, and everything is computed in log space (logsumexp), so far-away points
underflow to a responsibility of 0, never to NaN.

Dead components. A component whose mass falls below 1% of an average point is re-seeded
(not kept): its mean moves to the data point the mixture explains worst (the j-th dead
component of an iteration to the j-th worst point), its variance to the data's variance,
its mass to one average point. Keeping the old parameters would leave a zero-weight
component that never revives, and since :func:`fit` is warm-started from the previous fit
at every training iteration, components would die one by one as the buffer moves. With
re-seeding every weight stays positive and every parameter finite (all points identical,
``k`` above the number of distinct points, an ``init`` far from the data).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

_LOG_2PI = math.log(2.0 * math.pi)
_DEAD_MASS = 1e-2  # a component below 1% of an average point's mass is re-seeded


@struct.dataclass
class GMM:
    """A diagonal-covariance Gaussian mixture with a score per component."""

    log_weights: jax.Array  # (K,) log mixture weights, logsumexp = 0
    means: jax.Array  # (K, D)
    variances: jax.Array  # (K, D) diagonal covariances, > 0
    comp_scores: jax.Array  # (K,) mean score of each component (>= 0), see with_scores

    @property
    def n_components(self) -> int:
        return self.means.shape[0]


# ---- internals ----------------------------------------------------------------------------
def _log_gauss(x, means, variances):
    """log N(x_n; m_k, diag v_k) for every pair: (N, D) x (K, D) -> (N, K)."""
    diff = x[:, None, :] - means[None, :, :]
    maha = jnp.sum(diff * diff / variances[None, :, :], axis=-1)
    logdet = jnp.sum(jnp.log(variances), axis=-1)
    return -0.5 * (maha + logdet[None, :] + x.shape[-1] * _LOG_2PI)


def _log_joint(gmm: GMM, x):
    """log pi_k + log N(x_n; k): (N, K)."""
    return gmm.log_weights[None, :] + _log_gauss(x, gmm.means, gmm.variances)


def _point_weights(n, weights, valid):
    """Per-point weights (N,), normalised to sum 1: ``weights`` (negative or non-finite
    entries count 0) times ``valid``. With no positive weight at all every row counts
    equally (the result is then meaningless, but finite)."""
    w = jnp.ones((n,), jnp.float32) if weights is None else jnp.asarray(weights, jnp.float32)
    w = jnp.where(jnp.isfinite(w), jnp.maximum(w, 0.0), 0.0)
    if valid is not None:
        w = jnp.where(valid, w, 0.0)
    total = jnp.sum(w)
    w = jnp.where(total > 0, w, 1.0)
    return w / jnp.sum(w)


def _standardise(x, w):
    """Rows with zero weight zeroed (they may hold anything, NaN included); the weighted
    per-dimension mean and standard deviation (floored for constant dimensions); z."""
    x = jnp.where((w > 0)[:, None], jnp.asarray(x, jnp.float32), 0.0)
    mu = w @ x
    var = w @ (x - mu) ** 2
    var = jnp.maximum(var, 1e-6 * jnp.mean(var) + 1e-12)
    sd = jnp.sqrt(var)
    return x, mu, sd, (x - mu) / sd


def _kmeanspp(key, z, w, k):
    """k-means++ seeding: k rows of z, the first drawn by weight, each next one by weight
    times squared distance to the nearest chosen row (by weight alone once every row
    coincides with a chosen one, i.e. fewer distinct rows than k)."""
    keys = jax.random.split(key, k)
    logw = jnp.log(w)  # -inf for zero-weight rows: never chosen
    first = z[jax.random.categorical(keys[0], logw)]
    centres = jnp.zeros((k, z.shape[1]), jnp.float32).at[0].set(first)
    d2 = jnp.sum((z - first) ** 2, axis=-1)

    def body(j, carry):
        centres, d2 = carry
        p = w * d2
        logits = jnp.where(jnp.sum(p) > 0, jnp.log(p), logw)
        c = z[jax.random.categorical(keys[j], logits)]
        return centres.at[j].set(c), jnp.minimum(d2, jnp.sum((z - c) ** 2, axis=-1))

    centres, _ = jax.lax.fori_loop(1, k, body, (centres, d2))
    return centres


def _init_z(key, z, w, k) -> GMM:
    """:func:`init_gmm` in standardised space (the data's variance is 1)."""
    return GMM(
        log_weights=jnp.full((k,), -math.log(k), jnp.float32),
        means=_kmeanspp(key, z, w, k),
        variances=jnp.ones((k, z.shape[1]), jnp.float32),
        comp_scores=jnp.zeros((k,), jnp.float32),
    )


def _to_z(gmm: GMM, mu, sd) -> GMM:
    return gmm.replace(means=(gmm.means - mu) / sd, variances=gmm.variances / sd**2)


def _from_z(gmm: GMM, mu, sd) -> GMM:
    return gmm.replace(means=mu + gmm.means * sd, variances=gmm.variances * sd**2)


def _em_step(gmm: GMM, z, w, reg):
    """One EM iteration in standardised space, with dead components re-seeded."""
    k = gmm.n_components
    lj = _log_joint(gmm, z)
    lse = jax.nn.logsumexp(lj, axis=1)  # (N,) log p(z_n)
    rw = jnp.exp(lj - lse[:, None]) * w[:, None]  # (N, K) weighted responsibilities
    nk = jnp.sum(rw, axis=0)
    safe = jnp.maximum(nk, 1e-30)
    means = (rw.T @ z) / safe[:, None]
    variances = jnp.maximum((rw.T @ (z * z)) / safe[:, None] - means**2, reg)
    # Re-seed dead components at the worst-explained points of positive weight.
    n_pos = jnp.sum((w > 0).astype(jnp.int32))
    point_mass = 1.0 / n_pos.astype(jnp.float32)
    dead = nk < _DEAD_MASS * point_mass
    _, worst = jax.lax.top_k(jnp.where(w > 0, -lse, -jnp.inf), k)  # worst first
    rank = jnp.minimum(jnp.cumsum(dead.astype(jnp.int32)) - 1, n_pos - 1)
    seeds = z[worst[jnp.maximum(rank, 0)]]
    means = jnp.where(dead[:, None], seeds, means)
    variances = jnp.where(dead[:, None], jnp.maximum(1.0, reg), variances)
    nk = jnp.where(dead, point_mass, nk)
    return gmm.replace(log_weights=jnp.log(nk) - jnp.log(jnp.sum(nk)), means=means,
                       variances=variances)


# ---- public API ---------------------------------------------------------------------------
def init_gmm(key, x, k: int, valid=None, weights=None) -> GMM:
    """An initial mixture of ``k`` components on ``x`` (N, D): means at k rows seeded
    k-means++-style among the rows that count (``valid`` (N,) bool, and positive
    ``weights`` (N,) where given), variances the data's per-dimension variance, equal
    weights, zero scores."""
    x = jnp.asarray(x, jnp.float32)
    w = _point_weights(x.shape[0], weights, valid)
    _, mu, sd, z = _standardise(x, w)
    return _from_z(_init_z(key, z, w, k), mu, sd)


def fit(key, x, k: int, iters: int = 50, weights=None, valid=None, reg=1e-4,
        init: GMM | None = None) -> GMM:
    """EM fit of a ``k``-component diagonal mixture to ``x`` (N, D), ``iters`` iterations.

    ``weights`` (N,): per-point weights (weighted EM; scale-free). ``valid`` (N,) bool: the
    rows that count (invalid rows may hold anything). ``reg``: floor of every variance, as
    a fraction of the data's variance in that dimension. ``init``: a previous fit to warm
    start from (``key`` is then unused); otherwise :func:`init_gmm`. ``comp_scores`` are
    carried over from ``init`` (zeros otherwise): call :func:`with_scores` after fitting.
    Jittable with ``k`` and ``iters`` static.
    """
    x = jnp.asarray(x, jnp.float32)
    w = _point_weights(x.shape[0], weights, valid)
    _, mu, sd, z = _standardise(x, w)
    if init is None:
        gmm = _init_z(key, z, w, k)
    else:
        if init.means.shape != (k, x.shape[1]):
            raise ValueError(f"init has means of shape {init.means.shape}, "
                             f"expected {(k, x.shape[1])}")
        gmm = _to_z(init, mu, sd)
        gmm = gmm.replace(variances=jnp.maximum(gmm.variances, reg))
    reg = jnp.asarray(reg, jnp.float32)
    gmm = jax.lax.fori_loop(0, iters, lambda _, g: _em_step(g, z, w, reg), gmm)
    return _from_z(gmm, mu, sd)


def log_prob(gmm: GMM, x):
    """log p(x_n) under the mixture: (N, D) -> (N,)."""
    return jax.nn.logsumexp(_log_joint(gmm, jnp.asarray(x, jnp.float32)), axis=1)


def responsibilities(gmm: GMM, x):
    """p(k | x_n): (N, D) -> (N, K), rows summing to 1."""
    lj = _log_joint(gmm, jnp.asarray(x, jnp.float32))
    return jnp.exp(lj - jax.nn.logsumexp(lj, axis=1, keepdims=True))


def mean_log_prob(gmm: GMM, x, weights=None, valid=None):
    """The (weighted) average log-likelihood of the rows that count: what EM increases."""
    x = jnp.asarray(x, jnp.float32)
    w = _point_weights(x.shape[0], weights, valid)
    on = w > 0
    lp = log_prob(gmm, jnp.where(on[:, None], x, 0.0))
    return jnp.sum(jnp.where(on, w * lp, 0.0))


def with_scores(gmm: GMM, x, scores, valid=None) -> GMM:
    """``comp_scores`` set to each component's responsibility-weighted mean score over the
    valid rows of ``x`` (N, D). Negative or non-finite scores (an empty buffer slot's -inf)
    count as 0; a component that explains no valid row gets 0."""
    x = jnp.asarray(x, jnp.float32)
    ok = jnp.ones((x.shape[0],), bool) if valid is None else valid
    s = jnp.asarray(scores, jnp.float32)
    s = jnp.where(ok & jnp.isfinite(s), jnp.maximum(s, 0.0), 0.0)
    r = jnp.where(ok[:, None], responsibilities(gmm, jnp.where(ok[:, None], x, 0.0)), 0.0)
    mass = jnp.sum(r, axis=0)
    return gmm.replace(comp_scores=jnp.where(mass > 0, (s @ r) / jnp.maximum(mass, 1e-30),
                                             0.0))


def component_probs(gmm: GMM, uniform=0.2):
    """Probability of drawing each component: ``(1 - uniform) * comp_scores / sum +
    uniform / K``; when every score is 0 the mixture weights stand in for the scores."""
    k = gmm.n_components
    s = jnp.maximum(gmm.comp_scores, 0.0)
    total = jnp.sum(s)
    share = jnp.where(total > 0, s / jnp.maximum(total, 1e-30), jnp.exp(gmm.log_weights))
    return (1.0 - uniform) * share + uniform / k


def sample(key, gmm: GMM, n: int, uniform=0.2):
    """``n`` vectors (n, D): a component by :func:`component_probs`, then its Gaussian."""
    kc, kx = jax.random.split(key)
    comp = jax.random.categorical(kc, jnp.log(component_probs(gmm, uniform)), shape=(n,))
    eps = jax.random.normal(kx, (n, gmm.means.shape[1]), jnp.float32)
    return gmm.means[comp] + jnp.sqrt(gmm.variances[comp]) * eps
