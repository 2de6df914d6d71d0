"""Predator-prey frames, GIF / MP4 writers and a one-episode rollout to feed them.

- :func:`rollout_states` plays one episode of any single-head :class:`~zacl.envs.base.TeamEnv`
  with one policy (logits) function per team, in one jitted ``lax.scan``, and returns the
  stacked states (a leading time axis) and the per-step team rewards;
- :func:`render_predator_prey` draws such states as RGB frames with Pillow: a header with
  the step, both teams' running returns and where the episode started, the arena square
  with obstacles grey (clipped to the arena), predators red, prey green, all at their true
  radii, a short velocity tick on every agent, a ring on touched prey, and a legend;
- :func:`legend_rows`, :func:`draw_row` and the swatches (:func:`disc`, :func:`ring`, ...)
  lay out the legends of both renderers;
- :func:`save_gif` writes frames with Pillow, :func:`save_mp4` with imageio (only if it is
  installed).

Pillow is imported lazily (``pip install '.[plot]'`` brings it with matplotlib).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

_PIL_HINT = ("rendering needs Pillow: pip install pillow (from a zacl checkout: "
             "pip install '.[plot]')")

BACKGROUND = (255, 255, 255)
ARENA_EDGE = (0, 0, 0)
OBSTACLE = (128, 128, 128)
PREDATOR = (220, 40, 40)
PREY = (40, 170, 60)
TICK = (20, 20, 20)
TOUCH = (240, 180, 0)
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


# ---- text, swatches and legends (shared with the hide-and-seek renderer) -------------------
def font_for(line_h: int):
    """Pillow's default font sized to a text line of ``line_h`` pixels (the bitmap font
    where Pillow has no FreeType)."""
    _, _, ImageFont = _pil()
    return _font(ImageFont, line_h)


def disc(fill, outline=None):
    """Legend swatch: a filled disc."""
    def draw_it(draw, box):
        draw.ellipse(box, fill=fill, outline=outline)
    return draw_it


def ring(colour, width: int = 2):
    """Legend swatch: a ring (e.g. a highlight drawn around an agent)."""
    def draw_it(draw, box):
        draw.ellipse(box, outline=colour, width=width)
    return draw_it


def rect(fill, outline=None, width: int = 1):
    """Legend swatch: a filled square."""
    def draw_it(draw, box):
        draw.rectangle(box, fill=fill, outline=outline, width=width)
    return draw_it


def bar(colour, width: int = 2):
    """Legend swatch: a horizontal line (a tick, a wall, a door)."""
    def draw_it(draw, box):
        y = (box[1] + box[3]) / 2
        draw.line([(box[0], y), (box[2], y)], fill=colour, width=width)
    return draw_it


def _row_items(draw, items, font, line_h: int):
    """(width of swatch + label, swatch size) of every legend item."""
    sw = max(6, int(line_h * 0.6))
    widths = [(sw + 4 if fn is not None else 0) + draw.textlength(label, font=font)
              for fn, label in items]
    return widths, sw


def legend_rows(items, font, width: int, line_h: int, gap: int | None = None) -> list[list]:
    """Split legend ``items`` ((swatch or None, label) pairs) into rows that fit ``width``."""
    Image, ImageDraw, _ = _pil()
    draw = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    widths, _ = _row_items(draw, items, font, line_h)
    gap = max(8, line_h // 2) if gap is None else gap
    rows, cur, used = [], [], 0.0
    for item, w in zip(items, widths, strict=True):
        if cur and used + gap + w > width:
            rows.append(cur)
            cur, used = [], 0.0
        used += (gap if cur else 0) + w
        cur.append(item)
    if cur:
        rows.append(cur)
    return rows


def draw_row(draw, items, font, x: float, y_mid: float, line_h: int, colour=(0, 0, 0),
             gap: int | None = None) -> float:
    """Draw ``items`` ((swatch or None, label) pairs) left to right on one line centred on
    ``y_mid``; returns the x after the last label."""
    widths, sw = _row_items(draw, items, font, line_h)
    gap = max(8, line_h // 2) if gap is None else gap
    for (fn, label), w in zip(items, widths, strict=True):
        tx = x
        if fn is not None:
            fn(draw, [x, y_mid - sw / 2, x + sw, y_mid + sw / 2])
            tx = x + sw + 4
        draw.text((tx, y_mid), label, fill=colour, font=font, anchor="lm")
        x += w + gap
    return x


def draw_legend(draw, rows, font, x0: float, y0: float, line_h: int) -> None:
    """Draw legend ``rows`` (from :func:`legend_rows`), one line of ``line_h`` each."""
    for k, row in enumerate(rows):
        draw_row(draw, row, font, x0, y0 + (k + 0.5) * line_h, line_h)


def fit_text(draw, text: str, font, width: float) -> str:
    """``text``, cut with "..." to fit ``width`` pixels."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "...", font=font) > width:
        text = text[:-1]
    return text + "..."


