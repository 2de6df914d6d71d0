"""Predator-prey rendering, the one-episode rollout and the GIF / MP4 writers."""

from __future__ import annotations

import functools
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("PIL")
from PIL import Image  # noqa: E402

from zacl.envs import make  # noqa: E402
from zacl.envs.predator_prey import PPState  # noqa: E402
from zacl.networks import Actor  # noqa: E402
from zacl.viz.render import (  # noqa: E402
    PREDATOR,
    PREY,
    render_predator_prey,
    rollout_states,
    save_gif,
    save_mp4,
    world_to_pixel,
)

HORIZON = 8


@pytest.fixture(scope="module")
def env():
    return make("predator-prey", horizon=HORIZON)


@pytest.fixture(scope="module")
def episode(env):
    actors = [Actor(env.obs_dim, n, env.num_actions, (8,)) for n in env.team_sizes]
    params = [a.init(jax.random.PRNGKey(i)) for i, a in enumerate(actors)]
    fns = [functools.partial(a.logits, p) for a, p in zip(actors, params, strict=True)]
    return rollout_states(env, fns, jax.random.PRNGKey(3))


def _known_state(env):
    pos = np.array([[0.2, -0.1], [-0.3, 0.3], [0.3, 0.3], [-0.3, -0.3],
                    [0.0, 0.35], [0.0, -0.35]], np.float32)
    vel = np.zeros_like(pos)
    vel[0] = [1.0, 0.0]
    return PPState(pos=jnp.asarray(pos), vel=jnp.asarray(vel), t=jnp.asarray(5, jnp.int32))


def _stack(*states):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *states)


def test_rollout_shapes(env, episode):
    states, rewards = episode
    assert states.pos.shape == (HORIZON + 1, env.num_entities, 2)
    assert states.t.shape == (HORIZON + 1,)
    assert rewards.shape == (HORIZON, 2)
    np.testing.assert_array_equal(np.asarray(states.t), np.arange(HORIZON + 1))
    np.testing.assert_allclose(np.asarray(rewards).sum(-1), 0.0)  # zero-sum
    assert not np.allclose(states.pos[0], states.pos[-1])  # the agents moved


def test_rollout_holds_after_the_end(env):
    fns = [lambda o: jnp.zeros((o.shape[0], env.num_actions))] * 2
    states, rewards = rollout_states(env, fns, jax.random.PRNGKey(0), steps=HORIZON + 3,
                                     greedy=True)
    assert states.pos.shape[0] == HORIZON + 4
    np.testing.assert_array_equal(np.asarray(states.t[HORIZON:]), HORIZON)
    np.testing.assert_array_equal(np.asarray(rewards[HORIZON:]), 0.0)


def test_rollout_rejects_bad_arguments(env):
    with pytest.raises(ValueError, match="one logits function per team"):
        rollout_states(env, [lambda o: o], jax.random.PRNGKey(0))


def test_frames_shape_dtype_and_text(env, episode):
    states, rewards = episode
    frames = render_predator_prey(env, states, size=200, returns=rewards)
    assert len(frames) == HORIZON + 1
    for f in frames:
        assert f.shape == (200, 200, 3) and f.dtype == np.uint8
    assert not np.array_equal(frames[0], frames[-1])
    with pytest.raises(ValueError, match="returns has shape"):
        render_predator_prey(env, states, size=200, returns=np.zeros(3))


def test_known_positions_are_drawn_in_colour(env):
    st = _known_state(env)
    size = 300
    frame = render_predator_prey(env, _stack(st), size=size)[0]
    col, row = np.round(world_to_pixel(env, np.asarray(st.pos[0]), size)).astype(int)
    assert tuple(frame[row, col]) == PREDATOR
    # the predator is drawn at its true radius: red within 0.8 r, not beyond 1.2 r
    r_px = env.cfg.predator_size * (world_to_pixel(env, [1.0, 0.0], size)[0]
                                    - world_to_pixel(env, [0.0, 0.0], size)[0])
    assert tuple(frame[row - int(0.8 * r_px), col]) == PREDATOR
    assert tuple(frame[row - int(1.2 * r_px) - 1, col]) != PREDATOR
    col, row = np.round(world_to_pixel(env, np.asarray(st.pos[3]), size)).astype(int)
    assert tuple(frame[row, col]) == PREY
    col, row = np.round(world_to_pixel(env, [-0.45, -0.45], size)).astype(int)
    assert tuple(frame[row, col]) == (255, 255, 255)  # empty arena
    # y points up: a larger y is a smaller row
    assert world_to_pixel(env, [0.0, 0.3], size)[1] < world_to_pixel(env, [0.0, -0.1], size)[1]


def test_gif_round_trip(env, episode, tmp_path):
    states, rewards = episode
    frames = render_predator_prey(env, states, size=120, returns=rewards)
    path = tmp_path / "episode.gif"
    assert save_gif(frames, str(path), fps=5) == str(path)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == len(frames)
        assert im.size == (120, 120)
        assert im.info.get("duration") == 200
        im.seek(len(frames) - 1)
        last = np.asarray(im.convert("RGB"))
    assert np.abs(last.astype(int) - frames[-1].astype(int)).mean() < 3  # palette rounding


def test_writers_reject_bad_frames(tmp_path):
    with pytest.raises(ValueError, match="no frames"):
        save_gif([], str(tmp_path / "x.gif"))
    with pytest.raises(ValueError, match="frame 1"):
        save_gif([np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8), np.uint8)],
                 str(tmp_path / "x.gif"))


def test_save_mp4_without_imageio(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    with pytest.raises(ImportError, match="imageio"):
        save_mp4([np.zeros((8, 8, 3), np.uint8)], str(tmp_path / "x.mp4"))
