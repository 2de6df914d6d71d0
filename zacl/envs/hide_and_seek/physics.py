"""Planar rigid-body contacts with a 2.5D height layer for the hide-and-seek quadrant game.

Every function here works on one environment (small fixed-size arrays; Python loops over
the handful of entities, unrolled at trace time, and 4-trip ``lax.scan``s over the wall
pieces) and is batched by the caller with ``jax.vmap``. Geometry (metres, the floor is
``[0, 6]^2``):

- the outer walls are a hard boundary: centres are clamped into the playable area
  ``[0.15, 5.85]^2`` (minus each body's half extent);
- the room's two inner walls (0.1 m thick, 0.5 m high) are held as four axis-aligned pieces,
  two per wall; the door is the gap between the two pieces of one wall (on the other wall the
  two pieces coincide and form the whole wall);
- boxes and ramps are oriented squares (``half`` = 0.25 m) resting on the floor;
- agents are discs of radius 0.15 m with a height ``z`` (the bottom of the sphere).

Contacts are resolved by position projection (PBD style): bodies move, overlaps are pushed
apart in proportion to inverse masses, and velocities are recomputed from the displacement.
"""

from __future__ import annotations

import functools
import operator

import jax
import jax.numpy as jnp
import numpy as np

# ---- fixed layout of the quadrant scenario (metres) ----------------------------------------
FLOOR = 6.0
LO, HI = 0.15, 5.85  # playable area (inside the outer walls)
WALL_C = 3.1  # centre line of both inner walls (vertical: x = 3.1, horizontal: y = 3.1)
WALL_HW = 0.05  # half thickness of the inner walls
# Along-wall extent of the full inner walls (they end inside the outer wall / at the corner).
V_SPAN = (0.05, 3.15)  # vertical wall, along y
H_SPAN = (3.05, 5.95)  # horizontal wall, along x
# Room interior (for statistics and spawning): x in [3.15, 5.85], y in [0.15, 3.05].
ROOM_X0, ROOM_Y1 = WALL_C + WALL_HW, WALL_C - WALL_HW
# Valid door centres: along the vertical wall y in [DOOR_V_LO, DOOR_V_HI] (with half gap g),
# along the horizontal wall x in [DOOR_H_LO, DOOR_H_HI].


def door_ranges(half_gap: float):
    """Ranges of door centres: (vertical wall y-range, horizontal wall x-range)."""
    return (LO + half_gap, ROOM_Y1 - half_gap), (ROOM_X0 + half_gap, HI - half_gap)


def door_on_vertical(door_pos):
    """True if the door centre lies on the vertical inner wall (x = 3.1)."""
    return jnp.abs(door_pos[0] - WALL_C) < jnp.abs(door_pos[1] - WALL_C)


def wall_pieces(door_pos, half_gap: float):
    """The four inner wall pieces as AABBs ``(xlo, xhi, ylo, yhi)``, each shape (4,).

    Pieces 0, 1 belong to the vertical wall, 2, 3 to the horizontal wall. With
    ``half_gap == 0`` (no door) both pieces of each wall are the whole wall.
    """
    on_v = door_on_vertical(door_pos)
    g = half_gap
    v0, v1 = V_SPAN
    h0, h1 = H_SPAN
    cy = jnp.clip(door_pos[1], v0, v1)
    cx = jnp.clip(door_pos[0], h0, h1)
    if g > 0:
        va_hi = jnp.where(on_v, cy - g, v1)
        vb_lo = jnp.where(on_v, cy + g, v0)
        ha_hi = jnp.where(on_v, h1, cx - g)
        hb_lo = jnp.where(on_v, h0, cx + g)
    else:
        va_hi, vb_lo = jnp.asarray(v1), jnp.asarray(v0)
        ha_hi, hb_lo = jnp.asarray(h1), jnp.asarray(h0)
    wl, wh = WALL_C - WALL_HW, WALL_C + WALL_HW
    xlo = jnp.stack([wl, wl, jnp.asarray(h0), hb_lo])
    xhi = jnp.stack([wh, wh, ha_hi, jnp.asarray(h1)])
    ylo = jnp.stack([jnp.asarray(v0), vb_lo, wl, wl])
    yhi = jnp.stack([va_hi, jnp.asarray(v1), wh, wh])
    return (xlo.astype(jnp.float32), xhi.astype(jnp.float32), ylo.astype(jnp.float32),
            yhi.astype(jnp.float32))


def in_room(x, y):
    return (x > ROOM_X0) & (y < ROOM_Y1)


