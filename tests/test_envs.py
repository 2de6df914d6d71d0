"""Protocol conformance of every registered environment, plus predator-prey specifics.

The generic tests are parametrised over ``zacl.envs.registered()`` and use only the
:class:`~zacl.envs.base.TeamEnv` protocol, so a newly registered game is checked
automatically. Each environment's batched rollout is jitted once and shared.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.envs import InvalidStateError, PredatorPrey, StepResult, make, registered

NAMES = registered()
PP_NAMES = [n for n in NAMES if isinstance(make(n), PredatorPrey)]
BATCH = 16


# ---- helpers ------------------------------------------------------------------------------
def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def _assert_tree_equal(a, b):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(_leaves(a), _leaves(b), strict=True):
        assert x.shape == y.shape
        np.testing.assert_array_equal(x, y)


def _assert_tree_close(a, b, rtol=1e-6, atol=1e-6):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(_leaves(a), _leaves(b), strict=True):
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_allclose(x, y, rtol=rtol, atol=atol)


def _index(tree, *idx):
    return jax.tree.map(lambda x: np.asarray(x)[idx], tree)


def _action_shape(env):
    """``(num_agents,)`` for one action head, ``(num_agents, heads)`` for several."""
    dims = env.action_dims
    return (env.num_agents,) if len(dims) == 1 else (env.num_agents, len(dims))


def _zero_actions(env):
    return jnp.zeros(_action_shape(env), jnp.int32)


def _cyclic_actions(env):
    """Agent i takes action i (modulo each head's size) in every head."""
    dims = env.action_dims
    if len(dims) == 1:
        return jnp.arange(env.num_agents, dtype=jnp.int32) % env.num_actions
    i = jnp.arange(env.num_agents, dtype=jnp.int32)[:, None]
    return (i % jnp.asarray(dims, jnp.int32)).astype(jnp.int32)


def _step_at(env, t):
    """Rollout step ``t``, or the last one for a game whose rollout is shorter."""
    return min(t, 2 * env.horizon - 1)


@functools.cache
def _single_start(name):
    """Whether the game has one initial state (a matrix game): no per-key variety to test."""
    env = _env(name)
    vecs = [np.asarray(env.state_vector(env.sample_initial_state(jax.random.PRNGKey(k))))
            for k in range(8)]
    return all(np.array_equal(v, vecs[0]) for v in vecs)


@functools.cache
def _env(name, **kwargs):
    return make(name, **kwargs)


@functools.cache
def _jit_step(name):
    return jax.jit(_env(name).step)


@functools.cache
def _jit_step_env(name):
    return jax.jit(_env(name).step_env)


def _make_rollout_fn(env):
    """A jitted, vmapped rollout of ``2 * horizon`` random steps with automatic reset.

    Odd members of the batch act uniformly at random; even ones pick one preferred action
    per agent 80% of the time, so that (in games with walls) agents press on the walls.
    """
    steps = 2 * env.horizon

    def one(key, biased):
        k0, kr, ka, kp = jax.random.split(key, 4)
        s0 = env.sample_initial_state(k0)
        reset_state = env.sample_initial_state(kr)
        pref = env.random_actions(kp)

        def body(carry, k):
            state, ep_len = carry
            k_act, k_step, k_use = jax.random.split(k, 3)
            actions = env.random_actions(k_act)
            use = biased & (jax.random.uniform(k_use, (env.num_agents,)) < 0.8)
            use = use.reshape(use.shape + (1,) * (actions.ndim - 1))  # over every head
            actions = jnp.where(use, pref, actions)
            res = env.step(k_step, state, actions, reset_state)
            nxt, rew, term, trunc, _ = env.step_env(k_step, state, actions)
            ep_len = ep_len + 1
            out = {
                "state": state,
                "res": res,
                "next": nxt,
                "next_obs": env.observe(nxt),
                "next_global": env.global_state(nxt),
                "step_env_reward": rew,
                "step_env_term": term,
                "step_env_trunc": trunc,
                "ep_len": ep_len,
                "obs": env.observe(state),
                "global": env.global_state(state),
                "state_vector": env.state_vector(state),
            }
            ep_len = jnp.where(res.terminated | res.truncated, 0, ep_len)
            return (res.state, ep_len), out

        keys = jax.random.split(ka, steps)
        _, traj = jax.lax.scan(body, (s0, jnp.zeros((), jnp.int32)), keys)
        extra = {
            "reset_obs": env.observe(reset_state),
            "reset_global": env.global_state(reset_state),
        }
        return s0, reset_state, traj, extra

    biased = jnp.arange(BATCH) % 2 == 0
    return jax.jit(lambda keys: jax.vmap(one)(keys, biased))


@functools.cache
def _rollout(name):
    env = _env(name)
    fn = _make_rollout_fn(env)
    keys = jax.random.split(jax.random.PRNGKey(0), BATCH)
    return fn, keys, jax.device_get(fn(keys))


@pytest.fixture(params=NAMES)
def name(request):
    return request.param


@pytest.fixture(params=PP_NAMES)
def pp_name(request):
    return request.param


# ---- generic protocol ---------------------------------------------------------------------
def test_registry_lists_envs_and_rejects_unknown():
    assert "predator-prey" in NAMES and "predator-prey-sacl" in NAMES
    with pytest.raises(KeyError, match="predator-prey"):
        make("no-such-env")


def test_static_attributes(name):
    env = _env(name)
    assert len(env.team_sizes) == 2 and all(n >= 1 for n in env.team_sizes)
    assert env.num_agents == sum(env.team_sizes)
    s0, s1 = env.team_slices
    assert list(range(env.num_agents))[s0] == list(range(env.team_sizes[0]))
    assert list(range(env.num_agents))[s1] == list(range(env.team_sizes[0], env.num_agents))
    for attr in ("num_actions", "obs_dim", "global_dim", "state_vector_dim", "horizon"):
        value = getattr(env, attr)
        assert isinstance(value, int) and value >= 1, attr
    assert env.num_actions >= 2
    assert len(env.action_dims) >= 1 and all(int(d) >= 2 for d in env.action_dims)
    a = env.random_actions(jax.random.PRNGKey(0))
    assert a.shape == _action_shape(env) and jnp.issubdtype(a.dtype, jnp.integer)
    assert bool(jnp.all((a >= 0) & (a < jnp.asarray(env.action_dims))))
    assert len(env.team_names) == 2


def test_shapes_and_dtypes(name):
    env = _env(name)
    state = env.sample_initial_state(jax.random.PRNGKey(1))
    obs = env.observe(state)
    assert obs.shape == (env.num_agents, env.obs_dim)
    assert jnp.issubdtype(obs.dtype, jnp.floating)
    g = env.global_state(state)
    assert g.shape == (env.global_dim,) and jnp.issubdtype(g.dtype, jnp.floating)
    sv = env.state_vector(state)
    assert sv.shape == (env.state_vector_dim,) and jnp.issubdtype(sv.dtype, jnp.floating)

    # state_spec describes sample_initial_state exactly
    spec = env.state_spec()
    assert jax.tree.structure(spec) == jax.tree.structure(state)
    for want, leaf in zip(jax.tree.leaves(spec), jax.tree.leaves(state), strict=True):
        assert isinstance(want, jax.ShapeDtypeStruct)
        assert want.shape == leaf.shape and want.dtype == leaf.dtype

    actions = _zero_actions(env)
    res = _jit_step(name)(jax.random.PRNGKey(2), state, actions, state)
    assert isinstance(res, StepResult)
    assert res.obs.shape == (env.num_agents, env.obs_dim)
    assert res.reward.shape == (2,) and jnp.issubdtype(res.reward.dtype, jnp.floating)
    assert res.terminated.shape == () and res.terminated.dtype == jnp.bool_
    assert res.truncated.shape == () and res.truncated.dtype == jnp.bool_
    assert res.final_global.shape == (env.global_dim,)
    assert isinstance(res.info, dict)
    assert jax.tree.structure(res.state) == jax.tree.structure(state)

    nxt, rew, term, trunc, info = _jit_step_env(name)(jax.random.PRNGKey(2), state, actions)
    assert jax.tree.structure(nxt) == jax.tree.structure(state)
    assert rew.shape == (2,) and term.shape == () and trunc.shape == ()
    assert term.dtype == jnp.bool_ and trunc.dtype == jnp.bool_
    assert isinstance(info, dict)


def test_rollout_shapes(name):
    env = _env(name)
    _, _, (s0, _, traj, _) = _rollout(name)
    T = 2 * env.horizon
    res = traj["res"]
    assert res.obs.shape == (BATCH, T, env.num_agents, env.obs_dim)
    assert res.reward.shape == (BATCH, T, 2)
    assert res.terminated.shape == (BATCH, T) and res.terminated.dtype == np.bool_
    assert res.truncated.shape == (BATCH, T) and res.truncated.dtype == np.bool_
    assert res.final_global.shape == (BATCH, T, env.global_dim)
    assert traj["global"].shape == (BATCH, T, env.global_dim)
    assert traj["state_vector"].shape == (BATCH, T, env.state_vector_dim)
    for leaf in _leaves(traj):
        if np.issubdtype(leaf.dtype, np.floating):
            assert np.all(np.isfinite(leaf))
    # the batch really holds different environments (not every one like the first: a game
    # with few initial states, memory-cue's two cues, may repeat one in a pair)
    sv0 = traj["state_vector"][:, 0]
    assert _single_start(name) or not np.allclose(sv0, sv0[:1])


def test_rewards_zero_sum_every_step(name):
    _, _, (_, _, traj, _) = _rollout(name)
    reward = traj["res"].reward
    np.testing.assert_allclose(reward.sum(-1), 0.0, atol=1e-5)
    np.testing.assert_array_equal(reward, traj["step_env_reward"])


def test_terminated_truncated_kept_apart(name):
    env = _env(name)
    _, _, (_, _, traj, _) = _rollout(name)
    res = traj["res"]
    np.testing.assert_array_equal(res.terminated, traj["step_env_term"])
    np.testing.assert_array_equal(res.truncated, traj["step_env_trunc"])
    ep_len = traj["ep_len"]
    # no episode outlives the horizon, and a truncation happens exactly at the horizon
    assert ep_len.max() <= env.horizon
    assert np.all(ep_len[res.truncated] == env.horizon)
    done = res.terminated | res.truncated
    assert np.all(done[ep_len == env.horizon])
    assert done.any(axis=1).all()  # 2 * horizon steps: every env finished an episode


def test_predator_prey_truncates_exactly_at_horizon(pp_name):
    env = _env(pp_name)
    _, _, (_, _, traj, _) = _rollout(pp_name)
    res = traj["res"]
    assert not res.terminated.any()
    np.testing.assert_array_equal(res.truncated, traj["next"].t == env.horizon)
    steps = np.nonzero(res.truncated[0])[0]
    np.testing.assert_array_equal(steps, [env.horizon - 1, 2 * env.horizon - 1])
    assert np.all(res.truncated.sum(axis=1) == 2)
    assert traj["state"].t.max() == env.horizon - 1


def test_auto_reset_restarts_from_supplied_state(name):
    _, _, (s0, reset_state, traj, extra) = _rollout(name)
    res = traj["res"]
    done = res.terminated | res.truncated
    assert done.any()
    T = done.shape[1]
    bcast = jax.tree.map(
        lambda r: np.broadcast_to(r[:, None], (BATCH, T) + r.shape[1:]), reset_state
    )
    for out, nxt, rst in zip(
        _leaves(res.state), _leaves(traj["next"]), _leaves(bcast), strict=True
    ):
        np.testing.assert_array_equal(out[done], rst[done])
        np.testing.assert_array_equal(out[~done], nxt[~done])
    reset_obs = np.broadcast_to(extra["reset_obs"][:, None], res.obs.shape)
    np.testing.assert_array_equal(res.obs[done], reset_obs[done])
    np.testing.assert_array_equal(res.obs[~done], traj["next_obs"][~done])
    # the rollout continues from the returned state: the first state is s0, the state
    # entering the step after a reset is the supplied reset state
    _assert_tree_equal(_index(traj["state"], slice(None), 0), s0)
    for cur, out in zip(_leaves(traj["state"]), _leaves(res.state), strict=True):
        np.testing.assert_array_equal(cur[:, 1:], out[:, :-1])


def test_final_global_is_pre_reset(name):
    _, _, (_, _, traj, extra) = _rollout(name)
    res = traj["res"]
    done = res.terminated | res.truncated
    np.testing.assert_array_equal(res.final_global, traj["next_global"])
    # on a reset step it is *not* the critic input of the state the env restarted from
    reset_global = np.broadcast_to(extra["reset_global"][:, None], res.final_global.shape)
    for fg, rg in zip(res.final_global[done], reset_global[done], strict=True):
        assert not np.allclose(fg, rg)


def test_determinism_given_key(name):
    fn, keys, (s0, reset_state, traj, _) = _rollout(name)
    again = jax.device_get(fn(keys))
    _assert_tree_equal(again[2], traj)
    _assert_tree_equal(again[0], s0)
    env = _env(name)
    if _single_start(name):
        return
    other = jax.device_get(fn(jax.random.split(jax.random.PRNGKey(123), BATCH)))
    assert not np.array_equal(other[2]["state_vector"], traj["state_vector"])
    _assert_tree_equal(
        env.sample_initial_state(jax.random.PRNGKey(5)),
        env.sample_initial_state(jax.random.PRNGKey(5)),
    )
    a = env.sample_initial_state(jax.random.PRNGKey(5))
    b = env.sample_initial_state(jax.random.PRNGKey(6))
    assert not np.array_equal(env.state_vector(a), env.state_vector(b))


def test_jit_and_vmap_match_single_eager(name):
    env = _env(name)
    _, _, (_, reset_state, traj, _) = _rollout(name)
    t = _step_at(env, 7)
    states = jax.tree.map(jnp.asarray, _index(traj["state"], slice(None), t))
    reset_state = jax.tree.map(jnp.asarray, reset_state)
    keys = jax.random.split(jax.random.PRNGKey(9), BATCH)
    if len(env.action_dims) == 1:
        actions = jax.random.randint(
            jax.random.PRNGKey(10), (BATCH, env.num_agents), 0, env.num_actions
        )
    else:
        actions = jax.vmap(env.random_actions)(jax.random.split(jax.random.PRNGKey(10), BATCH))
    batched = jax.jit(jax.vmap(env.step))(keys, states, actions, reset_state)
    vobs = jax.jit(jax.vmap(env.observe))(states)
    vglobal = jax.vmap(env.global_state)(states)
    vsv = jax.vmap(env.state_vector)(states)
    vreset = jax.jit(jax.vmap(env.reset))(keys)
    vrts = jax.jit(jax.vmap(lambda s: env.reset_to_state(s, validate=False)))(states)
    for b in (0, BATCH - 1):
        s = jax.tree.map(jnp.asarray, _index(states, b))
        r = jax.tree.map(jnp.asarray, _index(reset_state, b))
        step = env.step if b == 0 else _jit_step(name)  # eager once, then jitted single
        single = step(keys[b], s, actions[b], r)
        for x, y in zip(_leaves(_index(batched, b)), _leaves(single), strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(vobs[b], env.observe(s), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(vglobal[b], env.global_state(s), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(vsv[b], env.state_vector(s), rtol=1e-6, atol=1e-6)
        obs0, st0 = env.reset(keys[b])
        # spawns scaled into boxes (predator-prey) or resolved by float projection passes
        # (hide-and-seek): batched and eager agree to ulps (XLA fuses multiply-adds)
        _assert_tree_close(_index(vreset[1], b), st0)
        np.testing.assert_allclose(vreset[0][b], obs0, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(vrts[0][b], env.observe(s), rtol=1e-6, atol=1e-6)
        _assert_tree_equal(_index(vrts[1], b), s)


def test_reset_matches_sample_initial_state(name):
    env = _env(name)
    key = jax.random.PRNGKey(11)
    obs, state = env.reset(key)
    _assert_tree_equal(state, env.sample_initial_state(key))
    np.testing.assert_array_equal(obs, env.observe(state))
    env.check_state(state)  # initial states are valid


def test_reset_to_state_round_trip(name):
    env = _env(name)
    _, _, (_, _, traj, _) = _rollout(name)
    t = _step_at(env, 11)
    state = _index(traj["state"], 3, t)  # a mid-episode state with velocities
    obs, out = env.reset_to_state(state)
    np.testing.assert_array_equal(obs, env.observe(state))
    _assert_tree_equal(out, state)
    np.testing.assert_array_equal(obs, traj["obs"][3, t])


def test_stepping_restored_state_matches_original(name):
    env = _env(name)
    _, _, (_, _, traj, _) = _rollout(name)
    original = jax.tree.map(jnp.asarray, _index(traj["state"], 2, _step_at(env, 13)))
    from_arrays = jax.tree.map(lambda x: np.asarray(x), original)
    leaves, treedef = jax.tree.flatten(original)
    from_lists = jax.tree.unflatten(treedef, [np.array(np.asarray(x).tolist()) for x in leaves])
    actions = _cyclic_actions(env)
    key = jax.random.PRNGKey(4)
    want = _jit_step(name)(key, original, actions, original)
    for restored in (from_arrays, from_lists):
        obs, restored = env.reset_to_state(restored)  # validates
        np.testing.assert_array_equal(obs, env.observe(original))
        got = _jit_step(name)(key, restored, actions, restored)
        for x, y in zip(_leaves(got), _leaves(want), strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)
    # and outside jit: the state reset_to_state handed back holds numpy arrays
    got = env.step(key, from_arrays, actions, from_arrays)
    for x, y in zip(_leaves(got), _leaves(want), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)


def test_episode_start_gives_a_valid_start(name):
    env = _env(name)
    if not hasattr(env, "episode_start"):
        pytest.skip("no episode_start hook")
    _, _, (_, _, traj, _) = _rollout(name)
    visited = jax.tree.map(jnp.asarray, _index(traj["state"], 0, env.horizon - 1))
    start = env.episode_start(visited)
    env.check_state(start)
    assert jax.tree.structure(start) == jax.tree.structure(visited)
    if isinstance(env, PredatorPrey):
        assert int(visited.t) == env.horizon - 1 and int(start.t) == 0
        np.testing.assert_array_equal(start.pos, visited.pos)
        np.testing.assert_array_equal(start.vel, visited.vel)


def test_invalid_states_refused_generic(name):
    env = _env(name)
    state = env.sample_initial_state(jax.random.PRNGKey(0))
    leaves, treedef = jax.tree.flatten(state)
    float_idx = [i for i, x in enumerate(leaves) if jnp.issubdtype(x.dtype, jnp.floating)]
    for which, value in ((0, np.nan), (-1, np.inf)):  # only games with float state fields
        if not float_idx:
            break
        bad = [np.array(x) for x in leaves]
        bad[float_idx[0]].reshape(-1)[which] = value
        with pytest.raises(InvalidStateError, match="NaN" if which == 0 else "inf"):
            env.reset_to_state(jax.tree.unflatten(treedef, bad))

    i = float_idx[0] if float_idx else 0
    bad = [np.array(x) for x in leaves]
    bad[i] = np.concatenate([bad[i][None], bad[i][None]])  # an extra leading axis
    with pytest.raises(InvalidStateError, match="shape"):
        env.reset_to_state(jax.tree.unflatten(treedef, bad))

    with pytest.raises(InvalidStateError, match="structure"):
        env.reset_to_state(tuple(leaves))

    env.reset_to_state(jax.tree.unflatten(treedef, [np.array(x) for x in leaves]))  # valid


# ---- predator-prey ------------------------------------------------------------------------
def _agent_sizes(env):
    cfg = env.cfg
    return np.array([cfg.predator_size] * cfg.num_predators + [cfg.prey_size] * cfg.num_prey)


def _pp_state(pos, vel=None, t=0):
    from zacl.envs.predator_prey import PPState

    pos = jnp.asarray(pos, jnp.float32)
    vel = jnp.zeros_like(pos) if vel is None else jnp.asarray(vel, jnp.float32)
    return PPState(pos=pos, vel=vel, t=jnp.asarray(t, jnp.int32))


def test_pp_default_layout():
    env = make("predator-prey")
    assert env.team_sizes == (3, 1)
    assert env.team_names == ("predator", "prey")
    assert env.num_agents == 4 and env.num_actions == 5
    assert env.horizon == 80 and env.cfg.arena_size == 2.0  # MPE's [-1, 1]^2
    # state vector: 6 entity positions and 4 agent velocities
    assert env.obs_dim == 7 * 6 and env.global_dim == 7 * 6 and env.state_vector_dim == 20
    assert env.cfg.valid_spawns and env.cfg.state_velocities
    assert env.cfg.hard_boundary and env.cfg.catch_reward == "any"


def test_pp_counts_are_parameters():
    env = make("predator-prey", num_predators=2, num_prey=2, num_obstacles=3)
    assert env.team_sizes == (2, 2) and env.num_agents == 4
    state = env.sample_initial_state(jax.random.PRNGKey(0))
    assert state.pos.shape == (7, 2) and state.vel.shape == (7, 2)
    assert env.obs_dim == 49 and env.global_dim == 49 and env.state_vector_dim == 22
    assert env.observe(state).shape == (4, 49)
    assert env.global_state(state).shape == (49,)
    assert env.state_vector(state).shape == (22,)
    assert make("predator-prey", num_obstacles=3, state_velocities=False).state_vector_dim == 14
    res = jax.jit(env.step)(jax.random.PRNGKey(1), state, jnp.array([1, 2, 3, 4]), state)
    assert res.obs.shape == (4, 49) and res.reward.shape == (2,)
    assert res.state.pos.shape == (7, 2)
    obs = np.asarray(env.observe(state))
    types = obs[:, 4:7]  # own type one-hot
    np.testing.assert_array_equal(types, [[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 0]])
    env.check_state(state)
    env0 = make("predator-prey", num_obstacles=0)
    assert env0.sample_initial_state(jax.random.PRNGKey(0)).pos.shape == (4, 2)
    with pytest.raises(ValueError):
        make("predator-prey", num_prey=0)


def test_pp_observation_self_first(pp_name):
    env = _env(pp_name)
    _, _, (_, _, traj, _) = _rollout(pp_name)
    state = _index(traj["state"], 1, 9)
    pos, vel = np.asarray(state.pos), np.asarray(state.vel)
    assert np.abs(vel[: env.num_agents]).max() > 0
    na, npd = env.num_agents, env.cfg.num_predators
    ne = pos.shape[0]

    def type_of(e):
        return [1, 0, 0] if e < npd else ([0, 1, 0] if e < na else [0, 0, 1])

    obs = np.asarray(env.observe(state)).reshape(na, ne, 7)
    for i in range(na):
        order = [i] + [j for j in range(na) if j != i] + list(range(na, ne))
        for k, e in enumerate(order):
            np.testing.assert_array_equal(obs[i, k, :2], pos[e])
            np.testing.assert_array_equal(obs[i, k, 2:4], vel[e])
            np.testing.assert_array_equal(obs[i, k, 4:], type_of(e))
    g = np.asarray(env.global_state(state)).reshape(ne, 7)
    np.testing.assert_array_equal(g[:, :2], pos)
    np.testing.assert_array_equal(g[:, 2:4], vel)
    np.testing.assert_array_equal(env.state_vector(state),
                                  np.concatenate([pos.reshape(-1), vel[:na].reshape(-1)]))


def test_pp_step_truncation_and_reset_direct(pp_name):
    env = _env(pp_name)
    step = _jit_step(pp_name)
    step_env = _jit_step_env(pp_name)
    start = env.sample_initial_state(jax.random.PRNGKey(20))
    reset_state = env.sample_initial_state(jax.random.PRNGKey(21))
    actions = jnp.array([2, 4, 1, 3][: env.num_agents] + [0] * (env.num_agents - 4))
    key = jax.random.PRNGKey(0)

    late = start.replace(t=jnp.asarray(env.horizon - 1, jnp.int32))
    res = step(key, late, actions, reset_state)
    nxt, rew, term, trunc, _ = step_env(key, late, actions)
    assert bool(res.truncated) and not bool(res.terminated)
    assert bool(trunc) and not bool(term) and int(nxt.t) == env.horizon
    _assert_tree_equal(res.state, reset_state)
    np.testing.assert_array_equal(res.obs, env.observe(reset_state))
    np.testing.assert_array_equal(res.final_global, env.global_state(nxt))
    assert not np.allclose(res.final_global, env.global_state(reset_state))
    np.testing.assert_array_equal(res.reward, rew)

    earlier = start.replace(t=jnp.asarray(env.horizon - 2, jnp.int32))
    res = step(key, earlier, actions, reset_state)
    nxt, *_ = step_env(key, earlier, actions)
    assert not bool(res.truncated) and not bool(res.terminated)
    assert int(res.state.t) == env.horizon - 1
    _assert_tree_equal(res.state, nxt)
    np.testing.assert_array_equal(res.obs, env.observe(nxt))
    np.testing.assert_allclose(res.state.pos, nxt.pos)


def test_pp_invalid_states(pp_name):
    env = _env(pp_name)
    half = env.cfg.arena_size / 2
    good = env.sample_initial_state(jax.random.PRNGKey(3))
    env.check_state(good)
    pos = np.array(good.pos)

    p = pos.copy()
    p[1, 0] = np.nan
    with pytest.raises(InvalidStateError, match=r"pos.*NaN|NaN.*pos"):
        env.reset_to_state(good.replace(pos=p))

    for value in (half + 0.1, -(half + 0.1), half - 0.5 * env.cfg.prey_size):
        p = pos.copy()
        p[env.num_agents - 1, 1] = value  # the last prey: outside, or its disc crosses a wall
        with pytest.raises(InvalidStateError, match="outside the arena"):
            env.reset_to_state(good.replace(pos=p))
        # the same state is fine without the hard boundary
        make(pp_name, hard_boundary=False).reset_to_state(good.replace(pos=p))

    with pytest.raises(InvalidStateError, match=r"pos.*shape|shape.*pos"):
        env.reset_to_state(good.replace(pos=pos[:-1]))
    with pytest.raises(InvalidStateError, match=r"pos.*shape|shape.*pos"):
        env.reset_to_state(good.replace(pos=np.concatenate([pos, pos[:, :1]], axis=1)))

    for t in (-1, env.horizon, env.horizon + 5):
        with pytest.raises(InvalidStateError, match="t="):
            env.reset_to_state(good.replace(t=np.int32(t)))
    env.reset_to_state(good.replace(t=np.int32(env.horizon - 1)))

    v = np.zeros_like(pos)
    v[0] = [env.cfg.predator_max_speed * 1.5, 0.0]
    with pytest.raises(InvalidStateError, match="speed"):
        env.reset_to_state(good.replace(vel=v))
    v = np.zeros_like(pos)
    v[-1] = [0.1, 0.0]  # an obstacle
    with pytest.raises(InvalidStateError, match="obstacle"):
        env.reset_to_state(good.replace(vel=v))


def test_pp_paper_spawns_inside_arena():
    env = make("predator-prey")
    states = jax.jit(jax.vmap(env.sample_initial_state))(
        jax.random.split(jax.random.PRNGKey(0), 512)
    )
    pos = np.asarray(states.pos)
    na = env.num_agents
    lim = env.cfg.arena_size / 2 - _agent_sizes(env)[:, None]
    assert np.all(np.abs(pos[:, :na]) <= lim + 1e-6)
    assert np.all(np.abs(pos[:, na:]) <= 0.9 * env.cfg.arena_size / 2 + 1e-6)
    assert np.all(np.asarray(states.vel) == 0) and np.all(np.asarray(states.t) == 0)
    # uniform: agents of both teams are found in every quadrant
    for a in range(na):
        q = np.sign(pos[:, a])
        assert len({tuple(x) for x in q}) == 4


def test_pp_sacl_variant():
    env = make("predator-prey-sacl")
    assert env.name == "predator-prey-sacl"
    assert env.cfg.arena_size == 4.0 and env.horizon == 200
    assert env.team_sizes == (3, 1)
    assert env.cfg.hard_boundary
    states = jax.jit(jax.vmap(env.sample_initial_state))(
        jax.random.split(jax.random.PRNGKey(0), 512)
    )
    pos = np.asarray(states.pos)
    npd, na = env.cfg.num_predators, env.num_agents
    half = 2.0
    pred, prey, obst = pos[:, :npd], pos[:, npd:na], pos[:, na:]
    # predators in the lower-left corner region, prey in the upper-right one
    assert np.all(pred <= -half / 2 + 1e-6) and np.all(pred >= -half + env.cfg.predator_size - 1e-6)
    assert np.all(prey >= half / 2 - 1e-6) and np.all(prey <= half - env.cfg.prey_size + 1e-6)
    assert pred.std(axis=0).min() > 0.1 and prey.std(axis=0).min() > 0.1  # spread, not a point
    assert np.all(np.abs(obst) <= half)
    for b in range(0, 512, 128):
        env.check_state(_index(states, b))
    # the paper variant's default spawns are different (centred, MPE's [-1, 1]^2 arena)
    paper = make("predator-prey").sample_initial_state(jax.random.PRNGKey(0))
    assert np.abs(np.asarray(paper.pos)).max() <= 1.0


def test_pp_hard_boundary_keeps_agents_inside(pp_name):
    env = _env(pp_name)
    na = env.num_agents
    lim = env.cfg.arena_size / 2 - _agent_sizes(env)[:, None]
    _, _, (_, _, traj, _) = _rollout(pp_name)  # 2 * horizon steps, half pressing on walls
    pos, vel = traj["next"].pos, traj["next"].vel  # before any automatic reset
    a_pos, a_vel = pos[:, :, :na], vel[:, :, :na]
    assert np.all(np.isfinite(a_pos)) and np.all(np.isfinite(a_vel))
    assert np.all(np.abs(a_pos) <= lim + 1e-6)
    at_wall = np.abs(a_pos) >= lim - 1e-6
    assert at_wall[::2].mean() > 0.05  # the walls were really pressed on
    steps = pos.shape[1]
    for b, t in ((0, steps - 1), (4, steps // 2), (15, 3)):
        env.check_state(_pp_state(pos[b, t], vel[b, t], 0))


def test_pp_without_hard_boundary_agents_leave_the_arena():
    """The counterpart of the containment test: the same walk escapes without walls."""
    env = make("predator-prey", hard_boundary=False)
    na = env.num_agents
    lim = env.cfg.arena_size / 2 - _agent_sizes(env)[:, None]
    s0 = env.sample_initial_state(jax.random.PRNGKey(0))
    actions = jnp.array([1, 2, 3, 4])  # each agent walks towards a different wall

    def body(state, _):
        nxt, *_ = env.step_env(jax.random.PRNGKey(0), state, actions)
        return nxt, nxt.pos

    _, pos = jax.jit(lambda s: jax.lax.scan(body, s, None, length=30))(s0)
    assert np.all(np.abs(np.asarray(pos[-1, :na])).max(axis=-1) > lim[:, 0] + 0.5)


def _catch_state(env, positions):
    ne = env.num_entities
    pos = np.zeros((ne, 2), np.float32)
    pos[: len(positions)] = positions
    far = [(-0.35, 0.35), (0.35, -0.35), (-0.35, -0.35)]
    pos[env.num_agents :] = far[: ne - env.num_agents]
    return _pp_state(pos)


@pytest.mark.parametrize(
    "num_prey, agents, any_catches, count_catches",
    [
        # prey at the origin; predators 0 and 1 touch it, predator 2 is far away
        (1, [(0.1, 0.0), (-0.1, 0.0), (0.4, 0.4), (0.0, 0.0)], 1, 2),
        # nobody touches
        (1, [(0.2, 0.0), (-0.2, 0.0), (0.4, 0.4), (0.0, 0.0)], 0, 0),
        # one predator touches both prey; another touches the second prey as well
        (2, [(0.0, 0.0), (0.0, 0.22), (0.4, 0.4), (0.1, 0.0), (0.0, 0.12)], 2, 3),
    ],
)
def test_pp_catch_reward_any_vs_count(num_prey, agents, any_catches, count_catches):
    for mode, catches in (("any", any_catches), ("count", count_catches)):
        env = make("predator-prey", num_prey=num_prey, catch_reward=mode, num_obstacles=2)
        state = _catch_state(env, agents)
        env.check_state(state)
        actions = jnp.zeros((env.num_agents,), jnp.int32)  # idle, zero velocity: no motion
        nxt, reward, *_, info = env.step_env(jax.random.PRNGKey(0), state, actions)
        np.testing.assert_allclose(nxt.pos, state.pos)
        assert int(info["catches"]) == catches, mode
        np.testing.assert_array_equal(reward, [10.0 * catches, -10.0 * catches])


def test_pp_reward_scale_and_contact_is_on_new_positions():
    env = make("predator-prey", reward_scale=2.5, catch_reward="count")
    # predator 0 moves into the prey during the step (position uses the old velocity)
    state = _pp_state(
        [(0.2, 0.0), (-0.4, 0.1), (0.4, 0.4), (0.0, 0.0), (-0.35, 0.35), (0.35, -0.35)],
        vel=[(-1.0, 0.0), (0, 0), (0, 0), (0, 0), (0, 0), (0, 0)],
    )
    actions = jnp.zeros((4,), jnp.int32)
    nxt, reward, *_ = env.step_env(jax.random.PRNGKey(0), state, actions)
    np.testing.assert_allclose(nxt.pos[0], [0.1, 0.0], atol=1e-6)
    np.testing.assert_array_equal(reward, [2.5, -2.5])


def test_pp_rejects_bad_config():
    with pytest.raises(ValueError):
        make("predator-prey", catch_reward="sometimes")
    with pytest.raises(ValueError):
        make("predator-prey", layout="spiral")
    with pytest.raises(ValueError):
        make("predator-prey", horizon=0)


def test_pp_coincident_agents_stay_finite(pp_name):
    """Two same-size agents clipped into the same corner share one position exactly.

    The hard boundary maps a whole region onto the corner point, so this state is reached
    by the environment itself (random rollouts hit it); stepping from it must stay finite.
    """
    env = _env(pp_name)
    lim = env.cfg.arena_size / 2 - env.cfg.predator_size
    pos = np.array(env.sample_initial_state(jax.random.PRNGKey(0)).pos)
    pos[0] = pos[1] = (-lim, lim)
    state = _pp_state(pos)
    env.check_state(state)  # accepted as a valid state
    actions = jnp.array([1, 4] + [0] * (env.num_agents - 2))
    nxt, reward, *_ = _jit_step_env(pp_name)(jax.random.PRNGKey(0), state, actions)
    assert np.all(np.isfinite(np.asarray(nxt.pos))), nxt.pos
    assert np.all(np.isfinite(np.asarray(nxt.vel))), nxt.vel
    assert np.all(np.isfinite(np.asarray(reward)))


@pytest.mark.parametrize("axis, sign", [(0, -1), (0, 1), (1, -1), (1, 1)])
def test_pp_hard_boundary_zeroes_outward_velocity_at_wall(axis, sign):
    """An agent resting on a wall and pushing outwards keeps no outward velocity."""
    env = make("predator-prey", num_obstacles=0)
    lim = env.cfg.arena_size / 2 - env.cfg.predator_size
    pos = np.array([(0.0, 0.0), (0.0, 0.0), (0.2, 0.0), (-0.2, 0.0)], np.float32)
    pos[0, axis] = sign * lim
    pos[0, 1 - axis] = 0.1 * sign  # clear of the others: no contact force
    state = _pp_state(pos)
    env.check_state(state)
    push = {(0, -1): 1, (0, 1): 2, (1, -1): 3, (1, 1): 4}[(axis, sign)]
    actions = jnp.array([push, 0, 0, 0])
    step = jax.jit(env.step_env)
    for k in range(4):
        state, *_ = step(jax.random.PRNGKey(0), state, actions)
        p, v = np.asarray(state.pos[0]), np.asarray(state.vel[0])
        np.testing.assert_allclose(p[axis], sign * lim, atol=1e-6)
        assert v[axis] * sign <= 0, f"step {k + 1}: pos {p}, outward velocity {v}"


@pytest.mark.parametrize("name", ["predator-prey", "predator-prey-sacl"])
def test_pp_spawns_are_valid(name):
    """No agent overlaps an obstacle or another agent at the start, so no prey starts
    caught; without ``valid_spawns`` the independent draws do overlap (the sampler matters)."""
    def overlaps(env, states):
        pos = np.asarray(states.pos)
        na = env.num_agents
        size = np.concatenate([_agent_sizes(env), np.full(env.cfg.num_obstacles,
                                                          env.cfg.obstacle_size)])
        d = np.linalg.norm(pos[:, :na, None] - pos[:, None], axis=-1)
        clash = d <= size[:na, None] + size[None]
        clash[:, np.arange(na), np.arange(na)] = False
        return clash.any(axis=(1, 2))

    keys = jax.random.split(jax.random.PRNGKey(3), 20000)
    env = make(name)
    states = jax.jit(jax.vmap(env.sample_initial_state))(keys)
    assert not overlaps(env, states).any()
    assert bool(jnp.all(jax.vmap(env.start_is_clear)(states)))
    for b in range(0, 20000, 4000):
        env.check_state(_index(states, b))
    old = make(name, valid_spawns=False)
    assert overlaps(old, jax.jit(jax.vmap(old.sample_initial_state))(keys)).mean() > 0.1
    # spread over the arena as before: every agent is found in every quadrant (uniform)
    if name == "predator-prey":
        pos = np.asarray(states.pos)
        for a in range(env.num_agents):
            assert len({tuple(x) for x in np.sign(pos[:, a])}) == 4


def test_pp_legacy_kwargs_rebuild_v01():
    """Run directories of zacl 0.1 rebuild their env: side-1 arena, old sampler, positions."""
    env = make("predator-prey", **make("predator-prey").legacy_kwargs())
    assert env.cfg.arena_size == 1.0 and env.state_vector_dim == 12
    s = env.sample_initial_state(jax.random.PRNGKey(0))
    assert np.abs(np.asarray(s.pos)).max() <= 0.5
    assert make("predator-prey-sacl").legacy_kwargs() == {"valid_spawns": False,
                                                          "state_velocities": False}


@pytest.mark.parametrize("name,module,flag", [
    ("predator-prey", "zacl.envs.predator_prey", "CONTACT_BARRIER"),
    ("hide-and-seek", "zacl.envs.hide_and_seek.env", "TRIG_BARRIER")])
def test_the_physics_barriers_leave_the_step_as_it_was(name, module, flag, monkeypatch):
    """The optimisation barriers that keep jax 0.12 from recomputing shared terms per output
    element (docs/design.md, "Python 3.12 and jax 0.12"): one step from states along random
    rollouts, with and without. Bit-identical on jax 0.10; hide-and-seek's may move by an
    ulp on jax 0.12, whose results are that far from 0.10's anyway."""
    import importlib

    mod = importlib.import_module(module)
    env = make(name)
    key = jax.random.PRNGKey(3)

    def body(s, k):
        ks = jax.random.split(k, s.t.shape[0])
        s2 = jax.vmap(env.step_env)(ks, s, jax.vmap(env.random_actions)(ks))[0]
        return s2, s2

    s0 = jax.vmap(env.sample_initial_state)(jax.random.split(key, 32))
    states = jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(key, 20)))(s0)[1]
    states = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), states)
    keys = jax.random.split(jax.random.PRNGKey(9), states.t.shape[0])
    actions = jax.vmap(env.random_actions)(keys)
    outs = []
    for on in (True, False):
        monkeypatch.setattr(mod, flag, on)
        e = make(name)  # traced anew
        outs.append(jax.tree.leaves(jax.jit(jax.vmap(e.step_env))(keys, states, actions)[:2]))
    exact = name == "predator-prey" or tuple(map(int, jax.__version__.split(".")[:2])) < (0, 11)
    for x, y in zip(*outs, strict=True):
        if exact:
            assert np.array_equal(np.asarray(x), np.asarray(y))
        else:
            np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64),
                                       rtol=1e-5, atol=1e-5)


def test_take_rows_is_the_gather_it_replaces():
    """``take_rows`` (static slices in place of a gather, for the envs' observations) gives
    exactly ``x[order]``: runs, single indices, descending and repeated indices, and the
    orders the envs use, jitted and vmapped."""
    from zacl.envs.base import take_rows

    x = jnp.arange(7 * 3 * 2, dtype=jnp.float32).reshape(7, 3, 2)
    orders = [np.array([[0, 1, 2, 3]]), np.array([[3, 0, 1, 2], [1, 0, 2, 3]]),
              np.array([[6, 5, 4, 0, 0, 2]]), np.array([2, 3, 4, 6]),
              make("predator-prey")._obs_order, make("grid-pursuit")._obs_order,
              make("hide-and-seek")._obs_order]
    for order in orders:
        np.testing.assert_array_equal(np.asarray(take_rows(x, order)), np.asarray(x[order]))
    xs = jnp.stack([x, x + 100.0])
    order = make("predator-prey")._obs_order
    got = jax.jit(jax.vmap(lambda v: take_rows(v, order)))(xs)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(xs[:, order]))
