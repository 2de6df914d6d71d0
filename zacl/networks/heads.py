"""Categorical action heads: sampling and log-probabilities of one or several heads, shared
by the learner, the zero-sum schemes (R-NaD's log-ratios) and evaluation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _categorical(key, logits):
    """Sample by inverse CDF (one uniform per agent): cheaper than Gumbel on CPU."""
    p = jax.nn.softmax(logits, axis=-1)
    u = jax.random.uniform(key, logits.shape[:-1] + (1,))
    a = jnp.sum((jnp.cumsum(p, axis=-1) < u).astype(jnp.int32), axis=-1)
    return jnp.minimum(a, logits.shape[-1] - 1)


def sample_heads(key, logits, dims):
    """Sample every action head; ``logits`` (..., sum(dims)). One head: actions (...),
    several: (..., heads)."""
    if len(dims) == 1:
        return _categorical(key, logits)
    parts = jnp.split(logits, np.cumsum(dims)[:-1], axis=-1)
    keys = jax.random.split(key, len(dims))
    return jnp.stack([_categorical(k, p) for k, p in zip(keys, parts, strict=True)], axis=-1)


def logp_heads(logits, actions, dims):
    """Log-probability of ``actions`` (summed over heads) and the policy entropy."""
    parts = [logits] if len(dims) == 1 else jnp.split(logits, np.cumsum(dims)[:-1], axis=-1)
    acts = [actions] if len(dims) == 1 else [actions[..., h] for h in range(len(dims))]
    logp, ent = 0.0, 0.0
    for p, a in zip(parts, acts, strict=True):
        lp = jax.nn.log_softmax(p)
        logp = logp + jnp.take_along_axis(lp, a[..., None], -1)[..., 0]
        ent = ent - jnp.sum(jnp.exp(lp) * lp, axis=-1)
    return logp, ent
