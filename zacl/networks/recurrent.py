"""Recurrent actors: a feed-forward trunk, an LSTM, then the action heads (paper Appendix B,
Table 3: entity attention, a dense layer, an LSTM of 256 units).

:class:`RecurrentActor` has the actor interface every zacl policy has:

- ``initial_carry(batch_shape)``: the zero hidden state of ``batch_shape`` (the obs's
  shape without its feature axis, i.e. ``(..., n_agents)``), a ``(c, h)`` pair of
  ``batch_shape + (lstm_size,)`` arrays;
- ``step(params, carry, obs, start) -> (carry, logits)``: one step. ``start`` (the obs's
  batch shape without the agent axis) marks the first step of an episode: there the
  carry is reset to zero *before* the step, so no memory crosses an episode boundary,
  whether the episode started from the default distribution or from the curriculum;
- ``unroll(params, carry, obs, start)``: the logits of a sequence (time on axis 0), the same
  resets applied, which is what the chunked PPO update backpropagates through.

The feed-forward actors (:class:`zacl.networks.mlp.Actor`,
:class:`zacl.networks.attention.EntityActor`) implement the same interface with an empty
carry ``()``, so rollouts, pools, R-NaD and evaluation run one code path for both.

The trunk is the MLP's hidden layers (``mlp_lstm``) or the entity-attention network up to
and including its dense layers (``attention_lstm``); the head has the same orthogonal
initialisation (scale 0.01) as the feed-forward actors.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from zacl.networks.attention import EntityNet, check_layout

_GAIN = float(np.sqrt(2))


def reset_carry(carry, start):
    """``carry`` with every entry where ``start`` is true set to zero; ``start`` has the
    carry's leading batch axes (it is broadcast over the rest)."""
    def one(x):
        s = jnp.reshape(start, start.shape + (1,) * (x.ndim - start.ndim))
        return jnp.where(s, jnp.zeros_like(x), x)

    return jax.tree.map(one, carry)


class _RecurrentNet(nn.Module):
    """trunk -> LSTM -> head; ``__call__(carry, x, ids) -> (carry, out)``."""

    trunk: str  # "mlp" | "attention"
    hidden: Sequence[int]
    lstm: int
    out: int
    layout: tuple = ()
    embed: int = 128
    heads: int = 4
    blocks: int = 1

    @nn.compact
    def __call__(self, carry, x, ids):
        if self.trunk == "attention":
            z = EntityNet(self.layout, 0, tuple(self.hidden), embed=self.embed,
                          heads=self.heads, blocks=self.blocks, has_self=True,
                          with_head=False, name="trunk")(x, ids)
        else:
            z = jnp.concatenate([x, ids], axis=-1)
            for j, h in enumerate(self.hidden):
                z = nn.relu(nn.Dense(h, kernel_init=nn.initializers.orthogonal(_GAIN),
                                     name=f"dense_{j}")(z))
        carry, z = nn.OptimizedLSTMCell(self.lstm, name="lstm")(carry, z)
        return carry, nn.Dense(self.out, kernel_init=nn.initializers.orthogonal(0.01),
                               name="head")(z)


class RecurrentActor:
    """A team's shared recurrent categorical policy (see the module docstring).

    ``trunk``: ``"mlp"`` or ``"attention"`` (which needs ``layout``, the env's
    ``entity_layout``); ``lstm_size``: the LSTM's units. Other arguments as
    :class:`zacl.networks.mlp.Actor` / :class:`zacl.networks.attention.EntityActor`.
    """

    recurrent = True

    def __init__(self, obs_dim: int, n_agents: int, num_actions, hidden: Sequence[int],
                 lstm_size: int, trunk: str = "mlp", layout=None, embed: int = 128,
                 heads: int = 4, blocks: int = 1):
        if trunk not in ("mlp", "attention"):
            raise ValueError(f"trunk must be 'mlp' or 'attention', got {trunk!r}")
        if lstm_size < 1:
            raise ValueError(f"lstm_size must be >= 1, got {lstm_size}")
        self.obs_dim, self.n_agents, self.num_actions = obs_dim, n_agents, num_actions
        self.lstm_size = int(lstm_size)
        out = int(np.sum(num_actions))
        lay = () if trunk == "mlp" else check_layout(layout, obs_dim, self_first=True,
                                                     what="actor")
        self.net = _RecurrentNet(trunk, tuple(hidden), self.lstm_size, out, lay, embed, heads,
                                 blocks)
        self._ids = jnp.eye(n_agents, dtype=jnp.float32)

    def initial_carry(self, batch_shape):
        z = jnp.zeros(tuple(batch_shape) + (self.lstm_size,), jnp.float32)
        return (z, z)

    def init(self, key):
        x = jnp.zeros((1, self.n_agents, self.obs_dim), jnp.float32)
        return self.net.init(key, self.initial_carry((1, self.n_agents)), x, self._ids[None])

    def step(self, params, carry, obs, start):
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"obs has {obs.shape[-1]} features, the actor expects "
                             f"{self.obs_dim}")
        ids = jnp.broadcast_to(self._ids, obs.shape[:-1] + (self.n_agents,))
        return self.net.apply(params, reset_carry(carry, start), obs, ids)

    def unroll(self, params, carry, obs, start):
        def body(c, xs):
            return self.step(params, c, *xs)

        return jax.lax.scan(body, carry, (obs, start))[1]

    def logits(self, params, obs):
        raise TypeError("a recurrent actor has no logits(params, obs): use step(params, carry, "
                        "obs, start) with the carry of its episode")
