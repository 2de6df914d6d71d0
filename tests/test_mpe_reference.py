"""Physics agreement of zacl's predator-prey with mpe2's ``simple_tag`` (the reference).

With zacl's paper-only differences switched off (no hard boundary, simple_tag's per-pair
catch reward, simple_tag's spawn square of side 2), one zacl step must reproduce one
``World.step()`` of ``mpe2.simple_tag_v4`` from the same state under the same discrete
actions: positions and velocities to 1e-4, and the rewards exactly once simple_tag's
boundary penalty for the prey (which zacl does not have) is removed.

The mpe2 side runs in float64 numpy; states are rounded to float32 first so both sides
start from identical numbers.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

simple_tag_v4 = pytest.importorskip("mpe2.simple_tag_v4")

from zacl.envs import make  # noqa: E402
from zacl.envs.predator_prey import ACTION_DIRECTIONS, PPState  # noqa: E402

ATOL = 1e-4
NUM_STEPS = 300
# (num_adversaries, num_good, num_obstacles): simple_tag's default, and a larger variant
CONFIGS = [(3, 1, 2), (2, 2, 3)]


# ---- the reference side -------------------------------------------------------------------
def _mpe_env(num_adv, num_good, num_obs, parallel=False):
    kwargs = dict(
        num_good=num_good,
        num_adversaries=num_adv,
        num_obstacles=num_obs,
        max_cycles=10**6,
        continuous_actions=False,
    )
    return simple_tag_v4.parallel_env(**kwargs) if parallel else simple_tag_v4.env(**kwargs)


def _set_action(world, agent, a):
    """What ``SimpleEnv._set_action`` does for a silent, movable agent and a discrete action."""
    u = np.zeros(world.dim_p)
    if a == 1:
        u[0] = -1.0
    if a == 2:
        u[0] = +1.0
    if a == 3:
        u[1] = -1.0
    if a == 4:
        u[1] = +1.0
    agent.action.u = u * (agent.accel if agent.accel is not None else 5.0)
    agent.action.c = np.zeros(world.dim_c)


def _inject(world, pos, vel):
    for e, entity in enumerate(world.entities):
        entity.state.p_pos = np.array(pos[e], dtype=np.float64)  # copies: mpe2 updates in place
        entity.state.p_vel = np.array(vel[e], dtype=np.float64)


def _read(world):
    pos = np.array([e.state.p_pos for e in world.entities], dtype=np.float64)
    vel = np.array([e.state.p_vel for e in world.entities], dtype=np.float64)
    return pos, vel


def _bound_penalty(pos):
    """simple_tag's penalty for a good agent at ``pos`` (the ``bound`` in ``agent_reward``)."""

    def bound(x):
        if x < 0.9:
            return 0
        if x < 1.0:
            return (x - 0.9) * 10
        return min(np.exp(2 * x - 2), 10)

    return sum(bound(abs(pos[p])) for p in range(2))


def _mpe_step(world, scenario, pos, vel, actions):
    _inject(world, pos, vel)
    for agent, a in zip(world.agents, actions, strict=True):
        _set_action(world, agent, int(a))
    world.step()
    rewards = np.array([scenario.reward(agent, world) for agent in world.agents], np.float64)
    return (*_read(world), rewards)


# ---- the zacl side ------------------------------------------------------------------------
@functools.cache
def _zacl(num_adv, num_good, num_obs):
    env = make(
        "predator-prey",
        hard_boundary=False,
        catch_reward="count",
        arena_size=2.0,
        num_predators=num_adv,
        num_prey=num_good,
        num_obstacles=num_obs,
    )

    def one(pos, vel, actions):
        state = PPState(pos=pos, vel=vel, t=jnp.zeros((), jnp.int32))
        nxt, reward, *_ = env.step_env(jax.random.PRNGKey(0), state, actions)
        return nxt.pos, nxt.vel, reward

    batched = jax.jit(jax.vmap(one))

    def step(pos, vel, actions):
        """Batched zacl step; inputs are padded to NUM_STEPS so one compilation serves all."""
        n = len(pos)
        pad = NUM_STEPS - n
        args = [np.concatenate([x, np.repeat(x[:1], pad, axis=0)]) for x in (pos, vel, actions)]
        out = jax.device_get(
            batched(
                jnp.asarray(args[0], jnp.float32),
                jnp.asarray(args[1], jnp.float32),
                jnp.asarray(args[2], jnp.int32),
            )
        )
        return tuple(np.asarray(x)[:n] for x in out)

    return env, step


def _round32(x):
    return np.asarray(x, np.float32).astype(np.float64)


