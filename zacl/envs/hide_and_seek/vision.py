"""Line of sight: a segment between two eye points against prisms with heights.

A segment ``a -> b`` (3D points) is blocked by an obstacle when, over the part of the segment
whose ground projection crosses the obstacle's footprint, the segment passes below the
obstacle's top. Walls and boxes are flat-topped prisms; a ramp is a wedge whose top rises
linearly along its local x axis; agents are vertical cylinders (their sphere's extent).
All functions broadcast over their arguments.
"""

from __future__ import annotations

import jax.numpy as jnp

_EPS = 1e-7


def _slab(a, d, lo, hi):
    """Parameter interval where ``a + t d`` lies in ``[lo, hi]`` (a 1D slab)."""
    small = jnp.abs(d) < _EPS
    inv = 1.0 / jnp.where(small, _EPS, d)
    t1, t2 = (lo - a) * inv, (hi - a) * inv
    inside = (a >= lo) & (a <= hi)
    tlo = jnp.where(small, jnp.where(inside, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
    thi = jnp.where(small, jnp.where(inside, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
    return tlo, thi


def _clip_interval(ax, ay, dx, dy, xlo, xhi, ylo, yhi):
    tx0, tx1 = _slab(ax, dx, xlo, xhi)
    ty0, ty1 = _slab(ay, dy, ylo, yhi)
    t0 = jnp.maximum(jnp.maximum(tx0, ty0), 0.0)
    t1 = jnp.minimum(jnp.minimum(tx1, ty1), 1.0)
    return t0, t1, t0 < t1


def seg_aabb_blocked(ax, ay, az, bx, by, bz, xlo, xhi, ylo, yhi, top):
    """Whether the segment passes through an axis-aligned prism ``[0, top]``."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    t0, t1, hit = _clip_interval(ax, ay, dx, dy, xlo, xhi, ylo, yhi)
    zmin = jnp.minimum(az + t0 * dz, az + t1 * dz)
    return hit & (zmin < top)


def seg_obb_blocked(ax, ay, az, bx, by, bz, cx, cy, cs, sn, half, top, wedge):
    """Whether the segment passes through an oriented square prism (or wedge).

    For a wedge (a ramp) the top is ``top * (u + half) / (2 half)`` at local x ``u``.
    """
    # to the obstacle's frame
    ux, uy = ax - cx, ay - cy
    vx, vy = bx - cx, by - cy
    lax, lay = cs * ux + sn * uy, -sn * ux + cs * uy
    lbx, lby = cs * vx + sn * vy, -sn * vx + cs * vy
    dx, dy, dz = lbx - lax, lby - lay, bz - az
    t0, t1, hit = _clip_interval(lax, lay, dx, dy, -half, half, -half, half)
    z0, z1 = az + t0 * dz, az + t1 * dz
    if wedge:
        h0 = top * (lax + t0 * dx + half) / (2 * half)
        h1 = top * (lax + t1 * dx + half) / (2 * half)
        below = (z0 < h0) | (z1 < h1)
    else:
        below = jnp.minimum(z0, z1) < top
    return hit & below


def seg_cyl_blocked(ax, ay, az, bx, by, bz, cx, cy, radius, zlo, zhi):
    """Whether the segment passes through a vertical cylinder (an agent)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    d2 = dx * dx + dy * dy + _EPS
    t = jnp.clip(((cx - ax) * dx + (cy - ay) * dy) / d2, 0.0, 1.0)
    px, py = ax + t * dx - cx, ay + t * dy - cy
    z = az + t * dz
    return (px * px + py * py < radius * radius) & (z >= zlo) & (z <= zhi)


def in_cone(px, py, cs, sn, qx, qy, cos_half):
    """Whether ``q`` lies within the view cone of an observer at ``p`` facing ``(cs, sn)``."""
    dx, dy = qx - px, qy - py
    dist = jnp.sqrt(dx * dx + dy * dy + 1e-12)
    return cs * dx + sn * dy >= cos_half * dist
