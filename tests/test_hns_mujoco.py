"""Hide-and-seek physics against MuJoCo, an engine nobody here wrote (HNS.md point 6).

A MuJoCo scene rebuilds the original's set-up with this env's parameters: an agent sphere
(radius 0.15 m, mass 1) on two damped slide joints driven by a motor, so that full force
reaches 7.9 m/s with the 0.2 s time constant; a free 0.5 m box of twice its mass on a floor
with Coulomb friction 0.2 under the original's gravity 50 m/s^2 (10 m/s^2 of sliding
deceleration); the face of the vertical inner wall as a plane; MuJoCo steps of 0.005 s,
15 per env step, as in the original. The same scripted pushes run in both; the tolerances
are what the position-projection contacts of this env reach (docs/hide_and_seek.md).

Frictionless contacts get friction 1e-3 in MuJoCo: with exactly zero a box squeezed between
an agent and the wall is ejected (the solver diverges).
"""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from test_hide_and_seek import T, _env, acts, rollout, scene  # noqa: E402

WALL_FACE = 3.05  # the vertical inner wall's face towards x < 3.1
SUBSTEPS = 15  # MuJoCo steps of 0.005 s per env step (0.075 s)


def _mujoco_scene(agent_x, box_x, y=1.5, wall=False):
    cfg = _env().cfg
    damping = cfg.agent_mass / cfg.speed_tau
    mu = cfg.floor_decel / cfg.gravity
    wall_geom = (f'<geom type="plane" pos="{WALL_FACE} {y} 0.25" zaxis="-1 0 0" size="3 3 0.1" '
                 'friction="0.001 0 0"/>' if wall else "")
    xml = f"""
<mujoco>
  <option timestep="0.005" gravity="0 0 -{cfg.gravity}" integrator="implicitfast"/>
  <worldbody>
    <geom type="plane" size="10 10 0.1" contype="1" conaffinity="1" friction="{mu} 0 0"/>
    {wall_geom}
    <body pos="{agent_x} {y} {cfg.agent_radius}">
      <joint name="ax" type="slide" axis="1 0 0" damping="{damping}"/>
      <joint name="ay" type="slide" axis="0 1 0" damping="{damping}"/>
      <geom type="sphere" size="{cfg.agent_radius}" mass="{cfg.agent_mass}" contype="2"
            conaffinity="2" friction="0.001 0 0"/>
    </body>
    <body pos="{box_x} {y} 0.25">
      <freejoint/>
      <geom type="box" size="0.25 0.25 0.25" mass="{cfg.box_mass}" contype="3"
            conaffinity="3" friction="0.001 0 0"/>
    </body>
  </worldbody>
  <actuator><motor joint="ax"/><motor joint="ay"/></actuator>
</mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    return model, mujoco.MjData(model)


def _mujoco_run(agent_x, box_x, force, wall=False, y=1.5):
    """``force`` (T,) in [-1, 1] along x per env step -> per env step: agent x, agent
    x-velocity, box x, box x-velocity (after the step)."""
    cfg = _env().cfg
    model, data = _mujoco_scene(agent_x, box_x, y=y, wall=wall)
    full = cfg.agent_mass * cfg.max_speed / cfg.speed_tau
    mujoco.mj_forward(model, data)
    out = []
    for u in force:
        data.ctrl[:] = [u * full, 0.0]
        for _ in range(SUBSTEPS):
            mujoco.mj_step(model, data)
        # slide joints hold displacements; the free joint holds the box's world position
        out.append((agent_x + data.qpos[0], data.qvel[0], data.qpos[2], data.qvel[2]))
    return np.array(out).T


def _env_run(agent_x, box_x, x_actions, door=(4.5, 3.1), y=1.5):
    env = _env()
    others, ramp = ([(1.0, 3.5), (0.4, 3.0)], (2.0, 2.0)) if y > 4 else (
        [(1.0, 4.6), (1.0, 3.5)], (1.0, 5.4))
    s = scene(env, [(agent_x, y)] + others, objs=[(box_x, y), ramp], door=door)
    a = np.stack([acts(env, a0=(x, 5, 5, 0, 0)) for x in x_actions])
    nxt, *_ = rollout(s, a)
    return (nxt.agent_pos[:, 0, 0], nxt.agent_vel[:, 0, 0], nxt.obj_pos[:, 0, 0],
            nxt.obj_vel[:, 0, 0])


def test_free_running_speed_matches_mujoco():
    """Full force along y = 5 (above the room) for 10 steps, before the agent reaches the
    box at the far end."""
    _, v_mj, _, _ = _mujoco_run(0.4, 5.55, np.ones(10), y=5.0)
    _, v_env, _, _ = _env_run(0.4, 5.55, [10] * T, y=5.0)
    np.testing.assert_allclose(v_env[:10], v_mj, rtol=0.02)
    assert v_mj[-1] > 0.97 * _env().cfg.max_speed


def test_pushing_a_box_and_its_slide_match_mujoco():
    """From contact, full force for 8 steps, then none: the box's speed while pushed and the
    distance it slides on once released. (Before agents touching an object integrated their
    drag with explicit Euler, this env's push ran 9% behind MuJoCo here.)"""
    agent_x, box_x = 0.45, 0.85  # touching
    force = np.r_[np.ones(8), np.zeros(T - 8)]
    _, _, x_mj, v_mj = _mujoco_run(agent_x, box_x, force)
    _, _, x_env, v_env = _env_run(agent_x, box_x, [10] * 8 + [5] * (T - 8))
    # pushed: both follow the analytic two-body curve (v_inf 3.9 m/s, time constant 0.6 s)
    cfg = _env().cfg
    t = np.arange(1, 9) * cfg.dt
    analytic = 3.9 * (1 - np.exp(-t / 0.6))
    np.testing.assert_allclose(v_mj[3:8], analytic[3:], rtol=0.05)
    np.testing.assert_allclose(v_env[3:8], v_mj[3:8], rtol=0.05)
    # released: both slide on and stop under the Coulomb law, v^2 / (2 * 10 m/s^2) (MuJoCo's
    # soft friction slides about 6% further, this env's discrete substeps about 5% less)
    coulomb = 1.0 / (2 * cfg.floor_decel)
    slide_mj, slide_env = x_mj[-1] - x_mj[7], x_env[-1] - x_env[7]
    np.testing.assert_allclose(slide_mj / v_mj[7] ** 2, coulomb, rtol=0.08)
    np.testing.assert_allclose(slide_env / v_env[7] ** 2, coulomb, rtol=0.08)
    assert abs(v_mj[-1]) < 0.01 and v_env[-1] == 0.0


def test_a_box_pushed_into_the_wall_stops_at_its_face_as_in_mujoco():
    """Full force from 5 cm behind the box, whose front is 0.75 m from the vertical inner
    wall: in both engines the box comes to rest against the wall face and the agent against
    the box."""
    door = (3.1, 2.6)  # a door on the vertical wall, away from the push (the wall spans y=1.5)
    ax_mj, _, x_mj, v_mj = _mujoco_run(1.6, 2.05, np.ones(T), wall=True)
    ax_env, _, x_env, v_env = _env_run(1.6, 2.05, [10] * T, door=door)
    rest_box = WALL_FACE - 0.25
    rest_agent = rest_box - 0.25 - _env().cfg.agent_radius
    assert abs(x_mj[-1] - rest_box) < 0.005 and abs(ax_mj[-1] - rest_agent) < 0.005
    assert abs(x_env[-1] - rest_box) < 0.01 and abs(ax_env[-1] - rest_agent) < 0.015
    assert abs(v_mj[-1]) < 0.01 and abs(v_env[-1]) < 0.01
    # it arrives at about the same time (within one env step)
    first = lambda x: int(np.argmax(x > rest_box - 0.01))  # noqa: E731
    assert abs(first(x_mj) - first(x_env)) <= 1


def test_a_push_weaker_than_floor_friction_does_not_move_the_box_in_either():
    """40% force (15.8 N against 20 N of friction) from 5 cm behind the box: after the first
    contact the box stops in both engines (MuJoCo's soft friction lets it creep at 4 mm/s;
    here it does not move at all)."""
    _, _, x_mj, v_mj = _mujoco_run(0.4, 0.85, np.full(T, 0.4))
    _, _, x_env, v_env = _env_run(0.4, 0.85, [7] * T)
    assert x_mj[-1] - 0.85 < 0.06 and x_env[-1] - 0.85 < 0.06
    assert abs(v_mj[-1]) < 0.01 and abs(v_env[-1]) < 0.01
    np.testing.assert_allclose(x_mj[-1], x_mj[T // 2], atol=0.01)
    np.testing.assert_array_equal(x_env[T // 2:], x_env[-1])