def _random_state(rng, world, num_agents):
    """Random positions in [-1.2, 1.2]^2, velocities below the caps, and often contacts."""
    entities = world.entities
    ne = len(entities)
    pos = rng.uniform(-1.2, 1.2, (ne, 2))
    vel = np.zeros((ne, 2))
    for i in range(num_agents):
        angle = rng.uniform(0, 2 * np.pi)
        vel[i] = (
            entities[i].max_speed * rng.uniform(0, 0.999) * np.array([np.cos(angle), np.sin(angle)])
        )
    kind = rng.random()
    if kind < 0.6:  # put agents into contact: deep overlaps and the soft edge of contact
        for _ in range(rng.integers(1, 4)):
            i = int(rng.integers(num_agents))
            j = int(rng.choice([e for e in range(ne) if e != i]))
            dist_min = entities[i].size + entities[j].size
            if rng.random() < 0.5:
                dist = dist_min * rng.uniform(0.05, 1.0)
            else:
                dist = dist_min + world.contact_margin * rng.uniform(-4, 4)
            angle = rng.uniform(0, 2 * np.pi)
            pos[i] = pos[j] + dist * np.array([np.cos(angle), np.sin(angle)])
    return pos, vel


@functools.cache
def _injected_run(num_adv, num_good, num_obs, seed=0):
    """NUM_STEPS single steps on both sides from injected states.

    Each state is either the mpe2 world's state after the previous step (so states that
    the dynamics actually reaches are covered) or a fresh random one.
    """
    aec = _mpe_env(num_adv, num_good, num_obs)
    aec.reset(seed=seed)
    raw = aec.unwrapped
    world, scenario = raw.world, raw.scenario
    na = num_adv + num_good
    rng = np.random.default_rng(seed)
    rec = {k: [] for k in ("pos", "vel", "actions", "next_pos", "next_vel", "rewards")}
    prev = None
    for _ in range(NUM_STEPS):
        if prev is not None and rng.random() < 0.4 and np.abs(prev[0]).max() < 1.5:
            pos, vel = prev
        else:
            pos, vel = _random_state(rng, world, na)
        pos, vel = _round32(pos), _round32(vel)
        actions = rng.integers(0, 5, na)
        next_pos, next_vel, rewards = _mpe_step(world, scenario, pos, vel, actions)
        for k, v in zip(rec, (pos, vel, actions, next_pos, next_vel, rewards), strict=True):
            rec[k].append(v)
        prev = (next_pos, next_vel)
    rec = {k: np.stack(v) for k, v in rec.items()}
    env, step = _zacl(num_adv, num_good, num_obs)
    return world, rec, step(rec["pos"], rec["vel"], rec["actions"])


def _ambiguous_catch(world, pos, num_adv, num_agents, tol=1e-5):
    """Some predator-prey pair sits within ``tol`` of the touching distance."""
    ents = world.entities
    for i in range(num_adv):
        for j in range(num_adv, num_agents):
            dist = np.linalg.norm(pos[i] - pos[j])
            if abs(dist - (ents[i].size + ents[j].size)) < tol:
                return True
    return False


# ---- tests --------------------------------------------------------------------------------
@pytest.mark.parametrize("config", CONFIGS)
def test_parameters_match_simple_tag(config):
    num_adv, num_good, num_obs = config
    raw = _mpe_env(*config).unwrapped
    world = raw.world
    env, _ = _zacl(*config)
    cfg = env.cfg
    assert [a.adversary for a in world.agents] == [True] * num_adv + [False] * num_good
    assert env.team_sizes == (num_adv, num_good)
    assert len(world.landmarks) == num_obs
    for i, agent in enumerate(world.agents):
        pred = i < num_adv
        assert agent.size == (cfg.predator_size if pred else cfg.prey_size)
        assert agent.accel == (cfg.predator_accel if pred else cfg.prey_accel)
        assert agent.max_speed == (cfg.predator_max_speed if pred else cfg.prey_max_speed)
        assert agent.mass == 1.0 and agent.movable and agent.collide and agent.silent
        assert not agent.u_noise
    for lm in world.landmarks:
        assert lm.size == cfg.obstacle_size and lm.collide and not lm.movable
    assert world.dt == cfg.dt and world.damping == cfg.damping
    assert world.contact_force == cfg.contact_force
    assert world.contact_margin == cfg.contact_margin
    assert raw.action_space(world.agents[0].name).n == env.num_actions == 5


def test_action_helper_is_mpe2s_set_action():
    """The test's ``_set_action`` equals mpe2's own, and zacl's action table matches it."""
    raw = _mpe_env(*CONFIGS[0]).unwrapped
    raw.reset(seed=0)
    world = raw.world
    for agent in world.agents:
        for a in range(5):
            raw._set_action([a], agent, raw.action_space(agent.name))
            want = np.array(agent.action.u)
            _set_action(world, agent, a)
            np.testing.assert_array_equal(agent.action.u, want)
            np.testing.assert_array_equal(ACTION_DIRECTIONS[a] * agent.accel, want)


