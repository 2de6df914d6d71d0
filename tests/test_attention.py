"""Entity-attention actor and critic ensemble: shapes, invariances, gradients, errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.envs import make
from zacl.networks import EntityActor, EntityCriticEnsemble
from zacl.networks.attention import predator_prey_layouts

SMALL = dict(embed=16, heads=2)
HIDDEN = (16,)


@pytest.fixture(scope="module")
def env():
    return make("predator-prey")


@pytest.fixture(scope="module")
def layouts(env):
    return predator_prey_layouts(env)


@pytest.fixture(scope="module")
def actor(env, layouts):
    a = EntityActor(env.obs_dim, env.team_sizes[0], env.num_actions, HIDDEN, layouts[0], **SMALL)
    return a, a.init(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def critic(env, layouts):
    c = EntityCriticEnsemble(env.global_dim, 3, HIDDEN, layouts[1], **SMALL)
    return c, c.init(jax.random.PRNGKey(0))


def _obs(env, n_agents, batch=(), seed=1):
    return jax.random.normal(jax.random.PRNGKey(seed), batch + (n_agents, env.obs_dim))


def test_layouts_match_env(env, layouts):
    actor_layout, critic_layout = layouts
    assert actor_layout[0] == ("self", 1, 7)
    assert sum(c * f for _, c, f in actor_layout) == env.obs_dim
    assert sum(c * f for _, c, f in critic_layout) == env.global_dim


def test_actor_shapes_single_head(env, actor):
    a, p = actor
    assert a.logits(p, _obs(env, 3)).shape == (3, 5)
    assert a.logits(p, _obs(env, 3, (4, 2))).shape == (4, 2, 3, 5)


def test_actor_shapes_multi_head(env, layouts):
    a = EntityActor(env.obs_dim, 2, (3, 3, 2), HIDDEN, layouts[0], **SMALL)
    assert a.head_sizes == (3, 3, 2) and a.out_dim == 8
    p = a.init(jax.random.PRNGKey(0))
    out = a.logits(p, _obs(env, 2, (5,)))
    assert out.shape == (5, 2, 8)
    heads = jnp.split(out, np.cumsum(a.head_sizes)[:-1], axis=-1)
    assert [h.shape[-1] for h in heads] == [3, 3, 2]


def test_actor_agent_id_matters(env, actor):
    """The same observation for two agents gives different logits (the id one-hot)."""
    a, p = actor
    obs = jnp.broadcast_to(_obs(env, 1), (3, env.obs_dim))
    out = np.asarray(a.logits(p, obs))
    assert not np.allclose(out[0], out[1])


def _permute_block(x, layout, block, perm):
    """Permute the entities of ``block`` in the flat vectors ``x`` (..., dim)."""
    start = 0
    for name, count, feat in layout:
        if name == block:
            seg = x[..., start:start + count * feat].reshape(x.shape[:-1] + (count, feat))
            seg = seg[..., perm, :].reshape(x.shape[:-1] + (count * feat,))
            return x.at[..., start:start + count * feat].set(seg)
        start += count * feat
    raise KeyError(block)


@pytest.mark.parametrize("block,perm", [("agents", [2, 0, 1]), ("obstacles", [1, 0])])
def test_actor_permutation_invariance(env, layouts, actor, block, perm):
    a, p = actor
    obs = _obs(env, 3, (4,))
    permuted = _permute_block(obs, layouts[0], block, np.array(perm))
    assert not np.allclose(obs, permuted)
    np.testing.assert_allclose(a.logits(p, obs), a.logits(p, permuted), rtol=1e-5, atol=1e-6)


def test_actor_sees_other_entities(env, layouts, actor):
    """Changing another entity's features changes the output (it is not ignored)."""
    a, p = actor
    obs = _obs(env, 3)
    moved = obs.at[:, 7:14].add(1.0)  # first entity of the "agents" block
    assert not np.allclose(a.logits(p, obs), a.logits(p, moved))


def test_actor_mask_hides_entities(env, actor):
    a, p = actor
    obs = _obs(env, 3)
    mask = jnp.ones((3, a.num_entities), bool).at[:, 1].set(False)
    moved = obs.at[:, 7:14].add(5.0)  # the masked entity
    np.testing.assert_allclose(a.logits(p, obs, mask), a.logits(p, moved, mask),
                               rtol=1e-5, atol=1e-6)
    assert not np.allclose(a.logits(p, obs, mask), a.logits(p, obs))


