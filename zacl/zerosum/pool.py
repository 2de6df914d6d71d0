"""Opponent pools: fixed-capacity stacked policy parameters, sampled per environment group.

A pool is a pytree (:class:`OpponentPool`) plus pure functions, like the state buffer. It
holds up to ``capacity`` actor parameter sets of one team, stacked on a leading axis, with

- ``valid`` (P,): which slots hold a policy;
- ``weights`` (P,): a fixed sampling distribution over slots (PSRO's meta-strategy, or the
  frozen mixture an exploitability run plays against); unused by FSP and PFSP;
- ``winrate`` (P,): the learner's estimated win rate ``x`` against each slot, an
  exponential moving average of its normalised episodic return (PFSP);
- ``next``: the slot the next snapshot overwrites (a ring: the oldest goes first), or for
  a reservoir the number of policies offered so far (see :func:`add`).

Sampling modes (static strings):

- ``uniform``  every valid slot equally likely (FSP);
- ``pfsp``     proportional to ``(1 - x)^2`` (prioritised FSP's ``f_hard``), mixed with
  ``pfsp_uniform`` of the uniform distribution so no opponent is ever starved;
- ``weights``  proportional to ``weights`` (PSRO, frozen mixtures).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

MODES = ("uniform", "pfsp", "weights")


@struct.dataclass
class OpponentPool:
    params: object  # actor parameter pytree, every leaf with leading axis P
    valid: jax.Array  # (P,) bool
    weights: jax.Array  # (P,) float, fixed sampling weights (mode "weights")
    winrate: jax.Array  # (P,) float in [0, 1], the learner's estimated win rate
    next: jax.Array  # () int32, ring position of the next snapshot

    @property
    def capacity(self) -> int:
        return self.valid.shape[0]

    @property
    def size(self):
        return jnp.sum(self.valid.astype(jnp.int32))


def init_pool(params, capacity: int) -> OpponentPool:
    """A pool whose first slot holds ``params`` (e.g. the initial policy)."""
    if capacity < 1:
        raise ValueError(f"pool capacity must be >= 1, got {capacity}")
    stacked = jax.tree.map(
        lambda x: jnp.zeros((capacity,) + x.shape, x.dtype).at[0].set(x), params)
    return OpponentPool(
        params=stacked,
        valid=jnp.zeros((capacity,), bool).at[0].set(True),
        weights=jnp.zeros((capacity,), jnp.float32).at[0].set(1.0),
        winrate=jnp.full((capacity,), 0.5, jnp.float32),
        next=jnp.ones((), jnp.int32) % capacity,
    )


def from_stack(params, weights) -> OpponentPool:
    """A frozen pool of the ``P`` stacked policies ``params`` with sampling ``weights``."""
    w = jnp.asarray(weights, jnp.float32)
    p = w.shape[0]
    return OpponentPool(params=params, valid=w > 0, weights=w,
                        winrate=jnp.full((p,), 0.5, jnp.float32), next=jnp.zeros((), jnp.int32))


def add(pool: OpponentPool, params, do=True, key=None) -> OpponentPool:
    """Store ``params`` (when ``do``; traced is fine).

    Without ``key`` the pool is a ring: the snapshot overwrites slot ``next``, the oldest.
    With ``key`` it is a reservoir (Vitter's algorithm R): ``next`` counts the policies
    offered so far, and once the pool is full a new one replaces a uniformly drawn slot
    with probability ``capacity / offered``, so the pool stays a uniform sample of the whole
    history (the average policy of fictitious play), not of its recent past.
    """
    cap = pool.capacity
    if key is None:
        slot, write = pool.next, jnp.asarray(do)
        nxt = jnp.where(do, (slot + 1) % cap, slot)
    else:
        n = pool.next  # offered so far (the initial policy counts)
        j = jax.random.randint(key, (), 0, jnp.maximum(n + 1, 1))
        slot = jnp.where(n < cap, n, j)
        write = jnp.asarray(do) & ((n < cap) | (j < cap))
        slot = jnp.clip(slot, 0, cap - 1)
        nxt = jnp.where(do, n + 1, n)
    new_params = jax.tree.map(
        lambda s, x: s.at[slot].set(jnp.where(write, x, s[slot])), pool.params, params)
    return pool.replace(
        params=new_params,
        valid=pool.valid.at[slot].set(pool.valid[slot] | write),
        winrate=pool.winrate.at[slot].set(jnp.where(write, 0.5, pool.winrate[slot])),
        next=nxt.astype(jnp.int32),
    )


def probabilities(pool: OpponentPool, mode: str, pfsp_uniform: float = 0.1):
    """The distribution (P,) over slots that :func:`sample` draws from."""
    if mode not in MODES:
        raise ValueError(f"unknown pool sampling mode {mode!r} (choose from {MODES})")
    valid = pool.valid.astype(jnp.float32)
    uniform = valid / jnp.maximum(valid.sum(), 1.0)
    if mode == "uniform":
        return uniform
    if mode == "pfsp":
        hard = valid * (1.0 - pool.winrate) ** 2
        total = hard.sum()
        hard = jnp.where(total > 0, hard / jnp.maximum(total, 1e-12), uniform)
        return (1.0 - pfsp_uniform) * hard + pfsp_uniform * uniform
    w = jnp.where(pool.valid, jnp.maximum(pool.weights, 0.0), 0.0)
    total = w.sum()
    return jnp.where(total > 0, w / jnp.maximum(total, 1e-12), uniform)


def sample(pool: OpponentPool, key, n: int, mode: str, pfsp_uniform: float = 0.1):
    """``n`` slot indices drawn independently from :func:`probabilities`."""
    p = probabilities(pool, mode, pfsp_uniform)
    return jax.random.choice(key, pool.capacity, (n,), p=p)


def gather(pool: OpponentPool, idx):
    """Parameters of slots ``idx`` (n,): every leaf gets leading axis n."""
    return jax.tree.map(lambda x: x[idx], pool.params)


def update_winrate(pool: OpponentPool, idx, x, rate: float = 0.1, mask=None) -> OpponentPool:
    """Move the win-rate estimate of slots ``idx`` (n,) towards observed ``x`` (n,) in [0, 1].

    Observations with ``mask`` False are ignored. Repeated indices are averaged first, so
    the update per slot is one EMA step towards the mean of its observations in this batch.
    """
    w = jnp.ones(idx.shape) if mask is None else mask.astype(jnp.float32)
    p = pool.capacity
    counts = jnp.zeros((p,)).at[idx].add(w)
    sums = jnp.zeros((p,)).at[idx].add(w * x)
    seen = counts > 0
    mean = sums / jnp.maximum(counts, 1e-12)
    new = jnp.where(seen, (1 - rate) * pool.winrate + rate * mean, pool.winrate)
    return pool.replace(winrate=new)