@pytest.mark.parametrize("config", CONFIGS)
def test_injected_states_match_simple_tag(config):
    num_adv, num_good, _ = config
    na = num_adv + num_good
    world, rec, (z_pos, z_vel, z_rew) = _injected_run(*config)

    # next positions and velocities of every agent; obstacles never move
    np.testing.assert_allclose(z_pos[:, :na], rec["next_pos"][:, :na], rtol=0, atol=ATOL)
    np.testing.assert_allclose(z_vel[:, :na], rec["next_vel"][:, :na], rtol=0, atol=ATOL)
    np.testing.assert_array_equal(z_pos[:, na:], rec["pos"][:, na:].astype(np.float32))
    np.testing.assert_array_equal(z_vel[:, na:], 0.0)

    # rewards: predators get simple_tag's adversary reward (every adversary gets the same),
    # the prey team gets the sum of the good agents' rewards without the boundary penalty
    penalties = np.array(
        [[_bound_penalty(p[i]) for i in range(num_adv, na)] for p in rec["next_pos"]]
    )
    skipped = 0
    for n in range(NUM_STEPS):
        if _ambiguous_catch(world, rec["next_pos"][n], num_adv, na) or _ambiguous_catch(
            world, z_pos[n].astype(np.float64), num_adv, na
        ):
            skipped += 1
            continue
        adv = rec["rewards"][n, :num_adv]
        np.testing.assert_array_equal(adv, z_rew[n, 0], err_msg=f"step {n}")
        prey = rec["rewards"][n, num_adv:na] + penalties[n]
        assert np.isclose(prey.sum(), z_rew[n, 1], rtol=0, atol=1e-9), (n, prey, z_rew[n])
        assert z_rew[n, 0] + z_rew[n, 1] == 0
    assert skipped <= NUM_STEPS // 100

    # the comparison is not vacuous: catches, contacts, boundary penalties and speed caps
    # all occur in the sample
    assert (z_rew[:, 0] > 0).mean() > 0.05
    assert (z_rew[:, 0] >= 20).any()  # several touching pairs in one step ('count')
    assert (penalties.sum(-1) > 0).mean() > 0.1
    accel = np.array([a.accel for a in world.agents])[:, None]
    free_vel = (
        rec["vel"][:, :na] * (1 - world.damping)
        + ACTION_DIRECTIONS[rec["actions"]] * accel * world.dt
    )
    cap = np.array([a.max_speed for a in world.agents])
    speed = np.linalg.norm(free_vel, axis=-1)
    capped = speed > cap
    free_vel *= np.where(capped, cap / np.maximum(speed, 1e-12), 1.0)[..., None]
    contact = np.linalg.norm(rec["next_vel"][:, :na] - free_vel, axis=-1) > 1e-2
    assert contact.any(axis=1).mean() > 0.2
    assert capped.any()


def test_parallel_api_rollout_matches_simple_tag():
    """Through mpe2's public parallel API: a seeded simple_tag episode, step by step."""
    config = CONFIGS[0]
    num_adv, num_good, num_obs = config
    na = num_adv + num_good
    par = _mpe_env(*config, parallel=True)
    par.reset(seed=3)
    world = par.unwrapped.world
    names = [a.name for a in world.agents]
    env, step = _zacl(*config)
    rng = np.random.default_rng(3)
    inputs, outputs = [], []
    for _ in range(NUM_STEPS // 6):
        pos, vel = _read(world)
        actions = rng.integers(0, 5, na)
        _, rewards, term, trunc, _ = par.step(
            {name: int(a) for name, a in zip(names, actions, strict=True)}
        )
        assert not any(term.values()) and not any(trunc.values())
        inputs.append((pos, vel, actions))
        outputs.append((*_read(world), np.array([rewards[n] for n in names])))
    pos, vel, actions = (np.stack(x) for x in zip(*inputs, strict=True))
    next_pos, next_vel, rewards = (np.stack(x) for x in zip(*outputs, strict=True))
    z_pos, z_vel, z_rew = step(pos, vel, actions)
    np.testing.assert_allclose(z_pos[:, :na], next_pos[:, :na], rtol=0, atol=ATOL)
    np.testing.assert_allclose(z_vel[:, :na], next_vel[:, :na], rtol=0, atol=ATOL)
    for n in range(len(rewards)):
        if _ambiguous_catch(world, next_pos[n], num_adv, na):
            continue
        np.testing.assert_array_equal(rewards[n, :num_adv], z_rew[n, 0])
        prey = rewards[n, num_adv:] + [_bound_penalty(next_pos[n, i]) for i in range(num_adv, na)]
        assert np.isclose(prey.sum(), z_rew[n, 1], rtol=0, atol=1e-9)
    assert np.abs(z_vel[:, :na]).max() > 0.1  # the agents really moved
