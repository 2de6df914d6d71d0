"""Hide-and-seek quadrant game: small scenes with known outcomes.

Every scene runs through one jitted rollout per env config (``_rollout``): a scan of
``step_env`` over ``T`` steps of given actions, returning every state, reward and info.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.envs import InvalidStateError, make
from zacl.envs.hide_and_seek import HideAndSeek, physics

T = 40  # steps of every scripted rollout
IDLE = (5, 5, 5, 0, 0)
POST_PREP = 32  # t at which the seeker may act (0.4 x 80)


@functools.cache
def _env(name="hide-and-seek"):
    return make(name)


@functools.cache
def _runner(name="hide-and-seek"):
    env = _env(name)

    def run(state, actions):
        def body(s, a):
            nxt, rew, term, trunc, info = env.step_env(jax.random.PRNGKey(0), s, a)
            return nxt, (nxt, rew, trunc, info)

        _, out = jax.lax.scan(body, state, actions)
        return out

    return jax.jit(run)


def rollout(state, actions, name="hide-and-seek"):
    """Run ``actions`` (T, na, 5) or one (na, 5) action repeated; numpy outputs."""
    env = _env(name)
    a = np.asarray(actions, np.int32)
    if a.ndim == 2:
        a = np.broadcast_to(a, (T,) + a.shape)
    assert a.shape == (T, env.num_agents, 5)
    return jax.device_get(_runner(name)(state, jnp.asarray(a)))


def acts(env, **per_agent):
    """Actions for every agent (idle by default); ``a0=(x, y, torque, grab, lock)``."""
    a = np.tile(np.array(IDLE, np.int32), (env.num_agents, 1))
    for k, v in per_agent.items():
        a[int(k[1:])] = v
    return a


def scene(env, agents, objs=None, door=(4.5, 3.1), angles=None, t=POST_PREP, locks=None,
          obj_angles=None):
    """A placed state (no projection passes: scenes are laid out without overlaps)."""
    objs = objs if objs is not None else [(1.0, 5.0), (0.6, 5.4)]
    angles = np.zeros(env.num_agents) if angles is None else np.asarray(angles)
    oang = np.zeros(env.num_objects) if obj_angles is None else np.asarray(obj_angles)
    s = env.place(np.asarray(agents, np.float32), angles, np.asarray(objs, np.float32), oang,
                  np.asarray(door, np.float32), passes=0)
    s = s.replace(t=jnp.asarray(t, jnp.int32))
    if locks is not None:
        s = s.replace(lock_team=jnp.asarray(locks, jnp.int32))
    env.check_state(s)
    return s


# ---- static layout and protocol ---------------------------------------------------------
def test_layout_and_attributes():
    env = _env()
    assert isinstance(env, HideAndSeek)
    assert env.team_sizes == (2, 1) and env.team_names == ("hider", "seeker")
    assert env.action_dims == (11, 11, 11, 2, 2) and env.num_actions == 11
    assert env.horizon == 80 and env.prep_steps == 32
    assert math.isclose(env.cfg.dt, 0.075)
    names = [n for n, _, _ in env.entity_layout]
    assert names == ["self", "agents", "boxes", "ramps", "globals"]
    assert env.obs_dim == sum(c * f for _, c, f in env.entity_layout)
    s = env.sample_initial_state(jax.random.PRNGKey(0))
    obs = np.asarray(env.observe(s))
    assert obs.shape == (3, env.obs_dim)
    # the self block of agent i is agent i's features; the agents block holds the others
    f = env.nf
    feats = np.asarray(env._agent_features(s))
    for i in range(3):
        np.testing.assert_array_equal(obs[i, :f], feats[i])
        others = [j for j in range(3) if j != i]
        np.testing.assert_array_equal(obs[i, f:3 * f].reshape(2, f), feats[others])
    assert env.global_state(s).shape == (env.global_dim,)
    sv = np.asarray(env.state_vector(s))
    assert sv.shape == (env.state_vector_dim,) == (41,)
    np.testing.assert_array_equal(sv[:6], np.asarray(s.agent_pos).reshape(-1))
    counts = make("hide-and-seek", num_hiders=3, num_seekers=2, num_boxes=2, num_ramps=0)
    assert counts.team_sizes == (3, 2)
    assert [n for n, _, _ in counts.entity_layout] == ["self", "agents", "boxes", "globals"]
    assert counts.observe(counts.sample_initial_state(jax.random.PRNGKey(1))).shape == (
        5, counts.obs_dim)
    with pytest.raises(ValueError):
        make("hide-and-seek", num_seekers=0)
    with pytest.raises(ValueError):
        make("hide-and-seek", hider_spawn="moon")


def test_initial_state_distribution():
    env = _env()
    states = jax.jit(jax.vmap(env.sample_initial_state))(
        jax.random.split(jax.random.PRNGKey(0), 256))
    pos = np.asarray(states.agent_pos)
    seeker = pos[:, 2]
    inside = (seeker[:, 0] > physics.ROOM_X0) & (seeker[:, 1] < physics.ROOM_Y1)
    assert not inside.any()
    box = np.asarray(states.obj_pos)[:, 0]
    assert np.all((box[:, 0] > physics.ROOM_X0) & (box[:, 1] < physics.ROOM_Y1))
    hiders = pos[:, :2].reshape(-1, 2)
    in_room = (hiders[:, 0] > physics.ROOM_X0) & (hiders[:, 1] < physics.ROOM_Y1)
    assert 0.1 < in_room.mean() < 0.45  # uniform over the floor: about a quarter
    door = np.asarray(states.door_pos)
    on_v = np.isclose(door[:, 0], physics.WALL_C)
    assert 0.3 < on_v.mean() < 0.7
    for b in (0, 7, 100):
        env.check_state(jax.tree.map(lambda x, b=b: x[b], states))


# ---- the curriculum's state vector ------------------------------------------------------
RAMP_USE = "hide-and-seek-ramp-use"


@pytest.mark.parametrize("name", ["hide-and-seek", RAMP_USE])
def test_state_vector_components(name):
    from zacl.envs.hide_and_seek import env as hns

    env = _env(name)
    names = env.state_vector_names
    assert len(names) == env.state_vector_dim == len(set(names))
    s = env.sample_initial_state(jax.random.PRNGKey(3))
    sv = np.asarray(env.state_vector(s))
    assert sv.shape == (env.state_vector_dim,) and sv.dtype == np.float32
    np.testing.assert_array_equal(sv, np.asarray(jax.jit(env.state_vector)(s)))
    scale = env.cfg.state_scale
    assert scale == (2.0 if name == RAMP_USE else 1.0)
    col = {n: i for i, n in enumerate(names)}
    np.testing.assert_allclose(sv[:2 * env.num_agents], scale * np.asarray(s.agent_pos).ravel())
    # a seeker's velocity counts as the distance covered in STATE_VELOCITY_TIME
    seeker = env.cfg.num_hiders
    moved = np.asarray(env.state_vector(s.replace(agent_vel=s.agent_vel.at[seeker, 0].add(2.0))))
    want = np.zeros_like(sv)
    want[col[f"agent{seeker}_vx"]] = scale * 2.0 * hns.STATE_VELOCITY_TIME
    np.testing.assert_allclose(moved - sv, want, atol=1e-5)
    # a locked object is a flag's length away from the unlocked one
    locked = np.asarray(env.state_vector(s.replace(lock_team=s.lock_team.at[0].set(1))))
    assert math.isclose(np.linalg.norm(locked - sv), scale * hns.STATE_FLAG_LENGTH,
                        rel_tol=1e-5)
    other_door = s.replace(door_pos=jnp.asarray([physics.WALL_C, 0.9], jnp.float32))
    dv = np.asarray(env.state_vector(other_door)) - sv
    if name == RAMP_USE:
        # no door in Ramp-Use: its (random, meaningless) door_pos must not enter the vector,
        # nor anything about the still hider beyond its position
        assert not env.cfg.door and not any(n.startswith("door") for n in names)
        np.testing.assert_array_equal(dv, 0.0)
        assert {n for n in names if n.startswith("agent0")} == {"agent0_x", "agent0_y"}
        assert "obj0_locked_by_hider" not in names
        assert env.state_vector_dim == 17
    else:
        assert names[-2:] == ("door_x", "door_y")
        assert np.count_nonzero(dv) > 0 and np.all(dv[:-2] == 0.0)
        # a square box looks the same a quarter turn on: so does its state vector
        turned = s.replace(obj_angle=s.obj_angle.at[0].add(math.pi / 2))
        np.testing.assert_allclose(env.state_vector(turned), sv, atol=1e-5)
        ramp_turned = s.replace(obj_angle=s.obj_angle.at[1].add(math.pi / 2))
        assert np.linalg.norm(np.asarray(env.state_vector(ramp_turned)) - sv) > 1.0
    # zacl 0.1's positions-only vector, for run directories made before env parameters
    # were recorded
    old = make(name, **env.legacy_kwargs())
    osv = np.asarray(old.state_vector(s))
    assert old.state_vector_dim == osv.shape[0] == 2 * (env.num_agents + env.num_objects + 1)
    np.testing.assert_array_equal(osv, np.concatenate(
        [np.asarray(s.agent_pos).ravel(), np.asarray(s.obj_pos).ravel(), np.asarray(s.door_pos)]))
    with pytest.raises(ValueError):
        make(name, state_features="velocities")
    with pytest.raises(ValueError):
        make(name, state_scale=0.0)


def _greedy_packing(v, delta):
    """Greedy packing of the rows of ``v`` (in their order) at ``delta``: a row is kept if
    it is farther than ``delta`` from every kept row (``benchmarks/buffer_packing.py``, chunked
    here the same way)."""
    v = np.asarray(v, np.float64)
    kept = np.zeros((0, v.shape[1]))

    def d2(a, b):
        return np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None, :] - 2.0 * a @ b.T

    for lo in range(0, len(v), 512):
        c = v[lo:lo + 512]
        if len(kept):
            c = c[np.min(d2(c, kept), axis=1) > delta**2]
        close = d2(c, c) <= delta**2
        acc = np.zeros(len(c), bool)
        for i in range(len(c)):
            acc[i] = not np.any(acc & close[i])
        kept = np.concatenate([kept, c[acc]])
    return len(kept)


@pytest.mark.parametrize("name", ["hide-and-seek", RAMP_USE])
def test_random_policy_states_fill_the_buffer(name):
    """At the env's default delta (2.0), random-policy visited states must be spread enough
    for a buffer of K = 10,000 to fill: 5,000 of them pack about 2,500 (the full
    measurement, benchmarks/buffer_packing.py with 50,000 states: 25,178 in hide-and-seek and
    23,537 in Ramp-Use). The positions-only vector of zacl 0.1 packed 2,846 and 302 of
    50,000 (about 300 and 50 of these 5,000)."""
    env = _env(name)
    delta = env.config_defaults["delta"]
    assert delta == 2.0 and env.config_defaults["capacity"] == 10000
    rollouts = -(-5000 // env.horizon)

    def episode(k):
        k0, kr = jax.random.split(k)

        def body(s, kk):
            ka, ks = jax.random.split(kk)
            nxt = env.step_env(ks, s, env.random_actions(ka))[0]
            return nxt, nxt

        return jax.lax.scan(body, env.sample_initial_state(k0),
                            jax.random.split(kr, env.horizon))[1]

    traj = jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(7), rollouts))
    states = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), traj)
    order = np.random.default_rng(0).permutation(rollouts * env.horizon)
    vecs = np.asarray(jax.vmap(env.state_vector)(states))[order]
    assert _greedy_packing(vecs, delta) >= 2000
    old = make(name, **env.legacy_kwargs())
    assert _greedy_packing(np.asarray(jax.vmap(old.state_vector)(states))[order], delta) < 1000


@pytest.mark.parametrize("shape,axis", [((3, 2), 1), ((3, 2), 0), ((4, 3, 2), -1),
                                        ((4, 3, 2), 1), ((3, 0), 1), ((3, 1), 1)])
def test_small_axis_reductions_match_numpy(shape, axis):
    """``physics.fsum`` / ``fany`` (unrolled on jax 0.10) equal ``jnp.sum`` / ``jnp.any``."""
    x = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    np.testing.assert_allclose(np.asarray(physics.fsum(jnp.asarray(x), axis)),
                               x.sum(axis=axis), rtol=1e-6, atol=1e-6)
    b = x > 0.3
    got = np.asarray(physics.fany(jnp.asarray(b), axis))
    assert got.dtype == bool
    np.testing.assert_array_equal(got, b.any(axis=axis))


# ---- walls, door, boxes ------------------------------------------------------------------
def test_walls_stop_agents_and_the_door_lets_them_through():
    env = _env()
    # hider 0 runs at the vertical wall (no door there), hider 1 runs down through the door in
    # the horizontal wall at x = 4.5; the seeker runs into the outer wall
    s = scene(env, [(2.3, 1.5), (4.5, 4.2), (1.0, 4.0)], door=(4.5, 3.1))
    nxt, *_ = rollout(s, acts(env, a0=(10, 5, 5, 0, 0), a1=(5, 0, 5, 0, 0),
                              a2=(0, 5, 5, 0, 0)))
    x0 = nxt.agent_pos[:, 0, 0]
    assert x0.max() <= physics.WALL_C - physics.WALL_HW - 0.15 + 1e-4
    assert x0[-1] > physics.WALL_C - physics.WALL_HW - 0.15 - 1e-3  # pressed on the wall
    y1 = nxt.agent_pos[:, 1, 1]
    assert y1[-1] < physics.ROOM_Y1 - 1.0  # went through the door, deep into the room
    assert np.all(nxt.agent_pos[:, 2, 0] >= physics.LO + 0.15 - 1e-5)
    # the same run aimed beside the door is stopped by the wall
    s = scene(env, [(2.3, 1.5), (5.3, 4.2), (1.0, 4.0)], door=(4.5, 3.1))
    nxt, *_ = rollout(s, acts(env, a1=(5, 0, 5, 0, 0)))
    assert nxt.agent_pos[:, 1, 1].min() >= physics.WALL_C + physics.WALL_HW + 0.15 - 1e-4


def test_pushed_box_stops_at_the_wall_face():
    env = _env()
    # hider 0 pushes the box (0.5 m, axis-aligned) towards the vertical inner wall
    s = scene(env, [(1.6, 1.5), (1.0, 4.5), (0.5, 4.5)],
              objs=[(2.1, 1.5), (1.0, 5.4)], door=(4.5, 3.1))
    nxt, *_ = rollout(s, acts(env, a0=(10, 5, 5, 0, 0)))
    bx = nxt.obj_pos[:, 0, 0]
    face = physics.WALL_C - physics.WALL_HW
    assert bx.max() + 0.25 <= face + 1e-3
    assert bx[-1] + 0.25 > face - 0.01  # it got there and rests against the face
    # the pusher is behind it (one projection pass: ~1 cm overlap under full force)
    assert nxt.agent_pos[-1, 0, 0] < bx[-1] - 0.25 - 0.15 + 0.02
    np.testing.assert_allclose(nxt.obj_pos[-1, 0, 1], 1.5, atol=0.02)


def test_box_turned_in_the_door_seals_it():
    env = _env()
    door = (physics.WALL_C, 1.5)  # door in the vertical wall
    box_in_door = [(physics.WALL_C, 1.5), (1.0, 5.4)]
    # turned a little (its 0.63 m extent still fits the 0.7 m gap), locked by the hiders
    s = scene(env, [(4.5, 1.0), (4.5, 2.0), (2.2, 1.5)], objs=box_in_door, door=door,
              obj_angles=[0.3, 0.0], locks=[0, -1])
    assert bool(env.door_sealed(s))
    # the seeker pushes at the door from outside, sliding up and down along it
    a = np.stack([acts(env, a2=(10, 8 if (k // 5) % 2 else 2, 5, 0, 0)) for k in range(T)])
    nxt, rew, _, info = rollout(s, a)
    assert nxt.agent_pos[:, 2, 0].max() < physics.WALL_C - physics.WALL_HW
    np.testing.assert_allclose(nxt.obj_pos[:, 0], np.broadcast_to(box_in_door[0], (T, 2)),
                               atol=1e-6)
    assert np.all(info["door_sealed"] == 1.0)
    # without the box the seeker walks into the room through the same door
    s = scene(env, [(4.5, 1.0), (4.5, 2.0), (2.2, 1.5)], door=door)
    assert not bool(env.door_sealed(s))
    nxt, *_ = rollout(s, acts(env, a2=(10, 5, 5, 0, 0)))
    assert nxt.agent_pos[-1, 2, 0] > physics.ROOM_X0 + 0.5


# ---- ramp and vision ---------------------------------------------------------------------
def test_seeker_on_ramp_sees_over_the_wall_and_not_without_it():
    env = _env()
    # ramp rising towards +x, its high end against the vertical wall; hider inside the room
    ramp = (physics.WALL_C - physics.WALL_HW - 0.26, 1.5)
    agents = [(4.6, 1.5), (5.4, 2.6), (1.9, 1.5)]
    # the seeker walks slowly (bin 7: 40% force) up the ramp, facing the room
    s = scene(env, agents, objs=[(1.0, 5.2), ramp], door=(5.4, 3.1))
    nxt, rew, _, info = rollout(s, acts(env, a2=(7, 5, 5, 0, 0)))
    z, x = nxt.agent_z[:, 2], nxt.agent_pos[:, 2, 0]
    seen = info["seen"] > 0
    outside = x < physics.WALL_C - physics.WALL_HW
    assert z.max() > 0.4
    assert np.any(seen & outside & (z > 0.4))  # seen from the ramp, over the wall
    assert not np.any(seen & (z < 0.3) & outside)  # never from the floor outside
    assert info["ep/seeker_max_height"][-1] > 0.4 and info["ep/seen_from_height"][-1] == 1.0
    first = np.argmax(seen)
    assert rew[first, 1] == 1.0 and rew[first, 0] == -1.0
    # without the ramp the same walk ends at the wall, seeing nothing
    s = scene(env, agents, objs=[(1.0, 5.2), (0.5, 4.6)], door=(5.4, 3.1))
    nxt, rew, _, info = rollout(s, acts(env, a2=(7, 5, 5, 0, 0)))
    assert nxt.agent_z.max() == 0.0
    assert not info["seen"].any()
    assert np.all(rew[:, 0] == 1.0) and np.all(rew[:, 1] == -1.0)


def test_vision_cone_and_occlusion():
    env = _env()
    # seeker at (1, 1) facing +x, hider 0 in front, hider 1 behind it
    s = scene(env, [(2.0, 1.0), (0.4, 1.0), (1.0, 1.0)], angles=[0, 0, 0])
    np.testing.assert_array_equal(np.asarray(env.seen_matrix(s)), [[True, False]])
    # 67.5 degrees is the cone's edge (135 degrees in all)
    for deg, want in ((60, True), (75, False)):
        a = math.radians(deg)
        s = scene(env, [(1.0 + math.cos(a), 1.0 + math.sin(a)), (0.4, 1.0), (1.0, 1.0)])
        assert bool(env.seen_matrix(s)[0, 0]) == want, deg
    # a box between them hides hider 0; a hider behind the other hider is hidden too
    s = scene(env, [(2.2, 1.0), (0.4, 1.0), (1.0, 1.0)], objs=[(1.6, 1.0), (1.0, 5.4)])
    assert not bool(env.seen_matrix(s)[0, 0])
    s = scene(env, [(2.2, 1.0), (1.6, 1.0), (1.0, 1.0)], angles=[0, 0, 0])
    np.testing.assert_array_equal(np.asarray(env.seen_matrix(s)), [[False, True]])


# ---- locks and grabs ---------------------------------------------------------------------
def test_locked_objects_do_not_move_and_only_the_locking_team_unlocks():
    env = _env()
    box = (2.0, 1.5)
    # the box is locked by the hiders; the seeker pushes it, pressing lock and not
    s = scene(env, [(1.0, 4.0), (1.0, 4.6), (1.6, 1.5)], objs=[box, (1.0, 5.4)],
              locks=[0, -1])
    for lock in (0, 1):
        nxt, *_ = rollout(s, acts(env, a2=(10, 5, 5, 0, lock)))
        np.testing.assert_array_equal(nxt.obj_pos[:, 0], np.broadcast_to(box, (T, 2)))
        assert np.all(nxt.lock_team[:, 0] == 0)
        assert nxt.agent_pos[-1, 2, 0] < box[0] - 0.25 - 0.15 + 1e-3
    # a hider next to it, facing it, not pressing lock: unlocked at once
    s = scene(env, [(1.6, 1.5), (1.0, 4.6), (1.0, 3.0)], objs=[box, (1.0, 5.4)],
              locks=[0, -1])
    nxt, *_ = rollout(s, acts(env))
    assert nxt.lock_team[0, 0] == -1
    # pressing lock, a hider locks it (for its team); the seeker can then not move it
    s = scene(env, [(1.6, 1.5), (1.0, 4.6), (2.5, 1.5)], objs=[box, (1.0, 5.4)])
    a = np.stack([acts(env, a0=(5, 5, 5, 0, 1), a2=(0, 5, 5, 0, 0))] * 2
                 + [acts(env, a0=(0, 5, 5, 0, 1), a2=(0, 5, 5, 0, 0))] * (T - 2))
    nxt, *_ = rollout(s, a)
    assert np.all(nxt.lock_team[:, 0] == 0)
    np.testing.assert_array_equal(nxt.obj_pos[:, 0], np.broadcast_to(box, (T, 2)))
    # the same push without the lock moves the box
    s = scene(env, [(1.0, 4.0), (1.0, 4.6), (1.6, 1.5)], objs=[box, (1.0, 5.4)])
    nxt, *_ = rollout(s, acts(env, a2=(10, 5, 5, 0, 0)))
    assert nxt.obj_pos[-1, 0, 0] > box[0] + 0.5


def test_lock_needs_reach_and_view():
    env = _env()
    box = (2.0, 1.5)
    # facing away (angle pi) or 0.4 m from the surface: no lock
    for agent, ang in (((1.6, 1.5), math.pi), ((1.35, 1.5), 0.0)):
        s = scene(env, [agent, (1.0, 4.6), (1.0, 3.0)], objs=[box, (1.0, 5.4)],
                  angles=[ang, 0, 0])
        nxt, *_ = rollout(s, acts(env, a0=(5, 5, 5, 0, 1)))
        assert nxt.lock_team[0, 0] == -1


def test_grab_drags_and_turns_the_box():
    env = _env()
    box = (2.0, 1.5)
    s = scene(env, [(1.6, 1.5), (1.0, 4.6), (1.0, 3.0)], objs=[box, (1.0, 5.4)])
    # grab and pull away (-x) for 10 steps, then turn, then let go
    a = np.stack([acts(env, a0=(2, 5, 5, 1, 0))] * 10 + [acts(env, a0=(5, 5, 8, 1, 0))] * 10
                 + [acts(env)] * (T - 20))
    nxt, *_ = rollout(s, a)
    assert nxt.held[0, 0] == 0 and np.all(nxt.held[:20, 0] == 0) and nxt.held[20, 0] == -1
    assert nxt.obj_pos[9, 0, 0] < box[0] - 0.6  # dragged along
    d = np.linalg.norm(nxt.obj_pos[:20, 0] - nxt.agent_pos[:20, 0], axis=-1)
    np.testing.assert_allclose(d, 0.4, atol=1e-3)  # the grab-time offset is kept
    turned = nxt.obj_angle[19, 0] - nxt.obj_angle[9, 0]
    np.testing.assert_allclose(turned, nxt.agent_angle[19, 0] - nxt.agent_angle[9, 0],
                               atol=1e-4)
    assert abs(turned) > 0.5
    # released: friction stops it
    np.testing.assert_allclose(nxt.obj_vel[-1, 0], 0.0, atol=1e-6)
    assert nxt.held[:, 1:].max() == -1


# ---- preparation phase and reward ------------------------------------------------------
def test_preparation_phase():
    env = _env()
    s = scene(env, [(4.5, 1.5), (4.5, 2.5), (1.5, 1.5)], angles=[0, 0, 0], t=0,
              door=(physics.WALL_C, 1.5))
    # the seeker presses full force all the time and sees into the room through the door
    a = np.stack([acts(env, a2=(10, 5, 10, 1, 1))] * T)
    nxt, rew, trunc, info = rollout(s, a)
    prep = np.arange(1, T + 1) <= env.prep_steps
    np.testing.assert_array_equal(info["prep"] > 0, prep)
    assert np.all(rew[prep] == 0.0)
    np.testing.assert_allclose(nxt.agent_pos[prep][:, 2], np.broadcast_to((1.5, 1.5),
                                                                          (prep.sum(), 2)))
    assert np.all(nxt.agent_angle[prep][:, 2] == 0.0)
    assert nxt.agent_pos[-1, 2, 0] > 2.0  # moves once the preparation is over
    assert np.all(np.abs(rew[~prep]) == 1.0)
    np.testing.assert_array_equal(rew.sum(-1), 0.0)
    assert not trunc.any()


def test_zero_sum_every_step_and_truncation():
    env = _env()
    s0 = env.sample_initial_state(jax.random.PRNGKey(3))
    a = jax.vmap(env.random_actions)(jax.random.split(jax.random.PRNGKey(4), T))
    nxt, rew, trunc, info = rollout(s0.replace(t=jnp.asarray(env.horizon - T, jnp.int32)), a)
    np.testing.assert_array_equal(rew.sum(-1), 0.0)
    assert np.all(np.abs(rew) == 1.0)
    np.testing.assert_array_equal(trunc, np.arange(T) == T - 1)
    for k, v in info.items():
        assert v.shape == (T,), k


# ---- calibration ---------------------------------------------------------------------------
def test_calibrated_speed_and_push_distance():
    """Full force on one axis: terminal speed max_speed = 7.9 m/s (HNS.md point 6, from a
    MuJoCo replica of the original scene), reached with the time constant speed_tau = 0.2 s
    (our choice). A box (2 agent masses, our choice) on the floor decelerates at
    box_floor_friction 0.2 x gravity 50 = 10 m/s^2 (the original's parameters); pushed at
    full force it moves at (7.9 / 0.2 - 10 * 2) * 0.2 = 3.9 m/s in steady state."""
    env = _env()
    cfg = env.cfg
    s = scene(env, [(0.4, 5.0), (1.0, 3.5), (0.4, 3.0)], objs=[(1.0, 2.0), (2.0, 2.0)])
    nxt, *_ = rollout(s, acts(env, a0=(10, 5, 5, 0, 0)))
    v = nxt.agent_vel[:, 0, 0]
    steps = np.arange(1, T + 1) * cfg.dt
    analytic = cfg.max_speed * (1 - np.exp(-steps / cfg.speed_tau))
    # the substeps integrate the drag exactly (exponential Euler): the curve is analytic
    # until the agent reaches the arena's edge (after 11 steps)
    np.testing.assert_allclose(v[:11], analytic[:11], rtol=0.01)
    assert v[10] > 0.98 * cfg.max_speed
    # push a box for 8 steps, then stop: it slides v^2 / (2 * 10) further
    s = scene(env, [(0.4, 1.5), (1.0, 4.6), (1.0, 3.5)], objs=[(0.85, 1.5), (1.0, 5.4)])
    a = np.stack([acts(env, a0=(10, 5, 5, 0, 0))] * 8 + [acts(env, a0=(0, 5, 5, 0, 0))]
                 + [acts(env)] * (T - 9))
    nxt, *_ = rollout(s, a)
    bv = nxt.obj_vel[:, 0, 0]
    # agent + box move as one body: terminal (a_max - decel m_b / m_a) tau, time constant
    # tau (m_a + m_b) / m_a
    m = cfg.box_mass / cfg.agent_mass
    v_inf = (cfg.max_speed / cfg.speed_tau - cfg.floor_decel * m) * cfg.speed_tau
    tau_push = cfg.speed_tau * (1 + m)
    np.testing.assert_allclose(v_inf, 3.9, rtol=1e-6)
    np.testing.assert_allclose(bv[7], v_inf * (1 - np.exp(-8 * cfg.dt / tau_push)), rtol=0.05)
    slide = nxt.obj_pos[-1, 0, 0] - nxt.obj_pos[8, 0, 0]
    np.testing.assert_allclose(slide, bv[8] ** 2 / (2 * cfg.floor_decel), rtol=0.25, atol=0.03)
    # half force cannot overcome the box's floor friction: it creeps to a halt
    s = scene(env, [(0.4, 1.5), (1.0, 4.6), (1.0, 3.5)], objs=[(0.85, 1.5), (1.0, 5.4)])
    weak, *_ = rollout(s, acts(env, a0=(7, 5, 5, 0, 0)))
    assert weak.obj_vel[-1, 0, 0] < 0.05 and weak.obj_pos[-1, 0, 0] < 1.5
    assert bv[-1] == 0.0


# ---- placements -----------------------------------------------------------------------------
def test_place_resolves_overlaps_and_keeps_the_seeker_out():
    env = _env()
    # a hider inside the box, the box overlapping the ramp and the wall, the seeker in the room
    agents = np.array([(2.0, 1.5), (2.3, 1.5), (4.5, 1.0)], np.float32)
    objs = np.array([(2.05, 1.5), (2.4, 1.7)], np.float32)
    s = jax.jit(env.place)(agents, np.zeros(3), objs, np.array([0.3, 1.0]),
                           np.array([4.0, 3.1]))
    env.check_state(s)
    pos, opos, oang = map(np.asarray, (s.agent_pos, s.obj_pos, s.obj_angle))
    assert not (pos[2, 0] > physics.ROOM_X0 - 0.15 and pos[2, 1] < physics.ROOM_Y1 + 0.15)
    for i in range(3):
        for k in range(2):
            pen, *_ = physics.disc_obb(pos[i, 0], pos[i, 1], 0.15, opos[k, 0], opos[k, 1],
                                       np.cos(oang[k]), np.sin(oang[k]), 0.25)
            assert pen < 5e-3, (i, k, pen)
        for j in range(i + 1, 3):
            assert np.linalg.norm(pos[i] - pos[j]) > 0.3 - 5e-3
    ov, *_ = physics.obb_obb(opos[0, 0], opos[0, 1], np.cos(oang[0]), np.sin(oang[0]), .25, .25,
                             opos[1, 0], opos[1, 1], np.cos(oang[1]), np.sin(oang[1]), .25, .25)
    assert ov < 5e-3
    assert int(s.t) == 0 and np.all(np.asarray(s.held) == -1)


def test_check_state_refuses_malformed_states():
    env = _env()
    s = env.sample_initial_state(jax.random.PRNGKey(0))
    bad = [
        s.replace(agent_pos=s.agent_pos.at[0].set(jnp.array([7.0, 1.0]))),
        s.replace(door_pos=jnp.array([1.0, 1.0])),
        s.replace(lock_team=jnp.array([2, -1], jnp.int32)),
        s.replace(held=jnp.array([0, 0, -1], jnp.int32)),
        s.replace(t=jnp.asarray(80, jnp.int32)),
        s.replace(agent_z=jnp.array([-1.0, 0.0, 0.0])),
    ]
    for b in bad:
        with pytest.raises(InvalidStateError):
            env.check_state(b)


# ---- per-episode statistics ---------------------------------------------------------------
def test_episode_statistics():
    env = _env()
    # from t = 12: hider 0 pushes the box 28 steps (through the end of preparation at t = 32)
    box = (1.2, 4.5)
    s = scene(env, [(0.75, 4.5), (4.5, 2.0), (1.0, 2.0)], objs=[box, (1.0, 5.4)], t=12)
    a = np.stack([acts(env, a0=(10, 5, 5, 0, 0))] * 28 + [acts(env)] * (T - 28))
    nxt, rew, trunc, info = rollout(s, a)
    t_new = 12 + np.arange(1, T + 1)
    end_prep = np.nonzero(t_new == env.prep_steps)[0][0]
    moved = np.linalg.norm(nxt.obj_pos[:, 0] - np.asarray(box), axis=-1)
    np.testing.assert_allclose(info["ep/box_max_move"], moved, atol=1e-5)
    np.testing.assert_allclose(info["ep/box_max_move_prep"][end_prep:], moved[end_prep],
                               atol=1e-5)
    assert moved[-1] > moved[end_prep] + 0.2  # kept moving after preparation
    np.testing.assert_allclose(info["ep/hiders_in_room_frac"], 0.5, atol=1e-6)
    assert np.all(info["ep/ramp_max_move"] == 0.0)
    assert np.all(info["ep/seeker_max_height"] == 0.0)
    keys = {"ep/box_max_move_prep", "ep/box_max_move", "ep/ramp_max_move_prep",
            "ep/ramp_max_move", "ep/box_locks_prep", "ep/box_locks", "ep/ramp_locks_prep",
            "ep/ramp_locks", "ep/door_sealed_prep", "ep/hiders_in_room_frac",
            "ep/seeker_max_height", "ep/seen_from_height", "ep/ramp_locked_by_hiders_prep",
            "ep/ramp_in_room_prep"}
    assert keys <= set(info)
    # episode_start clears them
    start = env.episode_start(jax.tree.map(lambda x: x[-1], nxt))
    assert int(start.t) == 0
    np.testing.assert_array_equal(start.stats.obj_start, nxt.obj_pos[-1])


# ---- batching -------------------------------------------------------------------------------
def test_jit_vmap_and_determinism():
    env = _env()
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    states = jax.vmap(env.sample_initial_state)(keys)
    a = jax.vmap(env.random_actions)(keys)
    assert a.shape == (4, 3, 5) and a.dtype == jnp.int32
    step = jax.jit(jax.vmap(env.step_env))
    out1 = jax.device_get(step(keys, states, a))
    out2 = jax.device_get(step(keys, states, a))
    for x, y in zip(jax.tree.leaves(out1), jax.tree.leaves(out2), strict=True):
        np.testing.assert_array_equal(x, y)
    s1 = jax.tree.map(lambda x: x[1], states)
    single = jax.device_get(_runner()(s1, jnp.broadcast_to(a[1], (T, 3, 5))))
    for x, y in zip(jax.tree.leaves(out1[0]), jax.tree.leaves(single[0]), strict=True):
        np.testing.assert_allclose(x[1], y[0], rtol=1e-5, atol=1e-5)


# ---- Ramp-Use task ----------------------------------------------------------------------------
def test_ramp_use_task():
    name = "hide-and-seek-ramp-use"
    env = _env(name)
    assert env.team_sizes == (1, 1) and env.horizon == 60 and env.prep_steps == 0
    assert not env.cfg.door and env.num_objects == 1
    s = env.easy_initial_state(jax.random.PRNGKey(2))
    env.check_state(s)
    seeker, ramp = np.asarray(s.agent_pos[1]), np.asarray(s.obj_pos[0])
    assert 0.45 < np.linalg.norm(seeker - ramp) - 0.25 < 0.75  # ~0.6 m from its low end
    face = np.array([np.cos(float(s.obj_angle[0])), np.sin(float(s.obj_angle[0]))])
    # the seeker walks along the ramp's rising direction: up the ramp, it sees the hider
    bins = np.round(5 + 2 * face).astype(int)
    a = np.broadcast_to(np.array([[10, 10, 10, 1, 1], [bins[0], bins[1], 5, 0, 0]]), (T, 2, 5))
    nxt, rew, _, info = rollout(s, a, name)
    np.testing.assert_allclose(nxt.agent_pos[:, 0], np.broadcast_to(s.agent_pos[0], (T, 2)))
    assert info["ep/success"][-1] == 1.0
    seen = info["seen"] > 0
    np.testing.assert_array_equal(rew[:, 1], seen.astype(np.float32))
    np.testing.assert_array_equal(rew.sum(-1), 0.0)
    # the hider is walled in: there is no door
    s = env.sample_initial_state(jax.random.PRNGKey(0))
    assert s.agent_pos[0, 0] > physics.ROOM_X0 and s.agent_pos[0, 1] < physics.ROOM_Y1
    assert bool(jnp.all(env.seen_matrix(s) == False))  # noqa: E712


def test_render_frames_and_gif(tmp_path):
    from zacl.envs.hide_and_seek.render import render_frames, save_gif

    env = _env()
    s = scene(env, [(4.6, 1.5), (4.3, 2.4), (1.9, 1.5)], objs=[(3.1, 0.8), (2.79, 1.5)],
              door=(physics.WALL_C, 0.8), obj_angles=[0.3, 0.0], locks=[0, -1])
    frames = render_frames(env, [s, s.replace(agent_z=jnp.array([0.0, 0.0, 0.45]))])
    assert len(frames) == 2
    for f in frames:
        assert f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3
    f = frames[0].astype(int)
    blue = (f[..., 2] > 200) & (f[..., 0] < 80)
    red = (f[..., 0] > 200) & (f[..., 1] < 80)
    assert blue.sum() > 100 and red.sum() > 50  # hiders and the seeker are drawn
    assert not np.array_equal(frames[0], frames[1])  # the height label
    save_gif(frames, tmp_path / "ep.gif", fps=5)
    assert (tmp_path / "ep.gif").stat().st_size > 0
