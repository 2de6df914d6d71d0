"""Predator-prey frames, GIF / MP4 writers and a one-episode rollout to feed them.

- :func:`rollout_states` plays one episode of any single-head :class:`~zacl.envs.base.TeamEnv`
  with one policy (logits) function per team, in one jitted ``lax.scan``, and returns the
  stacked states (a leading time axis) and the per-step team rewards;
- :func:`render_predator_prey` draws such states as RGB frames with Pillow: the arena square,
  obstacles grey, predators red, prey green, all at their true radii, a short velocity tick
  on every agent, and a text line with the step and the cumulative predator return;
- :func:`save_gif` writes frames with Pillow, :func:`save_mp4` with imageio (only if it is
  installed).

Pillow is imported lazily (``pip install 'zacl[plot]'`` brings it with matplotlib).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

_PIL_HINT = "rendering needs Pillow: pip install 'zacl[plot]'"

BACKGROUND = (255, 255, 255)
ARENA_EDGE = (0, 0, 0)
OBSTACLE = (128, 128, 128)
PREDATOR = (220, 40, 40)
PREY = (40, 170, 60)
TICK = (20, 20, 20)
TEXT = (0, 0, 0)
#: world-units length of the velocity tick per unit of speed (beyond the disc's edge)
TICK_SECONDS = 0.08


def _pil():
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError as e:
        raise ImportError(_PIL_HINT) from e
    return Image, ImageDraw, ImageFont


# ---- rollout --------------------------------------------------------------------------------
def rollout_states(env, actor_logits_fns: Sequence[Callable], key: jax.Array,
                   steps: int | None = None, greedy: bool = False):
    """Play one episode from ``env.sample_initial_state`` and collect what to render.

    ``actor_logits_fns``: one function per team mapping that team's observations
    ``(n_agents_team, obs_dim)`` to logits ``(n_agents_team, num_actions)`` (for example
    ``functools.partial(actor.logits, params)``); actions are sampled from them (the argmax
    with ``greedy``). ``steps`` defaults to ``env.horizon``; once the episode terminates or
    is truncated the state is held and the rewards are zero.

    Returns ``(states, rewards)``: ``states`` is the state pytree with a leading axis of
    ``steps + 1`` (the initial state, then the state after every step) and ``rewards`` the
    ``(steps, 2)`` team rewards of each step.
    """
    if len(env.action_dims) != 1:
        raise ValueError(f"rollout_states handles single-head actions; {env.name} has heads "
                         f"{env.action_dims}")
    if len(actor_logits_fns) != 2:
        raise ValueError(f"need one logits function per team, got {len(actor_logits_fns)}")
    steps = env.horizon if steps is None else int(steps)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    slices = env.team_slices

    def act(k, obs):
        acts = []
        for fn, sl, kk in zip(actor_logits_fns, slices, jax.random.split(k, 2), strict=True):
            logits = fn(obs[sl])
            acts.append(jnp.argmax(logits, -1) if greedy else jax.random.categorical(kk, logits))
        return jnp.concatenate(acts).astype(jnp.int32)

    def body(carry, k):
        state, done = carry
        k_act, k_step = jax.random.split(k)
        actions = act(k_act, env.observe(state))
        nxt, reward, term, trunc, _ = env.step_env(k_step, state, actions)
        nxt = jax.tree.map(lambda a, b: jnp.where(done, a, b), state, nxt)
        reward = jnp.where(done, jnp.zeros_like(reward), reward)
        done = done | term | trunc
        return (nxt, done), (nxt, reward)

    @jax.jit
    def run(key):
        k0, k_scan = jax.random.split(key)
        s0 = env.sample_initial_state(k0)
        _, (states, rewards) = jax.lax.scan(body, (s0, jnp.zeros((), bool)),
                                            jax.random.split(k_scan, steps))
        states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), s0, states)
        return states, rewards

    return run(key)


# ---- drawing --------------------------------------------------------------------------------
class _Canvas:
    """Pixel geometry of a ``size`` x ``size`` frame: a text band on top, the arena below."""

    def __init__(self, arena_size: float, size: int):
        if size < 64:
            raise ValueError(f"size must be >= 64 pixels, got {size}")
        self.size = size
        self.text_h = max(14, size // 18)
        margin = max(4, size // 50)
        side = size - self.text_h - 2 * margin
        self.side = side
        self.x0 = (size - side) / 2
        self.y0 = self.text_h + margin
        self.scale = side / arena_size
        self.half = arena_size / 2

    def to_px(self, xy):
        """World (x, y), y up, -> pixel (column, row), row down."""
        xy = np.asarray(xy, float)
        col = self.x0 + (xy[..., 0] + self.half) * self.scale
        row = self.y0 + (self.half - xy[..., 1]) * self.scale
        return np.stack([col, row], axis=-1)


def world_to_pixel(env, xy, size: int = 400) -> np.ndarray:
    """Pixel (column, row) of world position(s) ``xy`` (..., 2) in a frame of ``size``."""
    return _Canvas(env.cfg.arena_size, size).to_px(xy)


def unstack(states) -> list:
    """A pytree with a leading time axis -> a list of per-step pytrees (numpy leaves)."""
    leaves, treedef = jax.tree.flatten(states)
    if not leaves:
        return []
    leaves = [np.asarray(x) for x in leaves]
    n = leaves[0].shape[0]
    return [jax.tree.unflatten(treedef, [x[i] for x in leaves]) for i in range(n)]


def render_predator_prey(env, states, size: int = 400, returns=None) -> list[np.ndarray]:
    """Draw predator-prey ``states`` (leading time axis) as ``size`` x ``size`` x 3 uint8 frames.

    ``returns`` (optional): per-step rewards, ``(T,)`` for the predators or ``(T, 2)`` team
    rewards as :func:`rollout_states` gives them, with ``T`` the number of frames (reward on
    the way into each frame) or one less (the first frame, the initial state, has earned
    nothing yet); the text line then shows the cumulative predator return.
    """
    Image, ImageDraw, ImageFont = _pil()
    cfg = env.cfg
    npd, npy, nob = cfg.num_predators, cfg.num_prey, cfg.num_obstacles
    radius = np.array([cfg.predator_size] * npd + [cfg.prey_size] * npy
                      + [cfg.obstacle_size] * nob)
    colors = [PREDATOR] * npd + [PREY] * npy + [OBSTACLE] * nob
    frames_states = unstack(states)
    n = len(frames_states)
    if n == 0:
        raise ValueError("no states to render (empty time axis)")
    cum = None
    if returns is not None:
        r = np.asarray(returns, float)
        r = r[:, 0] if r.ndim == 2 else r
        if r.ndim != 1 or len(r) not in (n, n - 1):
            raise ValueError(f"returns has shape {np.shape(returns)}; expected (T,) or (T, 2) "
                             f"with T = {n} or {n - 1} frames")
        if len(r) == n - 1:
            r = np.concatenate([[0.0], r])
        cum = np.cumsum(r)
    canvas = _Canvas(cfg.arena_size, size)
    font = _font(ImageFont, canvas.text_h)
    team = env.team_names[0]
    frames = []
    for i, st in enumerate(frames_states):
        pos, vel = np.asarray(st.pos, float), np.asarray(st.vel, float)
        if pos.shape != (env.num_entities, 2):
            raise ValueError(f"state {i} has pos of shape {pos.shape}, expected "
                             f"({env.num_entities}, 2): pass states with a leading time axis")
        img = Image.new("RGB", (size, size), BACKGROUND)
        draw = ImageDraw.Draw(img)
        px = canvas.to_px(pos)
        # obstacles first, then prey, then predators on top
        order = list(range(npd + npy, env.num_entities)) + list(range(npd, npd + npy)) + \
            list(range(npd))
        for e in order:
            c, rr = px[e], radius[e] * canvas.scale
            draw.ellipse([c[0] - rr, c[1] - rr, c[0] + rr, c[1] + rr], fill=colors[e])
        for e in range(npd + npy):
            speed = np.linalg.norm(vel[e])
            if speed < 1e-6:
                continue
            d = vel[e] / speed
            start = pos[e] + d * radius[e] * 0.5
            end = pos[e] + d * (radius[e] + TICK_SECONDS * speed)
            a, b = canvas.to_px(start), canvas.to_px(end)
            draw.line([tuple(a), tuple(b)], fill=TICK, width=max(1, size // 200))
        x0, y0 = canvas.x0, canvas.y0  # the arena's edge on top (obstacles may overhang it)
        draw.rectangle([x0, y0, x0 + canvas.side, y0 + canvas.side], outline=ARENA_EDGE,
                       width=max(1, size // 200))
        text = f"step {int(np.asarray(st.t))}"
        if cum is not None:
            text += f"   {team} return {cum[i]:.1f}"
        draw.text((4, canvas.text_h / 2), text, fill=TEXT, font=font, anchor="lm")
        frames.append(np.asarray(img, np.uint8))
    return frames


def _font(ImageFont, text_h: int):
    """Pillow's default font scaled to the text band (bitmap fallback without FreeType)."""
    try:
        return ImageFont.load_default(size=max(9, int(text_h * 0.7)))
    except (TypeError, ImportError, OSError):  # old Pillow or no FreeType
        return ImageFont.load_default()