def running_returns(returns, n: int) -> np.ndarray | None:
    """Cumulative team returns at each of ``n`` frames, ``(n, teams)``, from per-step
    rewards ``(T,)`` (team 0 only) or ``(T, 2)`` with ``T = n`` (reward on the way into each
    frame) or ``n - 1`` (the first frame, the initial state, has earned nothing yet)."""
    if returns is None:
        return None
    r = np.asarray(returns, float)
    r = r[:, None] if r.ndim == 1 else r
    if r.ndim != 2 or len(r) not in (n, n - 1) or r.shape[1] not in (1, 2):
        raise ValueError(f"returns has shape {np.shape(returns)}; expected (T,) or (T, 2) "
                         f"with T = {n} or {n - 1} frames")
    if len(r) == n - 1:
        r = np.concatenate([np.zeros((1, r.shape[1])), r])
    return np.cumsum(r, axis=0)


DEFAULT_START = "start: default distribution (rho_0)"


def header_items(step: int, horizon: int, names, colours, cum) -> list:
    """The first header line: the step, then each team's return so far beside its colour."""
    items = [(None, f"step {step}/{horizon}")]
    if cum is not None:
        items.append((None, "return:"))
        for k in range(len(cum)):
            items.append((disc(colours[k]), f"{names[k]} {cum[k]:+.1f}"))
    return items