def test_critic_shapes_and_members_differ(env, critic):
    c, p = critic
    g = jax.random.normal(jax.random.PRNGKey(2), (6, 4, env.global_dim))
    v = c.values(p, g)
    assert v.shape == (3, 6, 4)
    one = c.apply_one(jax.tree.map(lambda x: x[1], p), g)
    assert one.shape == (6, 4)
    np.testing.assert_allclose(v[1], one, rtol=1e-5, atol=1e-6)
    v = np.asarray(v)
    for i in range(3):
        for j in range(i + 1, 3):
            assert not np.allclose(v[i], v[j]), (i, j)


def test_critic_permutation_invariance(env, layouts, critic):
    c, p = critic
    g = jax.random.normal(jax.random.PRNGKey(3), (5, env.global_dim))
    permuted = _permute_block(g, layouts[1], "agents", np.array([3, 1, 0, 2]))
    np.testing.assert_allclose(c.values(p, g), c.values(p, permuted), rtol=1e-5, atol=1e-5)


def _nonzero_leaves(grads, prefix):
    return {k: float(sum(jnp.abs(x).sum() for x in jax.tree.leaves(v)))
            for k, v in grads["params"].items() if k.startswith(prefix)}


def test_gradients_reach_every_encoder(env, actor, critic):
    a, p = actor
    obs = _obs(env, 3, (4,))
    g = jax.grad(lambda q: jnp.sum(a.logits(q, obs) ** 2))(p)
    norms = _nonzero_leaves(g, "")
    assert set(k for k in norms if k.startswith("enc_")) == {"enc_self", "enc_agents",
                                                              "enc_obstacles"}
    assert all(v > 0 for v in norms.values()), norms

    c, cp = critic
    x = jax.random.normal(jax.random.PRNGKey(4), (4, env.global_dim))
    one = jax.tree.map(lambda q: q[0], cp)
    g = jax.grad(lambda q: jnp.sum(c.apply_one(q, x)))(one)
    norms = _nonzero_leaves(g, "")
    assert {"enc_agents", "enc_obstacles", "attn_0", "head"} <= set(norms)
    assert all(v > 0 for v in norms.values()), norms


def test_jit_and_vmap(env, actor, critic):
    a, p = actor
    obs = _obs(env, 3, (4,))
    direct = a.logits(p, obs)
    np.testing.assert_allclose(jax.jit(a.logits)(p, obs), direct, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(jax.vmap(a.logits, in_axes=(None, 0))(p, obs), direct,
                               rtol=1e-5, atol=1e-6)
    # vmapping over parameters (e.g. seeds) works too
    ps = jax.vmap(a.init)(jax.random.split(jax.random.PRNGKey(5), 2))
    assert jax.vmap(a.logits, in_axes=(0, None))(ps, obs).shape == (2, 4, 3, 5)
    c, cp = critic
    x = jax.random.normal(jax.random.PRNGKey(6), (4, env.global_dim))
    np.testing.assert_allclose(jax.jit(c.values)(cp, x), c.values(cp, x), rtol=1e-5, atol=1e-5)


def test_empty_block_is_allowed(layouts):
    layout = (("self", 1, 4), ("boxes", 0, 3), ("others", 2, 4))
    a = EntityActor(12, 2, 3, HIDDEN, layout, **SMALL)
    p = a.init(jax.random.PRNGKey(0))
    assert a.logits(p, jnp.ones((2, 12))).shape == (2, 3)


@pytest.mark.parametrize("layout,match", [
    ((("self", 1, 7), ("others", 2, 7)), "covers .* 21 features but the input has 42"),
    ((("self", 2, 7), ("others", 4, 7)), "first block .* count 1"),
    ((("self", 1, 7), ("self", 5, 7)), "unique"),
    ((("self", 1, 7), ("others", -1, 7)), "count >= 0"),
    ((), "empty"),
    ((("self", 1),), "triples"),
])
def test_bad_actor_layout_raises(env, layout, match):
    with pytest.raises(ValueError, match=match):
        EntityActor(env.obs_dim, 3, 5, HIDDEN, layout, **SMALL)


def test_bad_critic_layout_and_sizes_raise(env):
    with pytest.raises(ValueError, match="critic layout"):
        EntityCriticEnsemble(env.global_dim, 2, HIDDEN, (("agents", 4, 7),), **SMALL)
    with pytest.raises(ValueError, match="divisible"):
        EntityCriticEnsemble(env.global_dim, 2, HIDDEN, (("e", 6, 7),), embed=10, heads=4)
    with pytest.raises(ValueError, match="num_actions"):
        EntityActor(7, 1, (3, 0), HIDDEN, (("self", 1, 7),), **SMALL)
