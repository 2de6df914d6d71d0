"""Generalised advantage estimation that keeps termination and truncation apart."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(rewards, values, next_values, terminated, truncated, gamma: float, lam: float):
    """Advantages and returns over a time-major rollout.

    ``values[t] = V(s_t)`` and ``next_values[t] = V(s'_t)``, the value of the state the
    transition actually reached (before any automatic reset). A terminated step does not
    bootstrap; a truncated step bootstraps on ``next_values`` but does not carry the
    advantage across the reset. All arrays are (T, ...) and broadcast together.

    Returns ``(advantages, returns)`` with ``returns = advantages + values``.
    """
    not_term = 1.0 - terminated.astype(values.dtype)
    not_done = 1.0 - jnp.logical_or(terminated, truncated).astype(values.dtype)
    deltas = rewards + gamma * not_term * next_values - values

    def back(carry, x):
        delta, nd = x
        adv = delta + gamma * lam * nd * carry
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(values[0]), (deltas, not_done), reverse=True)
    return adv, adv + values


def td_errors(rewards, values, next_values, terminated, gamma: float):
    """One-step TD errors ``r + gamma * (1 - term) * V(s') - V(s)``."""
    return rewards + gamma * (1.0 - terminated.astype(values.dtype)) * next_values - values
