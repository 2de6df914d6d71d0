"""The uniform curriculum's state sampler: uniform over the valid state space, not rho_0."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from zacl.envs import make


@pytest.mark.parametrize("name", ["predator-prey", "predator-prey-sacl"])
def test_predator_prey_uniform_states(name):
    env = make(name)
    keys = jax.random.split(jax.random.PRNGKey(1), 20_000)
    st = jax.jit(jax.vmap(env.sample_uniform_state))(keys)
    assert np.asarray(jax.vmap(env.start_is_clear)(st)).all()
    for i in range(0, 20_000, 500):
        env.check_state(jax.tree.map(lambda x, i=i: x[i], st))  # speeds within their caps
    pos, vel = np.asarray(st.pos), np.asarray(st.vel)
    na = env.num_agents
    half = env.cfg.arena_size / 2
    # every agent over the whole arena (SACL's rho_0 keeps each team in one corner)
    for a in range(na):
        lim = half - env._size[a]
        for d in range(2):
            q = np.quantile(pos[:, a, d], [0.25, 0.5, 0.75]) / lim
            np.testing.assert_allclose(q, [-0.5, 0.0, 0.5], atol=0.06)
    # velocities uniform in the disc of each agent's maximum speed: P(|v| < max/2) = 1/4
    speed = np.linalg.norm(vel[:, :na], axis=-1) / env._max_speed[None, :na]
    np.testing.assert_allclose((speed < 0.5).mean(axis=0), 0.25, atol=0.02)
    assert (speed <= 1.0).all() and np.all(vel[:, na:] == 0)
    # and it is not rho_0, whose agents start at rest
    rho0 = jax.vmap(env.sample_initial_state)(keys[:100])
    assert np.all(np.asarray(rho0.vel) == 0)


@pytest.mark.parametrize("name", ["hide-and-seek", "hide-and-seek-ramp-use"])
def test_hide_and_seek_uniform_states(name):
    from zacl.envs.hide_and_seek import physics as ph

    env = make(name)
    keys = jax.random.split(jax.random.PRNGKey(2), 2000)
    st = jax.jit(jax.vmap(env.sample_uniform_state))(keys)
    for i in range(0, 2000, 100):
        env.check_state(jax.tree.map(lambda x, i=i: x[i], st))
    ap, op = np.asarray(st.agent_pos), np.asarray(st.obj_pos)

    def in_room(p):
        return (p[..., 0] > ph.ROOM_X0) & (p[..., 1] < ph.ROOM_Y1)

    nh = env.cfg.num_hiders
    # the room is a quarter of the floor: a uniform hider or object is in it 1/4 of the time
    # (rho_0 puts hiders and boxes always in it, ramps never); seekers start outside
    assert abs(in_room(ap[:, 0]).mean() - 0.25) < 0.05
    assert abs(in_room(op[:, -1]).mean() - 0.25) < 0.05
    assert not in_room(ap[:, nh]).any()
    assert np.ptp(np.asarray(st.obj_angle)[:, 0]) > 5.0  # boxes turned, not only axis-aligned


def test_envs_without_a_uniform_sampler_say_so():
    env = make("grid-pursuit")
    with pytest.raises(NotImplementedError, match="uniform"):
        env.sample_uniform_state(jax.random.PRNGKey(0))


@pytest.mark.parametrize("name", ["hide-and-seek", "hide-and-seek-ramp-use"])
def test_hide_and_seek_state_from_vector(name):
    """The gmm / goalgan proposals' map: a valid start's vector gives back its placement;
    any vector (noise, far off the floor) gives a valid start."""
    env = make(name)
    keys = jax.random.split(jax.random.PRNGKey(0), 16)
    states = jax.vmap(env.sample_uniform_state)(keys)
    back = jax.jit(jax.vmap(env.state_from_vector))(keys, jax.vmap(env.state_vector)(states))
    np.testing.assert_allclose(np.asarray(back.agent_pos), np.asarray(states.agent_pos),
                               atol=2e-3)
    np.testing.assert_allclose(np.asarray(back.obj_pos), np.asarray(states.obj_pos), atol=2e-3)
    noise = 10.0 * jax.random.normal(jax.random.PRNGKey(1), (16, env.state_vector_dim))
    made = jax.jit(jax.vmap(env.state_from_vector))(keys, noise)
    for i in range(16):
        env.check_state(jax.tree.map(lambda x, i=i: x[i], made))