# ---- writers --------------------------------------------------------------------------------
def _check_frames(frames) -> list[np.ndarray]:
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ValueError("no frames to write")
    shape = frames[0].shape
    for i, f in enumerate(frames):
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[-1] != 3 or f.shape != shape:
            raise ValueError(f"frame {i} is {f.dtype} {f.shape}; expected uint8 {shape} "
                             f"(H, W, 3) like frame 0")
    return frames


def save_gif(frames, path: str, fps: float = 10) -> str:
    """Write ``frames`` (H x W x 3 uint8) as a looping GIF at ``fps``; return ``path``.

    Pillow merges identical consecutive frames into one longer frame.
    """
    Image, _, _ = _pil()
    frames = _check_frames(frames)
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    images = [Image.fromarray(f, "RGB") for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:],
                   duration=max(1, round(1000 / fps)), loop=0)
    return path


def save_mp4(frames, path: str, fps: float = 10) -> str:
    """Write ``frames`` as an MP4 with imageio (and its ffmpeg plugin); return ``path``."""
    try:
        import imageio.v2 as imageio
    except ImportError as e:
        raise ImportError("save_mp4 needs imageio with ffmpeg (pip install 'imageio[ffmpeg]'); "
                          "save_gif needs only Pillow") from e
    frames = _check_frames(frames)
    imageio.mimwrite(path, frames, fps=fps)
    return path


def frames_for(env, states, rewards=None) -> list[np.ndarray]:
    """Frames of ``states`` (leading time axis) with the renderer that fits ``env``."""
    from zacl.envs.predator_prey import PredatorPrey

    if isinstance(env, PredatorPrey):
        return render_predator_prey(env, states, returns=rewards)
    try:
        from zacl.envs.hide_and_seek import HideAndSeek
        from zacl.envs.hide_and_seek.render import render_frames
    except ImportError:
        HideAndSeek = None  # noqa: N806
    if HideAndSeek is not None and isinstance(env, HideAndSeek):
        return render_frames(env, states)
    raise ValueError(f"no renderer for {env.name!r} (predator-prey and hide-and-seek have one)")
