"""Predator-prey and hide-and-seek rendering (legend, header, clipping, the view cone), the
one-episode rollout, ``zacl render`` and the GIF / MP4 writers."""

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
    BACKGROUND,
    DEFAULT_START,
    OBSTACLE,
    PREDATOR,
    PREY,
    _Canvas,
    predator_prey_legend,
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
    height = frames[0].shape[0]
    assert height > 200  # the header and the legend come on top of the square arena
    for f in frames:
        assert f.shape == (height, 200, 3) and f.dtype == np.uint8
    assert not np.array_equal(frames[0], frames[-1])
    with pytest.raises(ValueError, match="returns has shape"):
        render_predator_prey(env, states, size=200, returns=np.zeros(3))


def _region(frame, rows, cols=slice(None)):
    return frame[rows, cols].reshape(-1, 3)


def _ink(frame, rows, cols=slice(None)) -> int:
    """Pixels in a region that differ from the background."""
    return int(np.any(_region(frame, rows, cols) != BACKGROUND, axis=-1).sum())


def test_legend_names_teams_and_obstacles(env):
    labels = [label for _, label in predator_prey_legend(env)]
    assert labels[:3] == ["predator x3", "prey x1", "obstacle x2"]
    assert "velocity" in labels and any(lb.startswith("touched (+10") for lb in labels)
    no_obstacles = make("predator-prey", num_obstacles=0)
    assert not any("obstacle" in lb for _, lb in predator_prey_legend(no_obstacles))
    size = 300
    frame = render_predator_prey(env, _stack(_known_state(env)), size=size)[0]
    canvas = _Canvas(env.cfg.arena_size, size)
    legend = slice(canvas.legend_y + 1, None)
    assert _ink(frame, legend) > 200  # the legend is drawn below the arena
    colours = {tuple(c) for c in _region(frame, legend)}
    assert {PREDATOR, PREY, OBSTACLE} <= colours  # with the teams' and the obstacles' colours


def test_header_shows_step_returns_and_start(env):
    st = _known_state(env)
    size = 300
    canvas = _Canvas(env.cfg.arena_size, size)
    line1, line2 = slice(0, canvas.line_h), slice(canvas.line_h, canvas.header_h)
    base = render_predator_prey(env, _stack(st), size=size)[0]
    assert _ink(base, line1) > 50 and _ink(base, line2) > 50
    later = render_predator_prey(env, _stack(st.replace(t=jnp.asarray(6, jnp.int32))),
                                 size=size)[0]
    paid = render_predator_prey(env, _stack(st), size=size, returns=np.array([[10.0, -10.0]]))[0]
    buffer = render_predator_prey(env, _stack(st), size=size,
                                  start="start: curriculum buffer state 3 (score 1.2)")[0]
    for other, changed in ((later, line1), (paid, line1), (buffer, line2)):
        assert not np.array_equal(base[changed], other[changed])
        rest = np.ones(base.shape[0], bool)
        rest[changed] = False
        np.testing.assert_array_equal(base[rest], other[rest])  # only that line changes
    # both teams' returns appear beside their colours
    assert {PREDATOR, PREY} <= {tuple(c) for c in _region(paid, line1)}


def test_header_defaults_to_the_default_distribution(env, monkeypatch):
    import zacl.viz.render as render

    drawn = []
    original = render.fit_text
    monkeypatch.setattr(render, "fit_text", lambda d, text, *a: drawn.append(text) or
                        original(d, text, *a))
    render_predator_prey(env, _stack(_known_state(env)), size=200)
    assert drawn == [DEFAULT_START] == ["start: default distribution (rho_0)"]


def test_obstacles_are_clipped_to_the_arena(env):
    st = _known_state(env)
    st = st.replace(pos=st.pos.at[4].set(jnp.array([0.98, 0.0])))  # overhangs the right edge
    size = 300
    frame = render_predator_prey(env, _stack(st), size=size)[0]
    canvas = _Canvas(env.cfg.arena_size, size)
    col, row = np.round(world_to_pixel(env, [0.9, 0.0], size)).astype(int)
    assert tuple(frame[row, col]) == OBSTACLE  # inside the arena: drawn
    right = int(np.ceil(canvas.x0 + canvas.side)) + 2
    band = slice(int(canvas.y0), int(canvas.y0 + canvas.side))
    assert _ink(frame, band, slice(right, None)) == 0  # beyond the edge: nothing


def test_touched_prey_gets_a_ring(env):
    from zacl.viz.render import TOUCH

    st = _known_state(env)
    size = 300
    apart = render_predator_prey(env, _stack(st), size=size)[0]
    near = st.replace(pos=st.pos.at[3].set(st.pos[0] + jnp.array([0.06, 0.0])))
    touching = render_predator_prey(env, _stack(near), size=size)[0]
    assert not np.any(np.all(apart == TOUCH, axis=-1)[:_Canvas(2.0, size).legend_y])
    assert np.any(np.all(touching == TOUCH, axis=-1)[:_Canvas(2.0, size).legend_y])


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
        assert im.size == (120, frames[0].shape[0])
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


# ---- hide-and-seek ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def hns():
    return make("hide-and-seek")


def _hns_scene(env, t=40, seeker=(2.6, 1.5), seeker_angle=0.0, door=(4.5, 3.1)):
    """Hiders in the room, the seeker outside it facing ``seeker_angle``, door on the
    horizontal wall, the box and the ramp in the top-left corner."""
    s = env.place(np.array([(4.6, 1.5), (4.3, 2.4), seeker], np.float32),
                  np.array([0.0, 0.0, seeker_angle], np.float32),
                  np.array([(1.0, 5.0), (0.6, 5.4)], np.float32), np.zeros(2, np.float32),
                  np.array(door, np.float32), passes=0)
    return s.replace(t=jnp.asarray(t, jnp.int32))


