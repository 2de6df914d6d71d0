"""MLP actor (one per team, agent id one-hot in the input) and critic ensembles.

A critic ensemble is ``m`` independent MLPs whose parameters are stacked on a leading axis
and applied with ``jax.vmap``: each member has its own initialisation (its own key), and
the learner gives each its own optimiser state and minibatch permutation.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int
    out_scale: float = 1.0

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.Dense(h, kernel_init=nn.initializers.orthogonal(np.sqrt(2)))(x)
            x = nn.relu(x)
        return nn.Dense(self.out, kernel_init=nn.initializers.orthogonal(self.out_scale))(x)


class FeedForwardPolicy:
    """The recurrent interface (:mod:`zacl.networks.recurrent`) of a policy without memory:
    its carry is empty and every step is the plain forward pass ``logits(params, obs)``."""

    recurrent = False
    initial_carry = staticmethod(lambda batch_shape: ())

    def step(self, params, carry, obs, start):
        """``(carry, obs (..., n_agents, obs_dim), start (...)) -> (carry, logits)``."""
        return carry, self.logits(params, obs)

    def unroll(self, params, carry, obs, start):
        """Logits of a sequence ``obs`` (L, ..., n_agents, obs_dim) from ``carry``."""
        return self.logits(params, obs)


class Actor(FeedForwardPolicy):
    """Categorical policy shared by the ``n_agents`` agents of one team.

    ``num_actions`` is an int, or a tuple of head sizes for multi-discrete actions, in which
    case the logits of all heads come concatenated: (..., n_agents, sum(heads)).
    """

    def __init__(self, obs_dim: int, n_agents: int, num_actions, hidden: Sequence[int]):
        self.obs_dim, self.n_agents, self.num_actions = obs_dim, n_agents, num_actions
        out = int(np.sum(num_actions))
        self.net = MLP(tuple(hidden), out, out_scale=0.01)
        self._ids = jnp.eye(n_agents, dtype=jnp.float32)

    def init(self, key):
        x = jnp.zeros((1, self.obs_dim + self.n_agents), jnp.float32)
        return self.net.init(key, x)

    def logits(self, params, obs):
        """``obs``: (..., n_agents, obs_dim) -> logits (..., n_agents, num_actions)."""
        ids = jnp.broadcast_to(self._ids, obs.shape[:-1] + (self.n_agents,))
        return self.net.apply(params, jnp.concatenate([obs, ids], axis=-1))



def init_members(init, key, m: int):
    """``m`` members' parameters, ``init(k)`` for each of ``split(key, m)``, stacked on axis 0.

    One member at a time, not ``jax.vmap(init)``: vmapped, the orthogonal initialisers
    become batched QR factorisations, which jaxlib's LAPACK kernels spread over XLA:CPU's
    intra-op thread pool and then wait for on a pool thread. With several such kernels in
    flight on a 2-core machine every pool thread ends up waiting, and the program never
    returns (seen three times: all threads idle in ``lapack_sgeqrf_ffi`` /
    ``ParallelBatchMap``). The members' values are the same either way."""
    members = [init(k) for k in jax.random.split(key, m)]
    return jax.tree.map(lambda *x: jnp.stack(x), *members)


class CriticEnsemble:
    """``m`` value networks on the global state, parameters stacked on axis 0."""

    def __init__(self, in_dim: int, m: int, hidden: Sequence[int]):
        self.in_dim, self.m = in_dim, m
        self.net = MLP(tuple(hidden), 1, out_scale=1.0)

    def init(self, key):
        x = jnp.zeros((1, self.in_dim), jnp.float32)
        return init_members(lambda k: self.net.init(k, x), key, self.m)

    def apply_one(self, params, x):
        """One member: (..., in_dim) -> (...)."""
        return self.net.apply(params, x)[..., 0]

    def values(self, params, x):
        """All members: (..., in_dim) -> (m, ...)."""
        return jax.vmap(self.apply_one, in_axes=(0, None))(params, x)