# jax 0.10's XLA:CPU hands a batched ``reduce`` over an axis of 2-3 entries to a library
# (YNNPACK) kernel that costs more than the arithmetic around it: unrolled additions fuse into
# the surrounding loop and the step runs 1.3x faster. On jax 0.12 the reduce is the faster
# form (unrolled, the step is 1.4x slower). Measured at batch 4096 on the 2-core VM.
_UNROLL_SUMS = jax.__version_info__ < (0, 11)


def _unrolled(x, axis: int, op, empty):
    """Reduce ``x`` over a small static axis as a chain of ``op`` (``empty``: the value for a
    zero-size axis)."""
    n = x.shape[axis]
    if n == 0:
        ax = axis % x.ndim
        return jnp.full(x.shape[:ax] + x.shape[ax + 1:], empty)
    parts = [jax.lax.index_in_dim(x, i, axis, keepdims=False) for i in range(n)]
    return functools.reduce(op, parts)


def fsum(x, axis: int):
    """Sum over a small static axis (the fastest form on this jax version, see above)."""
    if not _UNROLL_SUMS:
        return jnp.sum(x, axis=axis)
    return _unrolled(x, axis, operator.add, jnp.zeros((), x.dtype))


def fany(x, axis: int):
    """``jnp.any`` over a small static axis as a chain of ``|`` (a batched boolean reduce
    over 2-3 entries is a kernel of its own on XLA:CPU; the ors fuse with their inputs)."""
    return _unrolled(x, axis, operator.or_, False)


# ---- disc versus thin wall piece ------------------------------------------------------------
def disc_wall(a, t, t_prev, s0, s1, radius, active):
    """Push a disc out of one wall piece (a capsule along the wall's axis).

    ``a`` is the disc centre's coordinate along the wall, ``t`` across it (``t_prev`` the
    across coordinate before this substep's move); the wall's centre line is ``WALL_C`` and its
    along-axis extent ``[s0, s1]``. Inside the span the disc is put back on the side it came
    from (no tunnelling whatever the speed); beyond the span the rounded end pushes radially.
    Returns the new ``(a, t)``.
    """
    R = radius + WALL_HW
    e0, e1 = s0 + WALL_HW, jnp.maximum(s1 - WALL_HW, s0 + WALL_HW)
    in_span = (a >= e0) & (a <= e1)
    side = jnp.where(t_prev >= WALL_C, 1.0, -1.0)
    need_span = in_span & (side * (t - WALL_C) < R)
    t_span = jnp.where(need_span, WALL_C + side * R, t)
    ca = jnp.clip(a, e0, e1)
    da, dt = a - ca, t - WALL_C
    dist = jnp.sqrt(da * da + dt * dt + 1e-12)
    need_cap = (~in_span) & (dist < R)
    scale = R / dist
    a_new = jnp.where(need_cap, ca + da * scale, a)
    t_new = jnp.where(in_span, t_span, jnp.where(need_cap, WALL_C + dt * scale, t))
    a_new = jnp.where(active, a_new, a)
    t_new = jnp.where(active, t_new, t)
    return a_new, t_new


# ---- disc versus oriented square -----------------------------------------------------------
def disc_obb(px, py, radius, cx, cy, cs, sn, half):
    """Penetration of a disc into an oriented square.

    Returns ``(pen, nx, ny, qx)``: penetration depth (> 0 when overlapping), the world unit
    normal pointing from the square towards the disc, and the local x coordinate of the
    square's point closest to the disc centre (used for the ramp's height there).
    """
    dx, dy = px - cx, py - cy
    lx = cs * dx + sn * dy
    ly = -sn * dx + cs * dy
    qx = jnp.clip(lx, -half, half)
    qy = jnp.clip(ly, -half, half)
    ex, ey = lx - qx, ly - qy
    d2 = ex * ex + ey * ey
    outside = d2 > 1e-12
    dist = jnp.sqrt(d2 + 1e-12)
    # outside: along the separation; inside: through the nearest face
    fx, fy = half - jnp.abs(lx), half - jnp.abs(ly)
    use_x = fx < fy
    sx = jnp.where(lx >= 0, 1.0, -1.0)
    sy = jnp.where(ly >= 0, 1.0, -1.0)
    nlx = jnp.where(outside, ex / dist, jnp.where(use_x, sx, 0.0))
    nly = jnp.where(outside, ey / dist, jnp.where(use_x, 0.0, sy))
    pen = jnp.where(outside, radius - dist, jnp.minimum(fx, fy) + radius)
    nx = cs * nlx - sn * nly
    ny = sn * nlx + cs * nly
    return pen, nx, ny, qx