def _hns_px(env, x, y, size=480):
    from zacl.envs.hide_and_seek import physics

    lh = max(14, size // 26)
    scale = size / physics.FLOOR
    return int(round(3 * lh + size - y * scale)), int(round(x * scale))  # row, column


def test_hns_legend_names_everything(hns):
    from zacl.envs.hide_and_seek.render import legend_items

    labels = [label for _, label in legend_items(hns)]
    for want in ("hider x2", "seeker x1", "facing", "box x1", "ramp x1 (arrow: uphill)",
                 "L: locked by hiders", "L: locked by seekers", "H: held", "wall", "door",
                 "hider seen"):
        assert want in labels, want
    assert any(lb.startswith("seeker view") for lb in labels)
    ramp_use = [label for _, label in legend_items(make("hide-and-seek-ramp-use"))]
    assert "hider x1 (frozen)" in ramp_use and "door" not in ramp_use
    assert not any(lb.startswith("box") for lb in ramp_use)


def test_hns_header_shows_preparation_returns_and_start(hns):
    from zacl.envs.hide_and_seek.render import HIDER, PREP, SEEKER, render_frames

    lh = max(14, 480 // 26)
    prep, live = render_frames(hns, [_hns_scene(hns, t=5), _hns_scene(hns, t=40)],
                               returns=np.array([[-1.0, 1.0]]),
                               start="start: curriculum buffer state 7 (score 2)")
    assert prep.shape == live.shape and prep.shape[1] == 480 and prep.shape[0] > 480 + 3 * lh
    def orange(f):  # the preparation line's colour, anti-aliased
        r, g, b = (f[lh:2 * lh, ..., c].astype(int) for c in range(3))
        return int(((abs(r - PREP[0]) < 40) & (abs(g - PREP[1]) < 40) & (b < 80)).sum())

    assert orange(prep) > 50 and orange(live) == 0
    assert {HIDER, SEEKER} <= {tuple(c) for c in live[:lh].reshape(-1, 3)}  # returns' swatches
    default = render_frames(hns, [_hns_scene(hns, t=40)])[0]
    assert not np.array_equal(default[2 * lh:3 * lh], live[2 * lh:3 * lh])  # the start line
    legend = live[3 * lh + 480 + 4:]
    assert np.any(legend != 255, axis=-1).sum() > 500  # the legend is drawn


def test_hns_view_cone_stops_at_walls(hns):
    from zacl.envs.hide_and_seek.render import FLOOR_COLOUR, cone_reach, render_frames

    s = _hns_scene(hns)  # the seeker faces the room's wall (x = 3.1) from 0.5 m
    frame = render_frames(hns, [s])[0]
    assert tuple(frame[_hns_px(hns, 2.9, 1.5)]) != FLOOR_COLOUR  # in view, before the wall
    assert tuple(frame[_hns_px(hns, 3.6, 1.5)]) == FLOOR_COLOUR  # behind the wall
    reach = cone_reach(hns, [s])[0, 0]
    assert 0.45 <= reach[len(reach) // 2] < 0.51  # the middle ray ends at the wall (x 3.05)
    # facing the open floor, the cone reaches the outer wall and no further
    up = _hns_scene(hns, seeker_angle=np.pi / 2)
    frame = render_frames(hns, [up])[0]
    assert tuple(frame[_hns_px(hns, 2.6, 5.0)]) != FLOOR_COLOUR
    header = frame[:3 * max(14, 480 // 26)].astype(int)  # black text on white, no tint
    assert np.all(header[..., 0] == header[..., 1]) and np.all(header[..., 1] == header[..., 2])


# ---- zacl render --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pp_run(tmp_path_factory):
    from zacl.cli import main

    d = tmp_path_factory.mktemp("render") / "pp"
    assert main(["train", "predator-prey", "--steps", "1600", "--set", "num_envs=10", "--set",
                 "hidden=16", "--out", str(d), "--no-progress", "--no-eval"]) == 0
    return d


@pytest.mark.parametrize("start", ["default", "buffer"])
def test_render_cli_marks_where_the_episode_starts(pp_run, tmp_path, capsys, monkeypatch,
                                                   start):
    import zacl.viz.render as render
    from zacl.cli import main

    seen = []
    original = render.render_predator_prey
    monkeypatch.setattr(render, "render_predator_prey",
                        lambda *a, **k: seen.append(k.get("start")) or original(*a, **k))
    gif = tmp_path / "e.gif"
    assert main(["render", str(pp_run), "--out", str(gif), "--start", start]) == 0
    assert "written:" in capsys.readouterr().out
    with Image.open(gif) as im:
        assert im.n_frames == 81
    if start == "default":
        assert seen == [None]  # the renderer's own "start: default distribution (rho_0)"
    else:
        assert seen[0].startswith("start: curriculum buffer state ")


def test_render_cli_buffer_start_needs_a_curriculum(tmp_path, capsys):
    from zacl.cli import main

    run = tmp_path / "rps"
    assert main(["train", "biased-rps", "--algo", "selfplay", "--steps", "3000", "--set",
                 "num_envs=100", "--out", str(run), "--no-progress", "--no-eval"]) == 0
    capsys.readouterr()
    assert main(["render", str(run), "--out", str(tmp_path / "e.gif"), "--start",
                 "buffer"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("zacl render: error: --start: the run has no curriculum buffer")
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "e.gif").exists()


def test_missing_pillow_says_how_to_install(env, monkeypatch):
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(ImportError, match=r"pip install pillow \(from a zacl checkout: "
                       r"pip install '\.\[plot\]'\)"):
        render_predator_prey(env, _stack(_known_state(env)))
