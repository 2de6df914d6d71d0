"""Top-view rendering of hide-and-seek states with Pillow (imported lazily).

>>> frames = render_frames(env, states)   # a list of states, or states stacked over time
>>> save_gif(frames, "episode.gif", fps=10)

Drawn: floor, outer and inner walls (the door is the gap, marked in yellow), box and ramp
footprints with their rotation (a ramp's arrow points uphill), locks as a thick outline in
the locking team's colour with an "L", held objects with an "H", agents (hiders blue,
seekers red) with a facing tick and their height when above the floor, each seeker's view
cone, hiders seen this step with a yellow ring, and a status line (t, preparation, seen).
"""

from __future__ import annotations

import math

import jax
import numpy as np

from zacl.envs.hide_and_seek import physics as ph

HIDER = (40, 110, 230)
SEEKER = (220, 50, 40)
TEAM_COLOURS = (HIDER, SEEKER)


def _pil():
    try:
        from PIL import Image, ImageDraw
    except ImportError as e:  # pragma: no cover - Pillow ships with matplotlib
        raise ImportError("rendering needs Pillow: pip install pillow (or matplotlib)") from e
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


def render_frames(env, states, size: int = 480) -> list[np.ndarray]:
    """Render each state as an ``(size, size + 40, 3)`` uint8 top view (y up)."""
    Image, ImageDraw = _pil()
    scale = size / ph.FLOOR
    nh = env.cfg.num_hiders
    frames = []

    def P(x, y):
        return (float(x) * scale, float(size - y * scale))

    for s in _as_list(env, states):
        s = jax.tree.map(np.asarray, s)
        img = Image.new("RGB", (size, size + 40), (245, 245, 240))
        over = Image.new("RGBA", img.size, (0, 0, 0, 0))
        d = ImageDraw.Draw(img)
        do = ImageDraw.Draw(over)
        # outer walls
        d.rectangle([P(0, ph.FLOOR), P(ph.FLOOR, ph.LO)], outline=(60, 60, 60))
        for x0, y0, x1, y1 in ((0, 0, ph.LO, ph.FLOOR), (ph.HI, 0, ph.FLOOR, ph.FLOOR),
                               (0, 0, ph.FLOOR, ph.LO), (0, ph.HI, ph.FLOOR, ph.FLOOR)):
            d.rectangle([P(x0, y1), P(x1, y0)], fill=(90, 90, 90))
        # inner walls and door
        xlo, xhi, ylo, yhi = (np.asarray(w) for w in ph.wall_pieces(s.door_pos, env.half_gap))
        for w in range(4):
            if xhi[w] > xlo[w] and yhi[w] > ylo[w]:
                d.rectangle([P(xlo[w], yhi[w]), P(xhi[w], ylo[w])], fill=(40, 120, 60))
        if env.cfg.door:
            cx, cy = s.door_pos
            g = env.half_gap
            if abs(cx - ph.WALL_C) < abs(cy - ph.WALL_C):
                d.line([P(cx, cy - g), P(cx, cy + g)], fill=(240, 200, 0), width=2)
            else:
                d.line([P(cx - g, cy), P(cx + g, cy)], fill=(240, 200, 0), width=2)
        # seekers' view cones (under everything else)
        half_cone = math.radians(env.cfg.vision_angle / 2)
        for i in range(nh, env.num_agents):
            x, y = s.agent_pos[i]
            a = float(s.agent_angle[i])
            R = 8.0
            pts = [P(x, y)] + [P(x + R * math.cos(a + t), y + R * math.sin(a + t))
                               for t in np.linspace(-half_cone, half_cone, 12)]
            do.polygon(pts, fill=SEEKER + (28,))
        img = Image.alpha_composite(img.convert("RGBA"), over).convert("RGB")
        d = ImageDraw.Draw(img)
        # boxes and ramps
        nb = env.cfg.num_boxes
        for k in range(env.num_objects):
            x, y = s.obj_pos[k]
            a = float(s.obj_angle[k])
            ramp = k >= nb
            pts = [P(*p) for p in _square(x, y, a, env.half)]
            lock = int(s.lock_team[k])
            outline = TEAM_COLOURS[lock] if lock >= 0 else (80, 60, 30)
            fill = (215, 190, 140) if ramp else (180, 120, 60)
            d.polygon(pts, fill=fill, outline=outline, width=4 if lock >= 0 else 1)
            if ramp:  # arrow uphill, along the local +x axis
                cs, sn = math.cos(a), math.sin(a)
                tail, head = P(x - 0.18 * cs, y - 0.18 * sn), P(x + 0.18 * cs, y + 0.18 * sn)
                d.line([tail, head], fill=(90, 70, 30), width=2)
                left = P(x + 0.08 * cs - 0.07 * sn, y + 0.08 * sn + 0.07 * cs)
                right = P(x + 0.08 * cs + 0.07 * sn, y + 0.08 * sn - 0.07 * cs)
                d.polygon([head, left, right], fill=(90, 70, 30))
            label = ("L" if lock >= 0 else "") + ("H" if np.any(s.held == k) else "")
            if label:
                d.text(P(x - 0.1, y + 0.12), label, fill=outline if lock >= 0 else (0, 0, 0))
        # agents
        seen = np.asarray(env.seen_matrix(s)).any(axis=0)
        r = env.cfg.agent_radius
        for i in range(env.num_agents):
            x, y = s.agent_pos[i]
            col = HIDER if i < nh else SEEKER
            if i < nh and seen[i]:
                d.ellipse([P(x - r - 0.06, y + r + 0.06), P(x + r + 0.06, y - r - 0.06)],
                          outline=(240, 200, 0), width=3)
            d.ellipse([P(x - r, y + r), P(x + r, y - r)], fill=col, outline=(20, 20, 20))
            a = float(s.agent_angle[i])
            d.line([P(x, y), P(x + 1.6 * r * math.cos(a), y + 1.6 * r * math.sin(a))],
                   fill=(0, 0, 0), width=2)
            if s.agent_z[i] > 0.01:
                d.text(P(x + r, y + r + 0.1), f"z={float(s.agent_z[i]):.2f}", fill=col)
        t = int(s.t)
        status = f"t={t}/{env.horizon}  {'PREP ' if t < env.prep_steps else ''}"
        status += f"seen={'yes' if seen.any() else 'no'}  door_sealed="
        status += "yes" if bool(env.door_sealed(s)) else "no"
        d.text((6, size + 12), status, fill=(0, 0, 0))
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
