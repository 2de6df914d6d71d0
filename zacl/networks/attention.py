"""Entity-attention actor and critic ensembles (Baker et al. 2020; ZACL paper Appendix B).

Drop-in alternatives to :class:`zacl.networks.mlp.Actor` and
:class:`zacl.networks.mlp.CriticEnsemble`: the same constructor arguments, ``init``,
``logits`` / ``apply_one`` / ``values`` methods and shapes, plus a ``layout`` that says how a
flat observation splits into entities.

A layout is a tuple of ``(name, count, feature_dim)`` blocks. The flat vector is the
concatenation of the blocks in order, block ``i`` holding ``count_i`` entities of
``feature_dim_i`` features each, so ``sum(count * feature_dim)`` must equal the input length.
For the actor the first block is the agent itself (count 1); for predator-prey that is
``(("self", 1, 7), ("agents", num_agents - 1, 7), ("obstacles", num_obstacles, 7))``
(:func:`predator_prey_layouts` builds it).

The network, per agent:

1. per-entity-type encoders: one dense layer (``embed`` units, ReLU) per block, shared by the
   entities of that block. The self block gets the agent-id one-hot appended (as the MLP
   actor does); with ``self_context`` (default) every other entity is encoded together with
   the agent's own features, as Baker et al. do, so relative positions are one layer away;
2. residual multi-head self-attention over all entity embeddings, self included, followed by
   a layer norm (``blocks`` such layers, default 1);
3. masked mean pooling over the entities;
4. concatenation with the self embedding, the ``hidden`` dense layers (ReLU) and the output
   head (orthogonal init, scale 0.01 for logits, 1.0 for values, like the MLPs).

The critic is the same without a self block: every block of the global-state layout is
encoded by its own encoder, attended over, pooled and fed to the dense layers; the ``m``
members have stacked parameters and are applied with ``jax.vmap``.

An optional boolean ``mask`` marks the entities an agent can see (``True`` = present); the
masked entities take no part in attention or pooling. The agent itself is always present.
Without a mask every entity is present.

These networks are feed-forward; :mod:`zacl.networks.recurrent` puts an LSTM between the
trunk (``with_head=False``) and the action heads.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from zacl.networks.mlp import FeedForwardPolicy, init_members

Layout = tuple[tuple[str, int, int], ...]


def check_layout(layout, in_dim: int, *, self_first: bool, what: str) -> Layout:
    """Validate ``layout`` against an input of length ``in_dim``; return it as a tuple."""
    try:
        blocks = tuple((str(n), int(c), int(f)) for n, c, f in layout)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what} layout must be a sequence of (name, count, feature_dim) "
                         f"triples, got {layout!r}") from e
    if not blocks:
        raise ValueError(f"{what} layout is empty")
    for name, count, feat in blocks:
        if count < 0 or feat < 1:
            raise ValueError(f"{what} layout block {name!r} needs count >= 0 and "
                             f"feature_dim >= 1, got count={count}, feature_dim={feat}")
    names = [b[0] for b in blocks]
    if len(set(names)) != len(names):
        raise ValueError(f"{what} layout block names must be unique, got {names}")
    if self_first and blocks[0][1] != 1:
        raise ValueError(f"{what} layout: the first block is the agent itself and must have "
                         f"count 1, got {blocks[0]}")
    if sum(c for _, c, _ in blocks) < 1:
        raise ValueError(f"{what} layout has no entities")
    total = sum(c * f for _, c, f in blocks)
    if total != in_dim:
        raise ValueError(f"{what} layout {blocks} covers sum(count * feature_dim) = {total} "
                         f"features but the input has {in_dim}")
    return blocks


def _split(x, layout: Layout):
    """(..., sum c*f) -> list of (..., c, f) arrays, one per block."""
    out, start = [], 0
    for _, count, feat in layout:
        stop = start + count * feat
        out.append(x[..., start:stop].reshape(x.shape[:-1] + (count, feat)))
        start = stop
    return out


_RELU_GAIN = float(np.sqrt(2))


def _dense(units, scale=_RELU_GAIN, name=None):
    return nn.Dense(units, kernel_init=nn.initializers.orthogonal(scale), name=name)


class EntityNet(nn.Module):
    """Entity encoders, residual self-attention, masked mean pooling, dense layers, head.

    ``__call__(x, extra_self, mask)``: ``x`` (..., sum c*f) flat entities; ``extra_self``
    (..., k) features appended to the self block (the agent id), or ``None``; ``mask``
    (..., num_entities) bool or ``None``. With ``has_self`` the first block is the self entity
    (its embedding is concatenated to the pooled vector and, with ``self_context``, fed to
    the other encoders). Returns (..., out).
    """

    layout: Layout
    out: int
    hidden: Sequence[int]
    embed: int = 128
    heads: int = 4
    blocks: int = 1
    has_self: bool = True
    self_context: bool = True
    out_scale: float = 1.0
    with_head: bool = True  # False: return the last dense layer's features (a trunk)

    @nn.compact
    def __call__(self, x, extra_self=None, mask=None):
        parts = _split(x, self.layout)
        batch = x.shape[:-1]
        tokens = []
        self_feat = None
        for i, ((name, count, _), p) in enumerate(zip(self.layout, parts, strict=True)):
            if count == 0:
                continue
            if self.has_self and i == 0:
                self_feat = p[..., 0, :]
                if extra_self is not None:
                    self_feat = jnp.concatenate([self_feat, extra_self], axis=-1)
                h = nn.relu(_dense(self.embed, name=f"enc_{name}")(self_feat))[..., None, :]
            else:
                if self.has_self and self.self_context:
                    ctx = jnp.broadcast_to(self_feat[..., None, :],
                                           batch + (count, self_feat.shape[-1]))
                    p = jnp.concatenate([p, ctx], axis=-1)
                h = nn.relu(_dense(self.embed, name=f"enc_{name}")(p))
            tokens.append(h)
        h = jnp.concatenate(tokens, axis=-2)  # (..., N, embed)
        n = h.shape[-2]
        present = _present(self.layout, mask, batch, n)
        attn_mask = nn.make_attention_mask(present, present)  # (..., 1, N, N)
        for b in range(self.blocks):
            a = nn.MultiHeadDotProductAttention(
                num_heads=self.heads, qkv_features=self.embed, out_features=self.embed,
                name=f"attn_{b}")(h, h, mask=attn_mask)
            h = nn.LayerNorm(name=f"norm_{b}")(h + a)
        w = present.astype(h.dtype)[..., None]
        pooled = jnp.sum(h * w, axis=-2) / jnp.maximum(jnp.sum(w, axis=-2), 1.0)
        z = jnp.concatenate([pooled, h[..., 0, :]], axis=-1) if self.has_self else pooled
        for j, units in enumerate(self.hidden):
            z = nn.relu(_dense(units, name=f"dense_{j}")(z))
        if not self.with_head:
            return z
        return _dense(self.out, self.out_scale, name="head")(z)


def _present(layout: Layout, mask, batch, n):
    """The (..., N) presence mask of the non-empty entities (all present if ``mask`` is None)."""
    if mask is None:
        return jnp.ones(batch + (n,), bool)
    mask = jnp.asarray(mask, bool)
    if mask.shape[-1] != n:
        raise ValueError(f"mask has {mask.shape[-1]} entities, the layout has {n}")
    return jnp.broadcast_to(mask, batch + (n,))


def _num_entities(layout: Layout) -> int:
    return sum(c for _, c, _ in layout)


class EntityActor(FeedForwardPolicy):
    """Entity-attention categorical policy shared by the ``n_agents`` agents of one team.

    ``num_actions`` is an int (one categorical head) or a tuple of head sizes (multi-discrete,
    e.g. hide-and-seek's x force, y force, torque, grab, lock): then ``logits`` returns the
    heads' logits concatenated on the last axis, ``sum(num_actions)`` wide, in head order
    (``self.head_sizes``; split them with
    ``jnp.split(logits, np.cumsum(head_sizes)[:-1], axis=-1)``). ``layout`` splits
    ``obs_dim`` into entities, the first block being the agent itself (count 1).
    """

    def __init__(self, obs_dim: int, n_agents: int, num_actions, hidden: Sequence[int],
                 layout, embed: int = 128, heads: int = 4, blocks: int = 1,
                 self_context: bool = True):
        self.obs_dim, self.n_agents, self.num_actions = obs_dim, n_agents, num_actions
        if isinstance(num_actions, int | np.integer):
            self.head_sizes = (int(num_actions),)
        else:
            self.head_sizes = tuple(int(a) for a in num_actions)
        if not self.head_sizes or min(self.head_sizes) < 1:
            raise ValueError(f"num_actions must be >= 1 (or a tuple of such), got {num_actions}")
        if embed % heads:
            raise ValueError(f"embed ({embed}) must be divisible by heads ({heads})")
        self.out_dim = sum(self.head_sizes)
        self.layout = check_layout(layout, obs_dim, self_first=True, what="actor")
        self.num_entities = _num_entities(self.layout)
        self.net = EntityNet(self.layout, self.out_dim, tuple(hidden), embed=embed, heads=heads,
                             blocks=blocks, has_self=True, self_context=self_context,
                             out_scale=0.01)
        self._ids = jnp.eye(n_agents, dtype=jnp.float32)

    def init(self, key):
        x = jnp.zeros((1, self.n_agents, self.obs_dim), jnp.float32)
        return self.net.init(key, x, self._ids[None])

    def logits(self, params, obs, mask=None):
        """``obs``: (..., n_agents, obs_dim) -> logits (..., n_agents, sum(head_sizes)).

        ``mask`` (optional): (..., n_agents, num_entities) bool, ``True`` where an entity is
        visible to that agent.
        """
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"obs has {obs.shape[-1]} features, the actor expects "
                             f"{self.obs_dim}")
        ids = jnp.broadcast_to(self._ids, obs.shape[:-1] + (self.n_agents,))
        return self.net.apply(params, obs, ids, mask)


class EntityCriticEnsemble:
    """``m`` entity-attention value networks on the global state, parameters stacked on axis 0.

    ``layout`` splits the ``in_dim`` global state into entities (no self block: e.g.
    ``(("agents", num_agents, 7), ("obstacles", num_obstacles, 7))`` for predator-prey).
    """

    def __init__(self, in_dim: int, m: int, hidden: Sequence[int], layout, embed: int = 128,
                 heads: int = 4, blocks: int = 1):
        self.in_dim, self.m = in_dim, m
        if embed % heads:
            raise ValueError(f"embed ({embed}) must be divisible by heads ({heads})")
        self.layout = check_layout(layout, in_dim, self_first=False, what="critic")
        self.num_entities = _num_entities(self.layout)
        self.net = EntityNet(self.layout, 1, tuple(hidden), embed=embed, heads=heads,
                             blocks=blocks, has_self=False, out_scale=1.0)

    def init(self, key):
        x = jnp.zeros((1, self.in_dim), jnp.float32)
        return init_members(lambda k: self.net.init(k, x), key, self.m)

    def apply_one(self, params, x, mask=None):
        """One member: (..., in_dim) -> (...). ``mask``: (..., num_entities) bool or None."""
        if x.shape[-1] != self.in_dim:
            raise ValueError(f"critic input has {x.shape[-1]} features, expected {self.in_dim}")
        return self.net.apply(params, x, None, mask)[..., 0]

    def values(self, params, x, mask=None):
        """All members: (..., in_dim) -> (m, ...)."""
        return jax.vmap(lambda p: self.apply_one(p, x, mask))(params)


def predator_prey_layouts(env) -> tuple[Layout, Layout]:
    """The (actor, critic) layouts of :class:`zacl.envs.predator_prey.PredatorPrey`.

    Each agent sees itself, the other agents, then the obstacles (7 features each); the
    global state lists every agent, then the obstacles.
    """
    na = env.num_agents
    nob = env.num_entities - na
    feat = env.obs_dim // env.num_entities
    actor = (("self", 1, feat), ("agents", na - 1, feat), ("obstacles", nob, feat))
    critic = (("agents", na, feat), ("obstacles", nob, feat))
    return actor, critic