def point_in_obb(px, py, cx, cy, cs, sn, half):
    """Whether a point lies in an oriented square, and its local x coordinate."""
    dx, dy = px - cx, py - cy
    lx = cs * dx + sn * dy
    ly = -sn * dx + cs * dy
    return (jnp.abs(lx) <= half) & (jnp.abs(ly) <= half), lx


def point_obb_dist(px, py, cx, cy, cs, sn, half):
    """Distance from a point to an oriented square (0 inside)."""
    dx, dy = px - cx, py - cy
    lx = cs * dx + sn * dy
    ly = -sn * dx + cs * dy
    ex = jnp.maximum(jnp.abs(lx) - half, 0.0)
    ey = jnp.maximum(jnp.abs(ly) - half, 0.0)
    return jnp.sqrt(ex * ex + ey * ey)


# ---- oriented box versus oriented box (separating axes) ------------------------------------
def obb_obb(c1x, c1y, cs1, sn1, h1x, h1y, c2x, c2y, cs2, sn2, h2x, h2y):
    """Minimum-overlap separating axis of two oriented rectangles.

    Returns ``(overlap, nx, ny)`` with the unit normal pointing from body 1 to body 2;
    ``overlap > 0`` means they intersect by that depth along the normal.
    """
    dx, dy = c2x - c1x, c2y - c1y
    axes = ((cs1, sn1), (-sn1, cs1), (cs2, sn2), (-sn2, cs2))
    best = None
    for ax, ay in axes:
        r1 = h1x * jnp.abs(cs1 * ax + sn1 * ay) + h1y * jnp.abs(-sn1 * ax + cs1 * ay)
        r2 = h2x * jnp.abs(cs2 * ax + sn2 * ay) + h2y * jnp.abs(-sn2 * ax + cs2 * ay)
        proj = dx * ax + dy * ay
        ov = r1 + r2 - jnp.abs(proj)
        sgn = jnp.where(proj >= 0, 1.0, -1.0)
        cand = (ov, ax * sgn, ay * sgn)
        if best is None:
            best = cand
        else:
            take = cand[0] < best[0]
            best = tuple(jnp.where(take, c, b) for c, b in zip(cand, best, strict=True))
    return best


def obb_extent(cs, sn, half):
    """Half extents of an oriented square's axis-aligned bounding box."""
    e = half * (jnp.abs(cs) + jnp.abs(sn))
    return e, e


# ---- all four inner wall pieces, one after another -------------------------------------------
# The pieces are applied in sequence (Gauss-Seidel) inside a 4-trip loop. The loop body is a
# fusion boundary: written as a Python loop, XLA:CPU fuses the chain of corrections into one
# kernel that re-evaluates shared sub-expressions, and its cost grows about 12x per piece.
_IS_VERTICAL = np.array([True, True, False, False])


def objects_walls(ox, oy, cs, sn, half, movable, walls):
    """Push oriented squares out of the four wall pieces (``walls`` as from
    :func:`wall_pieces`); ``movable`` (no,) marks objects that may move."""
    xlo, xhi, ylo, yhi = walls

    def piece(c, w):
        ox, oy = c
        wxlo, wxhi, wylo, wyhi = w
        ov, nx, ny = obb_obb(ox, oy, cs, sn, half, half, 0.5 * (wxlo + wxhi),
                             0.5 * (wylo + wyhi), 1.0, 0.0, 0.5 * (wxhi - wxlo),
                             0.5 * (wyhi - wylo))
        d = jnp.where((ov > 0) & movable, ov, 0.0)
        return (ox - d * nx, oy - d * ny), None

    (ox, oy), _ = jax.lax.scan(piece, (ox, oy), (xlo, xhi, ylo, yhi))
    return ox, oy


def discs_walls(px, py, p0, radius, active, walls):
    """Push discs (centres ``px, py``; ``p0`` the centres before this substep's move) out of
    the four wall pieces; ``active`` marks discs low enough to hit a wall."""
    xlo, xhi, ylo, yhi = walls
    s0 = jnp.where(_IS_VERTICAL, ylo, xlo)
    s1 = jnp.where(_IS_VERTICAL, yhi, xhi)

    def piece(c, w):
        px, py = c
        vert, lo, hi = w
        a = jnp.where(vert, py, px)  # along the piece
        t = jnp.where(vert, px, py)  # across it
        t_prev = jnp.where(vert, p0[:, 0], p0[:, 1])
        a, t = disc_wall(a, t, t_prev, lo, hi, radius, active)
        return (jnp.where(vert, t, a), jnp.where(vert, a, t)), None

    (px, py), _ = jax.lax.scan(piece, (px, py), (jnp.asarray(_IS_VERTICAL), s0, s1))
    return px, py