# ---- predator-prey frames -----------------------------------------------------------------
class _Canvas:
    """Pixel geometry of a predator-prey frame ``size`` pixels wide: a two-line header (step
    and returns; the episode's start), the square arena, and the legend below it (its height
    depends on the legend, so the frame is taller than wide; the arena's place does not)."""

    def __init__(self, arena_size: float, size: int):
        if size < 64:
            raise ValueError(f"size must be >= 64 pixels, got {size}")
        self.size = size
        self.line_h = max(14, size // 18)
        self.header_h = 2 * self.line_h
        margin = max(4, size // 50)
        self.margin = margin
        side = size - 2 * margin
        self.side = side
        self.x0 = margin
        self.y0 = self.header_h + margin
        self.scale = side / arena_size
        self.half = arena_size / 2

    @property
    def legend_y(self) -> int:
        return int(self.y0 + self.side + self.margin)

    def to_px(self, xy):
        """World (x, y), y up, -> pixel (column, row), row down."""
        xy = np.asarray(xy, float)
        col = self.x0 + (xy[..., 0] + self.half) * self.scale
        row = self.y0 + (self.half - xy[..., 1]) * self.scale
        return np.stack([col, row], axis=-1)


def world_to_pixel(env, xy, size: int = 400) -> np.ndarray:
    """Pixel (column, row) of world position(s) ``xy`` (..., 2) in a frame ``size`` wide."""
    return _Canvas(env.cfg.arena_size, size).to_px(xy)


def unstack(states) -> list:
    """A pytree with a leading time axis -> a list of per-step pytrees (numpy leaves)."""
    leaves, treedef = jax.tree.flatten(states)
    if not leaves:
        return []
    leaves = [np.asarray(x) for x in leaves]
    n = leaves[0].shape[0]
    return [jax.tree.unflatten(treedef, [x[i] for x in leaves]) for i in range(n)]


def predator_prey_legend(env) -> list:
    """The legend items of a predator-prey frame: teams and obstacles with their colours
    and counts, the velocity tick and the touch ring."""
    cfg = env.cfg
    items = [(disc(PREDATOR), f"{env.team_names[0]} x{cfg.num_predators}"),
             (disc(PREY), f"{env.team_names[1]} x{cfg.num_prey}")]
    if cfg.num_obstacles:
        items.append((disc(OBSTACLE), f"obstacle x{cfg.num_obstacles}"))
    per = "per touched prey" if cfg.catch_reward == "any" else "per touching pair"
    items += [(bar(TICK), "velocity"),
              (ring(TOUCH, 2), f"touched ({cfg.reward_scale:+g} {per} and step)")]
    return items


def render_predator_prey(env, states, size: int = 400, returns=None,
                         start: str | None = None) -> list[np.ndarray]:
    """Draw predator-prey ``states`` (leading time axis) as ``H`` x ``size`` x 3 uint8 frames.

    Each frame has a header (the step, both teams' returns so far beside their colours, and
    where the episode started), the arena with obstacles (clipped to the arena), prey and
    predators at their true radii, a velocity tick on every agent and a ring on each prey
    a predator touches, and a legend below naming every colour. ``H`` is ``size`` plus the
    header and legend bands.

    ``returns`` (optional): per-step rewards, ``(T,)`` for the predators or ``(T, 2)`` team
    rewards as :func:`rollout_states` gives them, with ``T`` the number of frames (reward on
    the way into each frame) or one less (the first frame, the initial state, has earned
    nothing yet). ``start``: the header's second line, where the episode started (default
    ``"start: default distribution (rho_0)"``, what :func:`rollout_states` and
    ``zacl render`` play unless told otherwise).
    """
    Image, ImageDraw, _ = _pil()
    cfg = env.cfg
    npd, npy, nob = cfg.num_predators, cfg.num_prey, cfg.num_obstacles
    na = npd + npy
    radius = np.array([cfg.predator_size] * npd + [cfg.prey_size] * npy
                      + [cfg.obstacle_size] * nob)
    colors = [PREDATOR] * npd + [PREY] * npy + [OBSTACLE] * nob
    frames_states = unstack(states)
    n = len(frames_states)
    if n == 0:
        raise ValueError("no states to render (empty time axis)")
    cum = running_returns(returns, n)
    canvas = _Canvas(cfg.arena_size, size)
    lh = canvas.line_h
    font = font_for(lh)
    legend = legend_rows(predator_prey_legend(env), font, size - 2 * canvas.margin, lh)
    height = canvas.legend_y + len(legend) * lh + canvas.margin
    side = int(round(canvas.side))
    ax0, ay0 = int(round(canvas.x0)), int(round(canvas.y0))
    lw = max(1, size // 200)
    start = DEFAULT_START if start is None else start
    frames = []
    for i, st in enumerate(frames_states):
        pos, vel = np.asarray(st.pos, float), np.asarray(st.vel, float)
        if pos.shape != (env.num_entities, 2):
            raise ValueError(f"state {i} has pos of shape {pos.shape}, expected "
                             f"({env.num_entities}, 2): pass states with a leading time axis")
        img = Image.new("RGB", (size, height), BACKGROUND)
        px = canvas.to_px(pos)
        # obstacles on an arena-sized layer, so that they are clipped to the arena
        arena = Image.new("RGB", (side, side), BACKGROUND)
        da = ImageDraw.Draw(arena)
        for e in range(na, env.num_entities):
            c, rr = px[e] - (ax0, ay0), radius[e] * canvas.scale
            da.ellipse([c[0] - rr, c[1] - rr, c[0] + rr, c[1] + rr], fill=colors[e])
        img.paste(arena, (ax0, ay0))
        draw = ImageDraw.Draw(img)
        d = pos[:npd, None, :] - pos[None, npd:na, :]
        touch = np.sum(d**2, -1) < (radius[:npd, None] + radius[None, npd:na]) ** 2
        touched = npd + np.flatnonzero(touch.any(0))  # the prey a predator touches
        # predators, then prey on top (the smaller disc stays visible during a touch)
        for e in list(range(npd)) + list(range(npd, na)):
            c, rr = px[e], radius[e] * canvas.scale
            draw.ellipse([c[0] - rr, c[1] - rr, c[0] + rr, c[1] + rr], fill=colors[e])
        for e in touched:
            c, rr = px[e], radius[e] * canvas.scale + 2 * lw + 1
            draw.ellipse([c[0] - rr, c[1] - rr, c[0] + rr, c[1] + rr], outline=TOUCH,
                         width=2 * lw)
        for e in range(na):
            speed = np.linalg.norm(vel[e])
            if speed < 1e-6:
                continue
            dv = vel[e] / speed
            a = canvas.to_px(pos[e] + dv * radius[e] * 0.5)
            b = canvas.to_px(pos[e] + dv * (radius[e] + TICK_SECONDS * speed))
            draw.line([tuple(a), tuple(b)], fill=TICK, width=lw)
        draw.rectangle([ax0, ay0, ax0 + side, ay0 + side], outline=ARENA_EDGE, width=lw)
        row = header_items(int(np.asarray(st.t)), env.horizon, env.team_names,
                           (PREDATOR, PREY), None if cum is None else cum[i])
        draw_row(draw, row, font, canvas.margin, lh / 2, lh)
        draw.text((canvas.margin, 1.5 * lh), fit_text(draw, start, font, size - 2 * canvas.margin),
                  fill=TEXT, font=font, anchor="lm")
        draw_legend(draw, legend, font, canvas.margin, canvas.legend_y, lh)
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


def frames_for(env, states, rewards=None, start: str | None = None) -> list[np.ndarray]:
    """Frames of ``states`` (leading time axis) with the renderer that fits ``env``;
    ``rewards`` (T, 2) give the running returns, ``start`` the header's line on where the
    episode started (default: the default distribution)."""
    from zacl.envs.predator_prey import PredatorPrey

    if isinstance(env, PredatorPrey):
        return render_predator_prey(env, states, returns=rewards, start=start)
    try:
        from zacl.envs.hide_and_seek import HideAndSeek
        from zacl.envs.hide_and_seek.render import render_frames
    except ImportError:
        HideAndSeek = None  # noqa: N806
    if HideAndSeek is not None and isinstance(env, HideAndSeek):
        return render_frames(env, states, returns=rewards, start=start)
    raise ValueError(f"no renderer for {env.name!r} (predator-prey and hide-and-seek have one)")
