"""Top-view rendering of hide-and-seek states with Pillow (imported lazily).

>>> frames = render_frames(env, states, returns=rewards)  # states: a list, or stacked over time
>>> save_gif(frames, "episode.gif", fps=10)

Each frame has a header (the step, both teams' returns so far beside their colours; the
phase: preparation, when the seekers are frozen and nobody is rewarded, or whether a seeker
sees a hider and whether the door is sealed; where the episode started), the floor, and a
legend naming every colour and mark. Drawn on the floor: outer and inner walls (the door is
the gap, marked in yellow), box and ramp footprints with their rotation (a ramp's arrow
points uphill), locks as a thick outline in the locking team's colour with an "L", held
objects with an "H", agents (hiders blue, seekers red) with a facing tick and their height
when above the floor, each seeker's view cone cut where walls, boxes and ramps block the
line of sight to an agent on the floor, and hiders seen this step with a yellow ring.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from zacl.envs.hide_and_seek import physics as ph

HIDER = (40, 110, 230)
SEEKER = (220, 50, 40)
TEAM_COLOURS = (HIDER, SEEKER)
FLOOR_COLOUR = (245, 245, 240)
OUTER_WALL = (90, 90, 90)
INNER_WALL = (40, 120, 60)
DOOR = (240, 200, 0)
SEEN = (240, 200, 0)
BOX = (180, 120, 60)
RAMP = (215, 190, 140)
RAMP_ARROW = (90, 70, 30)
CONE = SEEKER + (40,)  # RGBA, over the floor
CONE_SWATCH = (243, 216, 208)  # CONE over FLOOR_COLOUR, for the legend
PREP = (200, 110, 0)
TEXT = (0, 0, 0)
#: rays per seeker and samples per ray of the drawn view cone
CONE_RAYS, CONE_SAMPLES = 72, 160


def _pil():
    try:
        from PIL import Image, ImageDraw
    except ImportError as e:  # pragma: no cover - Pillow ships with matplotlib
        from zacl.viz.render import _PIL_HINT

        raise ImportError(_PIL_HINT) from e
    return Image, ImageDraw


def _as_list(env, states):
    if isinstance(states, list | tuple):
        return list(states)
    spec = env.state_spec()
    lead = np.ndim(states.agent_pos) - len(spec.agent_pos.shape)
    if lead == 0:
        return [states]
    n = np.shape(states.agent_pos)[0]
    return [jax.tree.map(lambda x, i=i: np.asarray(x)[i], states) for i in range(n)]


def _square(cx, cy, ang, half):
    cs, sn = math.cos(ang), math.sin(ang)
    pts = []
    for lx, ly in ((-half, -half), (half, -half), (half, half), (-half, half)):
        pts.append((cx + cs * lx - sn * ly, cy + sn * lx + cs * ly))
    return pts


def cone_reach(env, states) -> np.ndarray:
    """``(T, num_seekers, CONE_RAYS)`` distances (m) along each seeker's view rays to where
    the line of sight from its eye to an agent standing on the floor is first blocked by a
    wall, box or ramp (the env's own occlusion test) or leaves the floor, to within one
    sample (6 m * sqrt(2) / CONE_SAMPLES) beyond. ``states`` is a list of states."""
    cfg = env.cfg
    nh, r = cfg.num_hiders, cfg.agent_radius
    half = math.radians(cfg.vision_angle / 2)
    offsets = jnp.linspace(-half, half, CONE_RAYS)
    dists = jnp.linspace(0.0, ph.FLOOR * math.sqrt(2.0), CONE_SAMPLES + 1)[1:]

    def one(s):
        walls = ph.wall_pieces(s.door_pos, env.half_gap)
        pos = s.agent_pos[nh:]
        ang = s.agent_angle[nh:, None] + offsets[None]  # (ns, rays)
        bx = pos[:, 0, None, None] + jnp.cos(ang)[..., None] * dists  # (ns, rays, samples)
        by = pos[:, 1, None, None] + jnp.sin(ang)[..., None] * dists
        ax, ay = pos[:, 0, None, None], pos[:, 1, None, None]
        az = (s.agent_z[nh:] + r)[:, None, None]
        blk = env._blocked(ax, ay, az, bx, by, jnp.full(bx.shape, r), s.obj_pos, s.obj_angle,
                           walls)
        inside = (bx >= ph.LO) & (bx <= ph.HI) & (by >= ph.LO) & (by <= ph.HI)
        clear = jnp.cumprod((~blk & inside).astype(jnp.int32), axis=-1).sum(-1)
        # the first blocked sample: past the occluder's near face by under one sample, which
        # the occluder, drawn over the cone, covers
        return dists[jnp.minimum(clear, CONE_SAMPLES - 1)]

    stacked = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *states)
    return np.asarray(jax.jit(jax.vmap(one))(stacked))


def _ramp_swatch(draw, box):
    draw.rectangle(box, fill=RAMP, outline=(80, 60, 30))
    x0, y0, x1, y1 = box
    ym = (y0 + y1) / 2
    draw.line([(x0 + 2, ym), (x1 - 3, ym)], fill=RAMP_ARROW, width=2)
    draw.polygon([(x1 - 1, ym), (x1 - 5, ym - 3), (x1 - 5, ym + 3)], fill=RAMP_ARROW)


def _cone_swatch(draw, box):
    x0, y0, x1, y1 = box
    ym = (y0 + y1) / 2
    draw.polygon([(x0 + 2, ym), (x1, y0 - 1), (x1, y1 + 1)], fill=CONE_SWATCH,
                 outline=(225, 160, 150))
    draw.ellipse([x0, ym - 2, x0 + 4, ym + 2], fill=SEEKER)


def legend_items(env) -> list:
    """The legend of a hide-and-seek frame: teams, objects, locks, walls, door, marks."""
    from zacl.viz.render import bar, disc, rect, ring

    cfg = env.cfg
    h, s = env.team_names
    frozen = " (frozen)" if cfg.hider_frozen else ""
    items = [(disc(HIDER, (20, 20, 20)), f"{h} x{cfg.num_hiders}{frozen}"),
             (disc(SEEKER, (20, 20, 20)), f"{s} x{cfg.num_seekers}"),
             (bar(TEXT), "facing")]
    if cfg.num_boxes:
        items.append((rect(BOX, (80, 60, 30)), f"box x{cfg.num_boxes}"))
    if cfg.num_ramps:
        items.append((_ramp_swatch, f"ramp x{cfg.num_ramps} (arrow: uphill)"))
    if env.num_objects:
        items += [(rect(BOX, HIDER, 3), f"L: locked by {h}s"),
                  (rect(BOX, SEEKER, 3), f"L: locked by {s}s"),
                  (None, "H: held")]
    items.append((bar(INNER_WALL, 4), "wall"))
    if cfg.door:
        items.append((bar(DOOR, 3), "door"))
    items += [(_cone_swatch, f"{s} view (walls, boxes, ramps block)"),
              (ring(SEEN, 2), f"{h} seen")]
    return items


def render_frames(env, states, size: int = 480, returns=None,
                  start: str | None = None) -> list[np.ndarray]:
    """Render each state as an ``(H, size, 3)`` uint8 top view (y up): a three-line header,
    the ``size`` x ``size`` floor, then the legend (``H`` = size + header + legend).

    ``returns`` (optional): per-step team rewards ``(T, 2)`` (or ``(T,)`` for the hiders)
    with ``T`` the number of states or one less (the first state has earned nothing); the
    header then shows both teams' running returns. ``start``: the header's last line, where
    the episode started (default ``"start: default distribution (rho_0)"``).
    """
    from zacl.viz.render import (
        DEFAULT_START,
        draw_legend,
        draw_row,
        fit_text,
        font_for,
        header_items,
        legend_rows,
        running_returns,
    )

    Image, ImageDraw = _pil()
    if size < 120:
        raise ValueError(f"size must be >= 120 pixels, got {size}")
    states = _as_list(env, states)
    if not states:
        raise ValueError("no states to render")
    cum = running_returns(returns, len(states))
    scale = size / ph.FLOOR
    nh = env.cfg.num_hiders
    lh = max(14, size // 26)
    font, small = font_for(lh), font_for(max(12, int(lh * 0.8)))
    y_top = 3 * lh
    legend = legend_rows(legend_items(env), font, size - 12, lh)
    height = y_top + size + 4 + len(legend) * lh + 4
    start = DEFAULT_START if start is None else start
    reach = cone_reach(env, states)
    half_cone = math.radians(env.cfg.vision_angle / 2)
    offsets = np.linspace(-half_cone, half_cone, CONE_RAYS)
    frames = []

    def P(x, y):
        return (float(x) * scale, float(y_top + size - y * scale))

    for fi, s in enumerate(states):
        s = jax.tree.map(np.asarray, s)
        img = Image.new("RGB", (size, height), (255, 255, 255))
        d = ImageDraw.Draw(img)
        d.rectangle([P(0, ph.FLOOR), P(ph.FLOOR, 0)], fill=FLOOR_COLOUR)
        # seekers' view cones, cut at the first occluder (under everything else)
        over = Image.new("RGBA", img.size, (0, 0, 0, 0))
        do = ImageDraw.Draw(over)
        for j, i in enumerate(range(nh, env.num_agents)):
            x, y = s.agent_pos[i]
            a = float(s.agent_angle[i])
            pts = [P(x, y)] + [P(x + rr * math.cos(a + t), y + rr * math.sin(a + t))
                               for t, rr in zip(offsets, reach[fi, j], strict=True)]
            do.polygon(pts, fill=CONE)
        img = Image.alpha_composite(img.convert("RGBA"), over).convert("RGB")
        d = ImageDraw.Draw(img)
        # outer walls
        for x0, y0, x1, y1 in ((0, 0, ph.LO, ph.FLOOR), (ph.HI, 0, ph.FLOOR, ph.FLOOR),
                               (0, 0, ph.FLOOR, ph.LO), (0, ph.HI, ph.FLOOR, ph.FLOOR)):
            d.rectangle([P(x0, y1), P(x1, y0)], fill=OUTER_WALL)
        # inner walls and door
        xlo, xhi, ylo, yhi = (np.asarray(w) for w in ph.wall_pieces(s.door_pos, env.half_gap))
        for w in range(4):
            if xhi[w] > xlo[w] and yhi[w] > ylo[w]:
                d.rectangle([P(xlo[w], yhi[w]), P(xhi[w], ylo[w])], fill=INNER_WALL)
        if env.cfg.door:
            cx, cy = s.door_pos
            g = env.half_gap
            if abs(cx - ph.WALL_C) < abs(cy - ph.WALL_C):
                d.line([P(cx, cy - g), P(cx, cy + g)], fill=DOOR, width=3)
            else:
                d.line([P(cx - g, cy), P(cx + g, cy)], fill=DOOR, width=3)
        # boxes and ramps
        nb = env.cfg.num_boxes
        for k in range(env.num_objects):
            x, y = s.obj_pos[k]
            a = float(s.obj_angle[k])
            ramp = k >= nb
            pts = [P(*p) for p in _square(x, y, a, env.half)]
            lock = int(s.lock_team[k])
            outline = TEAM_COLOURS[lock] if lock >= 0 else (80, 60, 30)
            d.polygon(pts, fill=RAMP if ramp else BOX, outline=outline,
                      width=4 if lock >= 0 else 1)
            if ramp:  # arrow uphill, along the local +x axis
                cs, sn = math.cos(a), math.sin(a)
                tail, head = P(x - 0.18 * cs, y - 0.18 * sn), P(x + 0.18 * cs, y + 0.18 * sn)
                d.line([tail, head], fill=RAMP_ARROW, width=2)
                left = P(x + 0.08 * cs - 0.07 * sn, y + 0.08 * sn + 0.07 * cs)
                right = P(x + 0.08 * cs + 0.07 * sn, y + 0.08 * sn - 0.07 * cs)
                d.polygon([head, left, right], fill=RAMP_ARROW)
            label = ("L" if lock >= 0 else "") + ("H" if np.any(s.held == k) else "")
            if label:  # beside the arrow, on the local -y side
                lx, ly = x + 0.12 * math.sin(a), y - 0.12 * math.cos(a)
                d.text(P(lx, ly), label, fill=outline if lock >= 0 else TEXT, font=font,
                       anchor="mm", stroke_width=2, stroke_fill=(255, 255, 255))
        # agents
        seen = np.asarray(env.seen_matrix(s)).any(axis=0)
        r = env.cfg.agent_radius
        for i in range(env.num_agents):
            x, y = s.agent_pos[i]
            col = HIDER if i < nh else SEEKER
            if i < nh and seen[i]:
                d.ellipse([P(x - r - 0.06, y + r + 0.06), P(x + r + 0.06, y - r - 0.06)],
                          outline=SEEN, width=3)
            d.ellipse([P(x - r, y + r), P(x + r, y - r)], fill=col, outline=(20, 20, 20))
            a = float(s.agent_angle[i])
            d.line([P(x, y), P(x + 1.6 * r * math.cos(a), y + 1.6 * r * math.sin(a))],
                   fill=TEXT, width=2)
            if s.agent_z[i] > 0.01:
                d.text(P(x + r, y + r + 0.05), f"z={float(s.agent_z[i]):.2f}", fill=col,
                       font=small, anchor="lb", stroke_width=2, stroke_fill=(255, 255, 255))
        # header: step and returns; phase; start
        t = int(s.t)
        draw_row(d, header_items(t, env.horizon, env.team_names, TEAM_COLOURS,
                                 None if cum is None else cum[fi]), font, 6, lh / 2, lh)
        if t < env.prep_steps:
            phase = (f"PREPARATION (steps 0-{env.prep_steps - 1}): {env.team_names[1]}s "
                     "frozen, no reward")
            colour = PREP
        else:
            phase = f"{env.team_names[0]} seen: {'yes' if seen.any() else 'no'}"
            if env.cfg.door and env.num_objects:
                phase += f"   door sealed: {'yes' if bool(env.door_sealed(s)) else 'no'}"
            colour = TEXT
        d.text((6, 1.5 * lh), fit_text(d, phase, font, size - 12), fill=colour, font=font,
               anchor="lm")
        d.text((6, 2.5 * lh), fit_text(d, start, font, size - 12), fill=TEXT, font=font,
               anchor="lm")
        draw_legend(d, legend, font, 6, y_top + size + 4, lh)
        frames.append(np.asarray(img, dtype=np.uint8))
    return frames


def save_gif(frames, path, fps: float = 10.0) -> None:
    """Write frames (HxWx3 uint8 arrays) to an animated GIF."""
    Image, _ = _pil()
    if not frames:
        raise ValueError("no frames to save")
    imgs = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames]
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 / fps),
                 loop=0)
