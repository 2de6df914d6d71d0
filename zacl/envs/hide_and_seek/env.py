"""The hide-and-seek quadrant game (Baker et al. 2020) as a pure-JAX 2.5D simulation.

Team 0 are the hiders, team 1 the seekers (agents ``0 .. num_hiders-1`` are hiders). Objects
are held in one list, the boxes first (``0 .. num_boxes-1``), then the ramps. See
``docs/hide_and_seek.md`` for the game, every simplification and the calibrations.

Actions (``action_dims = (11, 11, 11, 2, 2)``, int32 of shape ``(num_agents, 5)``): x force,
y force (world frame), torque, each in 11 bins where bin 5 is zero and bins 0 / 10 are full
negative / positive; grab (hold 1 to keep holding); lock (1 locks what is in reach, 0 next to
an object your team locked unlocks it, as Baker's ``all_lock_team_specific``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from zacl.envs.base import InvalidStateError, TeamEnv, check_state_shapes, take_rows, typed_kwargs
from zacl.envs.hide_and_seek import physics as ph
from zacl.envs.hide_and_seek import vision as vi

F32 = jnp.float32
#: compute the objects' cos and sin in the contact solver as their own buffers (see
#: ``_contacts``); read when a step is traced, switchable only for
#: ``benchmarks/contact_forces.py``
TRIG_BARRIER = True
AGENT_FEATURES = ("x", "y", "vx", "vy", "cos", "sin", "angvel", "z", "is_hider", "is_seeker",
                  "holding")
OBJECT_FEATURES = ("x", "y", "vx", "vy", "cos", "sin", "angvel", "locked_by_hider",
                   "locked_by_seeker", "locked_by_my_team", "held", "is_ramp")
GLOBAL_FEATURES = ("door_x", "door_y", "door_on_vertical_wall", "time", "in_prep",
                   "prep_left")
PREP_STATS = ("box_max_move_prep", "ramp_max_move_prep", "box_locks_prep", "ramp_locks_prep",
              "door_sealed_prep", "ramp_locked_by_hiders_prep", "ramp_in_room_prep")
#: Weights of the curriculum's state vector (``state_vector``, ``state_features="full"``),
#: each in metres per unit so that a component reads as a length: a velocity counts as the
#: distance covered in this time (s), a facing or object angle as a unit vector of this
#: length, a lock or hold flag as a step of this length. The whole vector is then multiplied
#: by the config's ``state_scale``. Chosen by measurement (``benchmarks/buffer_packing.py``,
#: ``docs/hide_and_seek.md``, "The curriculum's state vector").
STATE_VELOCITY_TIME = 0.5
STATE_ANGLE_LENGTH = 1.0
STATE_FLAG_LENGTH = 1.0


@struct.dataclass
class HNSStats:
    """Per-episode statistics accumulated in the state (reset by ``episode_start``)."""

    obj_start: jax.Array  # (num_objects, 2) object positions at the episode start
    prep: jax.Array  # (7,) PREP_STATS, running during preparation, frozen at its end
    in_room_sum: jax.Array  # () sum over steps of the fraction of hiders in the room
    seeker_max_z: jax.Array  # () highest seeker height this episode
    seen_from_height: jax.Array  # () 1 once a seeker above 0.4 m saw a hider
    seen_any: jax.Array  # () 1 once a hider was seen after preparation
    seen_steps: jax.Array  # () number of steps after preparation with a hider seen
    steps: jax.Array  # () steps accumulated in this episode
    live_steps: jax.Array  # () steps accumulated after preparation


@struct.dataclass
class HNSState:
    agent_pos: jax.Array  # (na, 2) metres
    agent_vel: jax.Array  # (na, 2) m/s
    agent_angle: jax.Array  # (na,) facing, radians
    agent_angvel: jax.Array  # (na,) rad/s
    agent_z: jax.Array  # (na,) height of the bottom of the agent's sphere
    agent_vz: jax.Array  # (na,) vertical velocity (0 while standing)
    held: jax.Array  # (na,) int32: index of the held object, -1 for none
    grab_offset: jax.Array  # (na, 2) held object's centre in the agent's frame
    grab_angle: jax.Array  # (na,) held object's angle minus the agent's angle
    obj_pos: jax.Array  # (no, 2) boxes first, then ramps
    obj_vel: jax.Array  # (no, 2)
    obj_angle: jax.Array  # (no,) a ramp rises along its local +x axis
    obj_angvel: jax.Array  # (no,)
    lock_team: jax.Array  # (no,) int32: -1 unlocked, else the team that locked it
    door_pos: jax.Array  # (2,) door centre, on one inner wall
    t: jax.Array  # () int32 steps taken in this episode
    stats: HNSStats


@dataclass(frozen=True)
class HideAndSeekConfig:
    num_hiders: int = 2
    num_seekers: int = 1
    num_boxes: int = 1
    num_ramps: int = 1
    horizon: int = 80
    prep_fraction: float = 0.4
    door: bool = True
    door_width: float = 0.7
    dt: float = 0.075  # one env step (the original's 15 substeps of 0.005 s)
    n_substeps: int = 3
    unroll_substeps: bool = False  # unrolled: faster steps, much slower compilation
    agent_radius: float = 0.15
    agent_mass: float = 1.0
    # Full force on one axis reaches this terminal speed (HNS.md point 6, MuJoCo replica).
    max_speed: float = 7.9
    speed_tau: float = 0.2  # velocity time constant (s) of the linear drag
    max_turn_rate: float = 8.0  # terminal angular speed at full torque (rad/s)
    turn_tau: float = 0.2
    box_size: float = 0.5
    box_mass: float = 2.0
    ramp_mass: float = 2.0
    ramp_height: float = 0.5
    wall_height: float = 0.5
    gravity: float = 50.0  # the original's gravity (0, 0, -50)
    floor_decel: float = 10.0  # box_floor_friction 0.2 x gravity 50, m/s^2
    floor_ang_decel: float = 10.0  # rad/s^2
    grab_radius: float = 0.25  # the original's lock_grab_radius
    lock_radius: float = 0.25
    vision_angle: float = 135.0  # degrees, full cone
    climb_tol: float = 0.1  # step height an agent walks up without a slope
    box_surfing: bool = False
    hider_frozen: bool = False  # Ramp-Use: the hiders' actions are ignored
    hider_spawn: str = "uniform"  # "uniform" (the quadrant config) or "room"
    ramp_spawn: str = "uniform"  # "uniform" or "outside" the room
    reward_mode: str = "hide_and_seek"  # or "success": seeker +1 only while seeing
    reward_scale: float = 1.0
    resolve_passes: int = 8
    # The curriculum's state vector: "full" (positions, velocities, facings, heights, object
    # angles, lock and hold flags; the door position only with a door) or "positions" (agent,
    # object and door positions in metres, always with the door: zacl 0.1's vector, kept so
    # that run directories made with it still load)
    state_features: str = "full"
    state_scale: float = 1.0  # multiplies the whole state vector (Ramp-Use's default: 2.0)


def _typed_kwargs(kwargs: dict) -> dict:
    return typed_kwargs(HideAndSeekConfig, kwargs, "hide-and-seek")


def _rot(cs, sn, x, y):
    return cs * x - sn * y, sn * x + cs * y


def _max0(x):
    return jnp.max(x) if x.shape[0] else jnp.zeros((), F32)


def _sum0(x):
    return jnp.sum(x).astype(F32) if x.shape[0] else jnp.zeros((), F32)


def _any0(x):
    return jnp.any(x) if x.shape[0] else jnp.zeros((), bool)


class HideAndSeek(TeamEnv):
    """Hide-and-seek quadrant game; team 0 = hiders, team 1 = seekers."""

    team_names = ("hider", "seeker")
    fixed_episode_length = True  # no termination; every start has t = 0
    num_actions = 11  # the largest head; the learner uses ``action_dims``
    bench_batches = (256, 1024, 4096)
    bench_train_iters = 1  # zacl bench: an attention iteration takes ~30 s on 2 cores
    #: Training defaults: the paper's Table 3 where it fits one machine (lr 3e-4, gamma
    #: 0.998, lambda 0.95, grad clip 5, Adam eps 1e-5, entropy 0.01, PPO clip 0.2, 4
    #: epochs, embedding 128, MLP 256, P_exp 0.7, m 3, delta 2.0, K 10000), with the
    #: entity-attention network. Not the paper's: 128 parallel envs and 4 minibatches
    #: instead of 57,600-chunk minibatches, no LSTM (feed-forward), no weight decay.
    config_defaults = {
        "network": "attention", "embed": 128, "heads": 4, "hidden": (256,),
        "lr": 3e-4, "gamma": 0.998, "gae_lambda": 0.95, "max_grad_norm": 5.0,
        "adam_eps": 1e-5, "entropy_coef": 0.01, "clip_eps": 0.2, "epochs": 4,
        "num_envs": 128, "minibatches": 4, "p_exp": 0.7, "delta": 2.0, "capacity": 10000,
        "huber_delta": 10.0, "phase_eval_episodes": 64,
    }

    def __init__(self, name: str = "hide-and-seek", **kwargs):
        cfg = HideAndSeekConfig(**_typed_kwargs(kwargs))
        if cfg.num_hiders < 1 or cfg.num_seekers < 1:
            raise ValueError("hide-and-seek needs >= 1 hider and >= 1 seeker")
        if cfg.num_boxes < 0 or cfg.num_ramps < 0:
            raise ValueError("num_boxes and num_ramps must be >= 0")
        if cfg.horizon < 1 or not 0.0 <= cfg.prep_fraction < 1.0:
            raise ValueError("horizon must be >= 1 and prep_fraction in [0, 1)")
        if cfg.n_substeps < 1 or cfg.dt <= 0:
            raise ValueError("n_substeps must be >= 1 and dt > 0")
        if cfg.hider_spawn not in ("uniform", "room"):
            raise ValueError(f"hider_spawn must be 'uniform' or 'room', got {cfg.hider_spawn!r}")
        if cfg.ramp_spawn not in ("uniform", "outside"):
            raise ValueError(f"ramp_spawn must be 'uniform' or 'outside', got {cfg.ramp_spawn!r}")
        if cfg.reward_mode not in ("hide_and_seek", "success"):
            raise ValueError(f"reward_mode must be 'hide_and_seek' or 'success', "
                             f"got {cfg.reward_mode!r}")
        if cfg.state_features not in ("full", "positions"):
            raise ValueError(f"state_features must be 'full' or 'positions', "
                             f"got {cfg.state_features!r}")
        if not cfg.state_scale > 0:
            raise ValueError(f"state_scale must be > 0, got {cfg.state_scale}")
        if cfg.door and not 2 * cfg.agent_radius < cfg.door_width < 2.0:
            raise ValueError("door_width must exceed an agent's diameter and be < 2 m")
        self.name = name
        self.cfg = cfg
        nh, ns, nb, nr = cfg.num_hiders, cfg.num_seekers, cfg.num_boxes, cfg.num_ramps
        self.team_sizes = (nh, ns)
        na, no = nh + ns, nb + nr
        self.num_objects = no
        self.horizon = cfg.horizon
        self.prep_steps = int(round(cfg.prep_fraction * cfg.horizon))
        self.dt_sub = cfg.dt / cfg.n_substeps
        self.half_gap = 0.5 * cfg.door_width if cfg.door else 0.0
        self.half = 0.5 * cfg.box_size
        self._team = np.array([0] * nh + [1] * ns, np.int32)
        self._is_seeker = self._team == 1
        self._is_ramp = np.array([False] * nb + [True] * nr)
        self._obj_mass = np.array([cfg.box_mass] * nb + [cfg.ramp_mass] * nr, np.float32)
        self._cos_half = math.cos(math.radians(cfg.vision_angle / 2))
        slope = math.atan2(cfg.ramp_height, cfg.box_size)
        self._slope_lift = cfg.agent_radius * (1.0 / math.cos(slope) - 1.0)
        self.nf, self.ng, self.nhf = len(AGENT_FEATURES), len(OBJECT_FEATURES), len(
            GLOBAL_FEATURES)
        layout = [("self", 1, self.nf)]
        if na > 1:
            layout.append(("agents", na - 1, self.nf))
        if nb:
            layout.append(("boxes", nb, self.ng))
        if nr:
            layout.append(("ramps", nr, self.ng))
        layout.append(("globals", 1, self.nhf))
        #: per-entity blocks of each agent's observation, in order: (name, count, features)
        self.entity_layout = tuple(layout)
        self.obs_dim = sum(c * f for _, c, f in layout)
        self.global_dim = na * self.nf + no * self.ng + self.nhf
        # Agents whose velocity, facing and height enter the state vector: all but frozen
        # hiders (Ramp-Use), whose facing matters to nothing and who never move by themselves.
        self._sv_agents = np.array([i for i in range(na) if not (cfg.hider_frozen and i < nh)],
                                   np.int32)
        # A square box looks the same every quarter turn: its angle enters as 4 x angle.
        self._angle_sym = np.array([4.0] * nb + [1.0] * nr, np.float32)
        #: names of the ``state_vector`` components, in order
        self.state_vector_names = self._state_vector_names()
        self.state_vector_dim = len(self.state_vector_names)
        order = [[i] + [j for j in range(na) if j != i] for i in range(na)]
        self._obs_order = np.array(order, np.int32)

    def _state_vector_names(self) -> tuple[str, ...]:
        na, no = self.num_agents, self.num_objects
        if self.cfg.state_features == "positions":
            return tuple([f"agent{i}_{c}" for i in range(na) for c in "xy"]
                         + [f"obj{k}_{c}" for k in range(no) for c in "xy"]
                         + ["door_x", "door_y"])
        act = [int(i) for i in self._sv_agents]
        names = [f"agent{i}_{c}" for i in range(na) for c in "xy"]
        names += [f"agent{i}_v{c}" for i in act for c in "xy"]
        names += [f"agent{i}_cos" for i in act] + [f"agent{i}_sin" for i in act]
        names += [f"agent{i}_z" for i in act]
        if no:
            names += [f"obj{k}_{c}" for k in range(no) for c in "xy"]
            names += [f"obj{k}_v{c}" for k in range(no) for c in "xy"]
            names += [f"obj{k}_cos" for k in range(no)] + [f"obj{k}_sin" for k in range(no)]
            if not self.cfg.hider_frozen:  # frozen hiders never lock
                names += [f"obj{k}_locked_by_hider" for k in range(no)]
            names += [f"obj{k}_locked_by_seeker" for k in range(no)]
            names += [f"obj{k}_held" for k in range(no)]
        if self.cfg.door:
            names += ["door_x", "door_y"]
        return tuple(names)

    def legacy_kwargs(self) -> dict:
        """The parameters that rebuild this env's state vector as zacl 0.1 made it (for run
        directories written before env parameters were recorded): positions only."""
        return {"state_features": "positions", "state_scale": 1.0}

    # ---- protocol attributes ------------------------------------------------------------
    @property
    def action_dims(self) -> tuple[int, ...]:
        return (11, 11, 11, 2, 2)

    @property
    def global_layout(self):
        """Blocks of ``global_state`` for attention critics: agents, boxes, ramps, globals."""
        cfg = self.cfg
        blocks = [("agents", self.num_agents, self.nf)]
        if cfg.num_boxes:
            blocks.append(("boxes", cfg.num_boxes, self.ng))
        if cfg.num_ramps:
            blocks.append(("ramps", cfg.num_ramps, self.ng))
        blocks.append(("globals", 1, self.nhf))
        return tuple(blocks)

    @property
    def reward_bounds(self) -> tuple[float, float]:
        """Least and greatest hider-team reward of one step."""
        r = self.cfg.reward_scale
        return (-r, r) if self.cfg.reward_mode == "hide_and_seek" else (-r, 0.0)

    # ---- building states ----------------------------------------------------------------
    def _blank(self, agent_pos, agent_angle, obj_pos, obj_angle, door_pos):
        na, no = self.num_agents, self.num_objects
        z = jnp.zeros((na,), F32)
        zo = jnp.zeros((no,), F32)
        state = HNSState(
            agent_pos=jnp.asarray(agent_pos, F32).reshape(na, 2),
            agent_vel=jnp.zeros((na, 2), F32),
            agent_angle=jnp.asarray(agent_angle, F32).reshape(na),
            agent_angvel=z, agent_z=z, agent_vz=z,
            held=jnp.full((na,), -1, jnp.int32),
            grab_offset=jnp.zeros((na, 2), F32),
            grab_angle=z,
            obj_pos=jnp.asarray(obj_pos, F32).reshape(no, 2),
            obj_vel=jnp.zeros((no, 2), F32),
            obj_angle=jnp.asarray(obj_angle, F32).reshape(no),
            obj_angvel=zo,
            lock_team=jnp.full((no,), -1, jnp.int32),
            door_pos=jnp.asarray(door_pos, F32).reshape(2),
            t=jnp.zeros((), jnp.int32),
            stats=self._empty_stats(jnp.asarray(obj_pos, F32).reshape(no, 2)),
        )
        return state

    def _empty_stats(self, obj_pos):
        z = jnp.zeros((), F32)
        return HNSStats(obj_start=obj_pos, prep=jnp.zeros((len(PREP_STATS),), F32),
                        in_room_sum=z, seeker_max_z=z, seen_from_height=z, seen_any=z,
                        seen_steps=z, steps=z, live_steps=z)

    def episode_start(self, state):
        """Reset the clock and the per-episode statistics (physics state is kept)."""
        return state.replace(t=jnp.zeros_like(state.t), stats=self._empty_stats(state.obj_pos))

    def _uniform_box(self, key, shape, lo, hi):
        u = jax.random.uniform(key, shape + (2,))
        lo, hi = jnp.asarray(lo, F32), jnp.asarray(hi, F32)
        return lo + u * (hi - lo)

    def _outside_room(self, key, n, margin):
        """Uniform in one of the three quadrants outside the room (the original's rule)."""
        kq, kp = jax.random.split(key)
        q = jax.random.randint(kq, (n,), 0, 3)
        m = margin
        w0, w1 = ph.WALL_C - ph.WALL_HW, ph.WALL_C + ph.WALL_HW
        lo = np.array([[ph.LO + m, ph.LO + m], [ph.LO + m, w1 + m], [w1 + m, w1 + m]], np.float32)
        hi = np.array([[w0 - m, w0 - m], [w0 - m, ph.HI - m], [ph.HI - m, ph.HI - m]], np.float32)
        u = jax.random.uniform(kp, (n, 2))
        lo_q, hi_q = jnp.asarray(lo)[q], jnp.asarray(hi)[q]
        return lo_q + u * (hi_q - lo_q)

    def _room_uniform(self, key, n, margin):
        return self._uniform_box(key, (n,), (ph.ROOM_X0 + margin, ph.LO + margin),
                                 (ph.HI - margin, ph.ROOM_Y1 - margin))

    def _sample_door(self, key):
        kw, ku = jax.random.split(key)
        (vlo, vhi), (hlo, hhi) = ph.door_ranges(max(self.half_gap, 0.35))
        u = jax.random.uniform(ku)
        on_v = jax.random.bernoulli(kw)
        return jnp.where(on_v, jnp.stack([ph.WALL_C, vlo + u * (vhi - vlo)]),
                         jnp.stack([hlo + u * (hhi - hlo), ph.WALL_C])).astype(F32)

    def sample_initial_state(self, key):
        cfg = self.cfg
        nh, ns, nb, nr = cfg.num_hiders, cfg.num_seekers, cfg.num_boxes, cfg.num_ramps
        r = cfg.agent_radius
        ks = jax.random.split(key, 8)
        if cfg.hider_spawn == "room":
            hiders = self._room_uniform(ks[0], nh, r)
        else:
            hiders = self._uniform_box(ks[0], (nh,), (ph.LO + r,) * 2, (ph.HI - r,) * 2)
        seekers = self._outside_room(ks[1], ns, r)
        boxes = self._room_uniform(ks[2], nb, self.half)
        rm = self.half * math.sqrt(2.0)
        if cfg.ramp_spawn == "outside":
            ramps = self._outside_room(ks[3], nr, rm)
        else:
            ramps = self._uniform_box(ks[3], (nr,), (ph.LO + rm,) * 2, (ph.HI - rm,) * 2)
        agent_angle = jax.random.uniform(ks[4], (nh + ns,), minval=-math.pi, maxval=math.pi)
        ramp_angle = jax.random.uniform(ks[5], (nr,), minval=-math.pi, maxval=math.pi)
        obj_angle = jnp.concatenate([jnp.zeros((nb,), F32), ramp_angle])
        door = self._sample_door(ks[6])
        agents = jnp.concatenate([hiders, seekers])
        objs = jnp.concatenate([boxes, ramps])
        return self.place(agents, agent_angle, objs, obj_angle, door)

    def sample_uniform_state(self, key):
        """A start state uniform over the floor (the ``uniform`` curriculum), not rho_0:
        every agent, box and ramp uniform over the whole 6 x 6 floor, all facings and object
        angles uniform, the door anywhere along its walls; then :meth:`place` makes it
        valid (overlaps pushed apart, seekers moved out of the room, as every start
        requires). Starts are at rest, with nothing held or locked, as every episode start
        of this game is."""
        cfg = self.cfg
        na, no = self.num_agents, self.num_objects
        ks = jax.random.split(key, 5)
        r, rm = cfg.agent_radius, self.half * math.sqrt(2.0)
        agents = self._uniform_box(ks[0], (na,), (ph.LO + r,) * 2, (ph.HI - r,) * 2)
        objs = self._uniform_box(ks[1], (no,), (ph.LO + rm,) * 2, (ph.HI - rm,) * 2)
        agent_angle = jax.random.uniform(ks[2], (na,), minval=-math.pi, maxval=math.pi)
        obj_angle = jax.random.uniform(ks[3], (no,), minval=-math.pi, maxval=math.pi)
        return self.place(agents, agent_angle, objs, obj_angle, self._sample_door(ks[4]))

    def state_from_vector(self, key, vec):
        """A valid start near a :meth:`state_vector` (the ``gmm`` and ``goalgan``
        curricula's proposals): agent and object positions clipped to the floor, facings and
        object angles read from their unit vectors (a box's quarter-turn angle divided back),
        the door from the vector where the game has one (else drawn, ``key``); then
        :meth:`place` makes it valid. Velocities, heights, holds and locks are not read:
        every start of this game is at rest with nothing held or locked."""
        cfg = self.cfg
        na, no = self.num_agents, self.num_objects
        v = jnp.asarray(vec, F32) / np.float32(cfg.state_scale)
        r, rm = cfg.agent_radius, self.half * math.sqrt(2.0)
        i = 0

        def read(n):
            nonlocal i
            out = v[i:i + n]
            i += n
            return out

        agents = jnp.clip(read(2 * na).reshape(na, 2), ph.LO + r, ph.HI - r)
        angle = jnp.zeros((na,), F32)
        objs = jnp.zeros((no, 2), F32)
        oang = jnp.zeros((no,), F32)
        if cfg.state_features == "positions":
            objs = read(2 * no).reshape(no, 2)
        else:
            act = self._sv_agents
            k = len(act)
            read(2 * k)  # velocities
            c, s = read(k), read(k)
            angle = angle.at[act].set(jnp.arctan2(s, c))
            read(k)  # heights
            if no:
                objs = read(2 * no).reshape(no, 2)
                read(2 * no)  # velocities
                c, s = read(no), read(no)
                oang = jnp.arctan2(s, c) / jnp.asarray(self._angle_sym)
                read((no if not cfg.hider_frozen else 0) + 2 * no)  # locks and holds
        objs = jnp.clip(objs, ph.LO + rm, ph.HI - rm)
        stored = read(2) if cfg.door or cfg.state_features == "positions" else None
        door = stored if cfg.door else self._sample_door(key)  # no door: nothing to read
        return self.place(agents, angle, objs, oang, door)

    def easy_initial_state(self, key):
        """Ramp-Use easy-task prior: the ramp's high end against a room wall (outside the
        room), the seeker about 0.6 m behind its low end, the hiders inside the room."""
        cfg = self.cfg
        nh, ns, nb = cfg.num_hiders, cfg.num_seekers, cfg.num_boxes
        if cfg.num_ramps < 1:
            raise ValueError("easy_initial_state needs a ramp")
        ks = jax.random.split(key, 8)
        r = cfg.agent_radius
        on_v = jax.random.bernoulli(ks[0])
        h = self.half
        gap = 0.01
        # against the vertical wall (ramp left of it, rising towards +x) or the horizontal
        # wall (ramp above it, rising towards -y)
        along_v = jax.random.uniform(ks[1], minval=ph.LO + 0.6, maxval=ph.ROOM_Y1 - 0.6)
        along_h = jax.random.uniform(ks[1], minval=ph.ROOM_X0 + 0.6, maxval=ph.HI - 0.6)
        w0, w1 = ph.WALL_C - ph.WALL_HW, ph.WALL_C + ph.WALL_HW
        ramp_v = jnp.stack([w0 - h - gap, along_v])
        ramp_h = jnp.stack([along_h, w1 + h + gap])
        ramp = jnp.where(on_v, ramp_v, ramp_h)
        ramp_ang = jnp.where(on_v, 0.0, -math.pi / 2)
        back = jnp.where(on_v, jnp.array([-1.0, 0.0]), jnp.array([0.0, 1.0]))
        along = jnp.where(on_v, jnp.array([0.0, 1.0]), jnp.array([1.0, 0.0]))
        dist = 0.6 + jax.random.uniform(ks[2], minval=-0.1, maxval=0.1)
        seeker0 = ramp + back * (h + dist)
        jitter = jax.random.uniform(ks[3], (ns, 1), minval=-0.2, maxval=0.2)
        seekers = seeker0[None] + jitter * along[None]
        hiders = self._room_uniform(ks[4], nh, r + 0.2)
        boxes = self._room_uniform(ks[5], nb, self.half)
        others = self._outside_room(ks[6], cfg.num_ramps - 1, h * math.sqrt(2.0))
        objs = jnp.concatenate([boxes, ramp[None], others])
        obj_angle = jnp.concatenate([jnp.zeros((nb,), F32), jnp.reshape(ramp_ang, (1,)),
                                     jnp.zeros((cfg.num_ramps - 1,), F32)]).astype(F32)
        face = jnp.where(on_v, 0.0, -math.pi / 2)
        agent_angle = jnp.full((nh + ns,), face, F32)
        door = self._sample_door(ks[7])
        return self.place(jnp.concatenate([hiders, seekers]), agent_angle, objs, obj_angle,
                          door)

    def place(self, agent_pos, agent_angle, obj_pos, obj_angle, door_pos, passes=None):
        """Build a start state from a placement: overlaps are pushed apart by projection
        passes and seekers are kept outside the room. Jittable; the result is a valid
        episode start (zero velocities, nothing held or locked, t = 0)."""
        passes = self.cfg.resolve_passes if passes is None else passes
        state = self._blank(agent_pos, agent_angle, obj_pos, obj_angle, door_pos)
        if self.cfg.door:
            (vlo, vhi), (hlo, hhi) = ph.door_ranges(self.half_gap)
            d = state.door_pos
            on_v = ph.door_on_vertical(d)
            d = jnp.where(on_v, jnp.stack([jnp.asarray(ph.WALL_C, F32), jnp.clip(d[1], vlo, vhi)]),
                          jnp.stack([jnp.clip(d[0], hlo, hhi), jnp.asarray(ph.WALL_C, F32)]))
            state = state.replace(door_pos=d.astype(F32))
        walls = ph.wall_pieces(state.door_pos, self.half_gap)
        pos, opos, oang = state.agent_pos, state.obj_pos, state.obj_angle
        z = state.agent_z
        no_held = jnp.zeros((self.num_agents, self.num_objects), bool)
        locked = jnp.zeros((self.num_objects,), bool)
        def one_pass(_, c):
            pos, opos, oang = c
            pos = self._seekers_outside(pos)
            return self._contacts(pos, pos, z, opos, oang, walls, no_held, locked,
                                  jnp.zeros_like(pos), solid=True)

        pos, opos, oang = jax.lax.fori_loop(0, passes, one_pass, (pos, opos, oang))
        pos = self._seekers_outside(pos)
        state = state.replace(agent_pos=pos, obj_pos=opos, obj_angle=oang)
        return self.episode_start(state)

    def _seekers_outside(self, pos):
        r = self.cfg.agent_radius
        x, y = pos[:, 0], pos[:, 1]
        inside = ph.in_room(x + r, y - r) & jnp.asarray(self._is_seeker)
        xo = ph.WALL_C - ph.WALL_HW - r - 1e-3
        yo = ph.WALL_C + ph.WALL_HW + r + 1e-3
        to_left = (x - xo) < (yo - y)
        x = jnp.where(inside & to_left, xo, x)
        y = jnp.where(inside & ~to_left, yo, y)
        return jnp.stack([x, y], axis=-1)

    # ---- validation -----------------------------------------------------------------------
    def check_state(self, state):
        check_state_shapes(self, state)
        cfg = self.cfg
        r, eps = cfg.agent_radius, 1e-4
        pos = np.asarray(state.agent_pos)
        if np.any(pos < ph.LO + r - eps) or np.any(pos > ph.HI - r + eps):
            raise InvalidStateError(f"{self.name}: an agent lies outside the arena "
                                    f"[{ph.LO + r}, {ph.HI - r}]^2")
        opos = np.asarray(state.obj_pos)
        if np.any(opos < ph.LO) or np.any(opos > ph.HI):
            raise InvalidStateError(f"{self.name}: an object lies outside the arena")
        z = np.asarray(state.agent_z)
        if np.any(z < -eps) or np.any(z > cfg.wall_height + 0.5):
            raise InvalidStateError(f"{self.name}: agent heights must lie in [0, "
                                    f"{cfg.wall_height + 0.5}]")
        lock = np.asarray(state.lock_team)
        if np.any((lock < -1) | (lock > 1)):
            raise InvalidStateError(f"{self.name}: lock_team must be -1, 0 or 1")
        held = np.asarray(state.held)
        if np.any((held < -1) | (held >= self.num_objects)):
            raise InvalidStateError(f"{self.name}: held must be -1 or an object index")
        hv = held[held >= 0]
        if len(np.unique(hv)) != len(hv):
            raise InvalidStateError(f"{self.name}: two agents hold the same object")
        if len(hv) and np.any(lock[hv] >= 0):
            raise InvalidStateError(f"{self.name}: a held object is locked")
        if cfg.door:
            d = np.asarray(state.door_pos)
            (vlo, vhi), (hlo, hhi) = ph.door_ranges(self.half_gap)
            on_v = abs(d[0] - ph.WALL_C) < eps and vlo - eps <= d[1] <= vhi + eps
            on_h = abs(d[1] - ph.WALL_C) < eps and hlo - eps <= d[0] <= hhi + eps
            if not (on_v or on_h):
                raise InvalidStateError(f"{self.name}: door_pos {d} is not on an inner wall")
        t = int(state.t)
        if not 0 <= t < self.horizon:
            raise InvalidStateError(f"{self.name}: t={t} outside [0, {self.horizon})")

    # ---- contacts -------------------------------------------------------------------------
    def _contacts(self, pos, p0, z, opos, oang, walls, held_oh, locked, dpos, solid=False):
        """One projection pass over every contact; returns new agent and object poses.

        ``p0`` are the agent positions before this substep's move (which side of a wall an
        agent came from), ``dpos`` the move itself (how far up a ramp it walked). With
        ``solid`` (placements) agents collide with ramps and boxes whatever their height.
        Within a contact group (object-object, agent-object, agent-agent) corrections are
        summed over pairs (Jacobi, vectorised); the groups, and the walls one by one, are
        applied in sequence (Gauss-Seidel).
        """
        cfg = self.cfg
        na, no = self.num_agents, self.num_objects
        r, h = cfg.agent_radius, self.half
        m_a = cfg.agent_mass
        mass = jnp.asarray(self._obj_mass)
        hf = held_oh.astype(F32)
        w_a = 1.0 / (m_a + ph.fsum(hf * mass[None, :], 1))  # (na,)
        w_o = jnp.where(locked, 0.0, 1.0 / (mass + m_a * ph.fsum(hf, 0)))  # (no,)
        o_pred = opos
        px, py = pos[:, 0], pos[:, 1]
        if no:
            ox, oy = opos[:, 0], opos[:, 1]
            ocs, osn = jnp.cos(oang), jnp.sin(oang)
            if TRIG_BARRIER:
                # jax 0.12's XLA:CPU fuses cos and sin into the many loop fusions of the
                # pair terms below, and a loop fusion recomputes them per output element:
                # 1.6x faster with the barrier there (115k against 72k env steps/s at batch
                # 1024); jax 0.10 keeps them apart anyway: bit-identical, as fast. On jax
                # 0.12 the results move by an ulp or so (as far as 0.12 is from 0.10).
                ocs, osn = jax.lax.optimization_barrier((ocs, osn))
        # 1. object - object
        if no > 1:
            ov, nx, ny = ph.obb_obb(ox[:, None], oy[:, None], ocs[:, None], osn[:, None], h, h,
                                    ox[None, :], oy[None, :], ocs[None, :], osn[None, :], h, h)
            ws = w_o[:, None] + w_o[None, :]
            off = ~jnp.eye(no, dtype=bool)
            c = jnp.where((ov > 0) & (ws > 0) & off, ov / jnp.maximum(ws, 1e-9), 0.0)
            ox = ox - w_o * ph.fsum(c * nx, 1)
            oy = oy - w_o * ph.fsum(c * ny, 1)
        # 2. agent - object (height gated: an agent above the obstacle's top passes over it)
        if no:
            pen, nx, ny, qx = ph.disc_obb(px[:, None], py[:, None], r, ox[None, :],
                                          oy[None, :], ocs[None, :], osn[None, :], h)
            if solid:
                blocked = jnp.ones((na, no), bool)
            else:
                top = cfg.ramp_height * (qx + h) / (2 * h)
                up = jnp.maximum(dpos[:, 0:1] * ocs[None, :] + dpos[:, 1:2] * osn[None, :], 0.0)
                climb = cfg.climb_tol + up * (cfg.ramp_height / (2 * h))
                zc = z[:, None]
                blocked = jnp.where(jnp.asarray(self._is_ramp)[None, :], zc + climb < top,
                                    zc < cfg.box_size - cfg.climb_tol)
            act = blocked & (pen > 0) & ~held_oh
            c = jnp.where(act, pen / (w_a[:, None] + w_o[None, :]), 0.0)
            px = px + w_a * ph.fsum(c * nx, 1)
            py = py + w_a * ph.fsum(c * ny, 1)
            ox = ox - w_o * ph.fsum(c * nx, 0)
            oy = oy - w_o * ph.fsum(c * ny, 0)
        # 3. agent - agent (only at overlapping heights)
        if na > 1:
            dx = px[None, :] - px[:, None]  # from i to j
            dy = py[None, :] - py[:, None]
            d = jnp.sqrt(dx * dx + dy * dy + 1e-12)
            pen = 2 * r - d
            off = ~jnp.eye(na, dtype=bool)
            act = (pen > 0) & (jnp.abs(z[:, None] - z[None, :]) < 2 * r) & off
            c = jnp.where(act, pen / ((w_a[:, None] + w_a[None, :]) * d), 0.0)
            px = px - w_a * ph.fsum(c * dx, 1)
            py = py - w_a * ph.fsum(c * dy, 1)
        # 4. objects against the inner walls (one by one) and the outer boundary
        if no:
            ox, oy = ph.objects_walls(ox, oy, ocs, osn, h, w_o > 0, walls)
            ex, _ = ph.obb_extent(ocs, osn, h)
            ox = jnp.clip(ox, ph.LO + ex, ph.HI - ex)
            oy = jnp.clip(oy, ph.LO + ex, ph.HI - ex)
            # 5. a held object's correction moves its holder (kinematic attachment)
            px = px + ph.fsum(hf * (ox - o_pred[:, 0])[None, :], 1)
            py = py + ph.fsum(hf * (oy - o_pred[:, 1])[None, :], 1)
        # 6. agents against the inner walls (side memory) and the outer boundary
        active = z < cfg.wall_height - cfg.climb_tol
        px, py = ph.discs_walls(px, py, p0, r, active, walls)
        px = jnp.clip(px, ph.LO + r, ph.HI - r)
        py = jnp.clip(py, ph.LO + r, ph.HI - r)
        pos = jnp.stack([px, py], axis=-1)
        if no:
            opos = jnp.stack([ox, oy], axis=-1)
        return pos, opos, oang

    def _attach(self, pos, ang, held_oh, offset, gangle, opos, oang):
        """Poses of held objects from their holders' poses."""
        cs, sn = jnp.cos(ang), jnp.sin(ang)
        ax, ay = _rot(cs, sn, offset[:, 0], offset[:, 1])
        att = jnp.stack([pos[:, 0] + ax, pos[:, 1] + ay], axis=-1)  # (na, 2)
        hf = held_oh.astype(F32)
        any_h = jnp.any(held_oh, axis=0)
        opos_h = ph.fsum(hf[:, :, None] * att[:, None, :], 0)
        oang_h = ph.fsum(hf * (ang + gangle)[:, None], 0)
        opos = jnp.where(any_h[:, None], opos_h, opos)
        oang = jnp.where(any_h, oang_h, oang)
        return opos, oang

    # ---- support heights ------------------------------------------------------------------
    def _support(self, pos, z, dpos, opos, oang, walls):
        cfg = self.cfg
        h = self.half
        sup = jnp.zeros_like(z)
        x, y = pos[:, 0], pos[:, 1]
        for k in range(self.num_objects):
            cs, sn = jnp.cos(oang[k]), jnp.sin(oang[k])
            inside, lx = ph.point_in_obb(x, y, opos[k, 0], opos[k, 1], cs, sn, h)
            if self._is_ramp[k]:
                # a sphere resting on the slope: its bottom is r (1 / cos(slope) - 1) above
                # the surface under its centre (6 cm on the 45 degree ramp)
                top = cfg.ramp_height * (lx + h) / (2 * h)
                up = jnp.maximum(dpos[:, 0] * cs + dpos[:, 1] * sn, 0.0)
                ok = inside & (top <= z + cfg.climb_tol + up * cfg.ramp_height / (2 * h))
                top = jnp.minimum(top + self._slope_lift, cfg.ramp_height)
                sup = jnp.maximum(sup, jnp.where(ok, top, 0.0))
            else:
                ok = inside & (z >= cfg.box_size - cfg.climb_tol)
                sup = jnp.maximum(sup, jnp.where(ok, cfg.box_size, 0.0))
        xlo, xhi, ylo, yhi = walls
        for w in range(4):
            inside = (x >= xlo[w]) & (x <= xhi[w]) & (y >= ylo[w]) & (y <= yhi[w])
            ok = inside & (z >= cfg.wall_height - cfg.climb_tol)
            sup = jnp.maximum(sup, jnp.where(ok, cfg.wall_height, 0.0))
        return sup

    # ---- vision ---------------------------------------------------------------------------
    def _blocked(self, ax, ay, az, bx, by, bz, opos, oang, walls, skip_obj=None,
                 agents=None, skip_agents=None):
        """Occlusion of segments (broadcast arrays) by walls, objects and agents."""
        cfg = self.cfg
        xlo, xhi, ylo, yhi = walls
        blk = jnp.zeros(jnp.broadcast_shapes(ax.shape, bx.shape), bool)
        for w in range(4):
            blk = blk | vi.seg_aabb_blocked(ax, ay, az, bx, by, bz, xlo[w], xhi[w], ylo[w],
                                            yhi[w], cfg.wall_height)
        for k in range(self.num_objects):
            top = cfg.ramp_height if self._is_ramp[k] else cfg.box_size
            b = vi.seg_obb_blocked(ax, ay, az, bx, by, bz, opos[k, 0], opos[k, 1],
                                   jnp.cos(oang[k]), jnp.sin(oang[k]), self.half, top,
                                   bool(self._is_ramp[k]))
            if skip_obj is not None:
                b = b & skip_obj[k]
            blk = blk | b
        if agents is not None:
            apos, az_ = agents
            r = cfg.agent_radius
            for m in range(self.num_agents):
                b = vi.seg_cyl_blocked(ax, ay, az, bx, by, bz, apos[m, 0], apos[m, 1], r,
                                       az_[m], az_[m] + 2 * r)
                blk = blk | (b & skip_agents[m])
        return blk

    def is_solved(self, state):
        """() bool: whether a start from ``state`` has already done the seekers' job (the
        ``drop_solved`` curriculum option, VACL-style): a seeker sees a hider, or stands
        inside the room (from there the hider is seen at once; in zacl 0.1's inert Ramp-Use
        buffer these were 5% of the states and scored 4-9 times the rest,
        docs/hide_and_seek.md)."""
        nh = self.cfg.num_hiders
        s = state.agent_pos[nh:]
        inside = jnp.any(ph.in_room(s[:, 0], s[:, 1]))
        return inside | jnp.any(self.seen_matrix(state))

    def seen_matrix(self, state):
        """(num_seekers, num_hiders) bool: which seeker sees which hider."""
        cfg = self.cfg
        nh = cfg.num_hiders
        na = self.num_agents
        walls = ph.wall_pieces(state.door_pos, self.half_gap)
        pos, z, ang = state.agent_pos, state.agent_z, state.agent_angle
        r = cfg.agent_radius
        s, hh = pos[nh:], pos[:nh]
        ax, ay, az = s[:, 0][:, None], s[:, 1][:, None], (z[nh:] + r)[:, None]
        bx, by, bz = hh[:, 0][None, :], hh[:, 1][None, :], (z[:nh] + r)[None, :]
        cs, sn = jnp.cos(ang[nh:])[:, None], jnp.sin(ang[nh:])[:, None]
        cone = vi.in_cone(ax, ay, cs, sn, bx, by, self._cos_half)
        ns = cfg.num_seekers
        skip = []
        for m in range(na):
            si = np.arange(ns)[:, None] + nh
            hi = np.arange(nh)[None, :]
            skip.append(jnp.asarray((m != si) & (m != hi)))
        blk = self._blocked(ax, ay, az, bx, by, bz, state.obj_pos, state.obj_angle, walls,
                            agents=(pos, z), skip_agents=skip)
        return cone & ~blk

    def _object_visible(self, pos, z, ang, opos, oang, walls):
        """(na, no) bool: object centres in view of each agent (walls and other objects
        occlude; agents do not)."""
        cfg = self.cfg
        no = self.num_objects
        r = cfg.agent_radius
        ax, ay, az = pos[:, 0][:, None], pos[:, 1][:, None], (z + r)[:, None]
        bx, by = opos[:, 0][None, :], opos[:, 1][None, :]
        bz = jnp.full((1, no), 0.5 * cfg.box_size, F32)
        cone = vi.in_cone(ax, ay, jnp.cos(ang)[:, None], jnp.sin(ang)[:, None], bx, by,
                          self._cos_half)
        skip = [jnp.asarray(np.arange(no)[None, :] != k) for k in range(no)]
        blk = self._blocked(ax, ay, az, bx, by, bz, opos, oang, walls, skip_obj=skip)
        return cone & ~blk

    def door_sealed(self, state):
        """Whether boxes and ramps block the door for a 0.3 m disc (approximate: some line
        parallel to the wall within 0.3 m of the door is fully blocked)."""
        return self._door_sealed(state.door_pos, state.obj_pos, state.obj_angle)

    def _door_sealed(self, door, opos, oang):
        if not self.cfg.door or self.num_objects == 0:
            return jnp.zeros((), bool)
        r = self.cfg.agent_radius
        free_half = self.half_gap - r - ph.WALL_HW  # centre range through the gap... at s = 0
        free_half = max(free_half, 0.05)
        on_v = ph.door_on_vertical(door)
        al = jnp.where(on_v, jnp.array([0.0, 1.0]), jnp.array([1.0, 0.0]))
        nm = jnp.where(on_v, jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0]))
        offs = np.array([-0.3, -0.15, 0.0, 0.15, 0.3], np.float32)
        u = np.linspace(-1.0, 1.0, 7).astype(np.float32)
        U = (u[None, :] * (free_half + np.abs(offs)[:, None] + ph.WALL_HW)).reshape(-1)
        S = np.repeat(offs, len(u))
        px = door[0] + U * al[0] + S * nm[0]
        py = door[1] + U * al[1] + S * nm[1]
        blocked = jnp.zeros(px.shape, bool)
        for k in range(self.num_objects):
            d = ph.point_obb_dist(px, py, opos[k, 0], opos[k, 1], jnp.cos(oang[k]),
                                  jnp.sin(oang[k]), self.half)
            blocked = blocked | (d < r)
        return jnp.any(jnp.all(blocked.reshape(len(offs), len(u)), axis=1))

    # ---- dynamics ---------------------------------------------------------------------------
    def step_env(self, key, state, actions):
        cfg = self.cfg
        na, no = self.num_agents, self.num_objects
        nh = cfg.num_hiders
        a = jnp.asarray(actions, jnp.int32).reshape(na, 5)
        t = state.t
        prep = t < self.prep_steps
        is_seeker = jnp.asarray(self._is_seeker)
        can_act = ~(prep & is_seeker)
        if cfg.hider_frozen:
            can_act = can_act & is_seeker
        u = (a[:, :3].astype(F32) - 5.0) / 5.0 * can_act[:, None].astype(F32)
        grab_a = (a[:, 3] == 1) & can_act
        lock_a = (a[:, 4] == 1) & can_act

        walls = ph.wall_pieces(state.door_pos, self.half_gap)
        pos, ang, z = state.agent_pos, state.agent_angle, state.agent_z
        opos, oang = state.obj_pos, state.obj_angle
        team = jnp.asarray(self._team)
        obj_idx = jnp.arange(no)

        # ---- lock and grab (once per step, from the current poses) ----
        lock_team = state.lock_team
        held = state.held
        offset, gangle = state.grab_offset, state.grab_angle
        if no:
            ocs, osn = jnp.cos(oang), jnp.sin(oang)
            dist = ph.point_obb_dist(pos[:, 0][:, None], pos[:, 1][:, None], opos[None, :, 0],
                                     opos[None, :, 1], ocs[None], osn[None], self.half)
            vis = self._object_visible(pos, z, ang, opos, oang, walls)
            reach_lock = vis & (dist <= cfg.lock_radius)
            locked = lock_team >= 0
            desire = lock_a[:, None] & reach_lock
            undesire = ((~lock_a)[:, None] & reach_lock & locked[None, :]
                        & (team[:, None] == lock_team[None, :]))
            unlock = jnp.any(undesire, axis=0)
            do_lock = jnp.any(desire, axis=0) & ~unlock
            by_hider = jnp.any(desire[:nh], axis=0)
            new_lock = do_lock & ~locked
            lock_team = jnp.where(new_lock, jnp.where(by_hider, 0, 1),
                                  jnp.where(unlock, -1, lock_team)).astype(jnp.int32)
            locked = lock_team >= 0

            held_oh = held[:, None] == obj_idx[None, :]
            keep_oh = held_oh & grab_a[:, None] & ~locked[None, :]
            holding = jnp.any(held_oh, axis=1)
            low = z < 0.05
            can_new = grab_a & ~holding & (low | cfg.box_surfing)
            cand = (vis & (dist <= cfg.grab_radius) & ~locked[None, :]) & can_new[:, None]
            taken = jnp.any(keep_oh, axis=0)
            rows = []
            for i in range(na):
                c = cand[i] & ~taken
                k = jnp.argmin(jnp.where(c, dist[i], jnp.inf))
                oh = (obj_idx == k) & jnp.any(c)
                rows.append(oh)
                taken = taken | oh
            new_oh = jnp.stack(rows)
            held_oh = keep_oh | new_oh
            has = jnp.any(held_oh, axis=1)
            held = jnp.where(has, jnp.argmax(held_oh, axis=1), -1).astype(jnp.int32)
            cs_a, sn_a = jnp.cos(ang)[:, None], jnp.sin(ang)[:, None]
            rx, ry = opos[None, :, 0] - pos[:, 0][:, None], opos[None, :, 1] - pos[:, 1][:, None]
            offx, offy = cs_a * rx + sn_a * ry, -sn_a * rx + cs_a * ry
            nf = new_oh.astype(F32)
            is_new = jnp.any(new_oh, axis=1)
            new_off = jnp.stack([jnp.sum(nf * offx, 1), jnp.sum(nf * offy, 1)], axis=-1)
            new_ang = jnp.sum(nf * (oang[None, :] - ang[:, None]), 1)
            offset = jnp.where(is_new[:, None], new_off, jnp.where(has[:, None], offset, 0.0))
            gangle = jnp.where(is_new, new_ang, jnp.where(has, gangle, 0.0))
        else:
            held_oh = jnp.zeros((na, 0), bool)
            locked = jnp.zeros((0,), bool)

        # ---- substeps ----
        dt = self.dt_sub
        carried = jnp.sum(held_oh * jnp.asarray(self._obj_mass)[None, :], axis=1)
        mass_ratio = cfg.agent_mass / (cfg.agent_mass + carried)
        acc = u[:, :2] * (cfg.max_speed / cfg.speed_tau) * mass_ratio[:, None]
        alpha = u[:, 2] * (cfg.max_turn_rate / cfg.turn_tau) * mass_ratio
        held_any = jnp.any(held_oh, axis=0)
        frozen_obj = locked | held_any
        decay_v = float(np.exp(-dt / cfg.speed_tau))
        decay_w = float(np.exp(-dt / cfg.turn_tau))

        def substep(_, carry):
            pos, vel, ang, w, z, vz, opos, ovel, oang, ow, pushing = carry
            # Free agents: exponential Euler, the linear-drag velocity is exact at the
            # substep's end. An agent in contact (a contact corrected its move in the last
            # substep, or it touches a movable object at the step's start): explicit Euler.
            # The contact shares the velocity gain with what it pushes, and the exact
            # single-body decay would under-count the pair's drive (a push from contact ran
            # 9% behind the analytic two-body curve and MuJoCo at 8 steps).
            vel = jnp.where(pushing[:, None], vel + (acc - vel / cfg.speed_tau) * dt,
                            vel * decay_v + acc * (cfg.speed_tau * (1.0 - decay_v)))
            w = w * decay_w + alpha * (cfg.turn_tau * (1.0 - decay_w))
            p0 = pos
            pos = p_move = pos + vel * dt
            ang = ang + w * dt
            o0, oa0 = opos, oang
            if no:
                ow = ow * jnp.maximum(0.0, 1.0 - cfg.floor_ang_decel * dt / (jnp.abs(ow) + 1e-9))
                opos = jnp.where(frozen_obj[:, None], opos, opos + ovel * dt)
                oang = jnp.where(frozen_obj, oang, oang + ow * dt)
                opos, oang = self._attach(pos, ang, held_oh, offset, gangle, opos, oang)
            dpos = pos - p0
            pos, opos, oang = self._contacts(pos, p0, z, opos, oang, walls, held_oh, locked,
                                             dpos)
            pushing = ph.fsum((pos - p_move) ** 2, -1) > _TOUCH**2
            if no:
                # Coulomb floor friction on the displacement, after the contacts: a push
                # weaker than friction does not move a box (no creeping)
                dop = opos - o0
                dn = jnp.sqrt(ph.fsum(dop * dop, -1) + 1e-18)
                fr = jnp.maximum(0.0, 1.0 - cfg.floor_decel * dt * dt / dn)
                opos = jnp.where(frozen_obj[:, None], opos, o0 + dop * fr[:, None])
                opos, oang = self._attach(pos, ang, held_oh, offset, gangle, opos, oang)
                ovel = jnp.where(locked[:, None], 0.0, (opos - o0) / dt)
                ow = jnp.where(held_any, _wrap(oang - oa0) / dt, jnp.where(locked, 0.0, ow))
            vel = (pos - p0) / dt
            # heights: climb the ramp, step onto tops, fall under gravity
            sup = self._support(pos, z, dpos, opos, oang, walls)
            step = jnp.sqrt(ph.fsum(dpos * dpos, -1))
            standing = vz >= 0.0
            snap = (sup >= z) | (standing & (z - sup <= step + 0.02))
            vz_f = vz - cfg.gravity * dt
            z_f = jnp.maximum(z + vz_f * dt, sup)
            landed = z_f <= sup
            z = jnp.where(snap, sup, z_f)
            vz = jnp.where(snap | landed, 0.0, vz_f)
            return pos, vel, ang, w, z, vz, opos, ovel, oang, ow, pushing

        if no:  # touching (within _TOUCH of) a movable object at the step's start
            pushing = ph.fany((dist <= cfg.agent_radius + _TOUCH) & ~frozen_obj[None, :]
                              & ~held_oh & (z < 0.05)[:, None], 1)
        else:
            pushing = jnp.zeros((na,), bool)
        carry = (pos, state.agent_vel, ang, state.agent_angvel, z, state.agent_vz, opos,
                 state.obj_vel, oang, state.obj_angvel, pushing)
        carry = jax.lax.fori_loop(0, cfg.n_substeps, substep, carry,
                                  unroll=cfg.unroll_substeps)
        pos, vel, ang, w, z, vz, opos, ovel, oang, ow, _ = carry

        nxt = state.replace(agent_pos=pos, agent_vel=vel, agent_angle=_wrap(ang),
                            agent_angvel=w, agent_z=z, agent_vz=vz, held=held,
                            grab_offset=offset, grab_angle=gangle, obj_pos=opos, obj_vel=ovel,
                            obj_angle=_wrap(oang), obj_angvel=ow, lock_team=lock_team,
                            t=t + 1)
        # ---- vision and reward on the new state ----
        seen_m = self.seen_matrix(nxt)
        seen = jnp.any(seen_m)
        live = (~prep).astype(F32) * cfg.reward_scale
        if cfg.reward_mode == "hide_and_seek":
            r_h = jnp.where(seen, -1.0, 1.0) * live
        else:
            r_h = jnp.where(seen, -1.0, 0.0) * live
        reward = jnp.stack([r_h, -r_h]).astype(F32)
        nxt, info = self._update_stats(nxt, seen_m, prep)
        truncated = nxt.t >= self.horizon
        terminated = jnp.zeros((), bool)
        info.update(seen=seen.astype(F32), prep=prep.astype(F32),
                    seeker_height=jnp.max(nxt.agent_z[nh:]),
                    num_held=jnp.sum(nxt.held >= 0).astype(F32),
                    num_locked=jnp.sum(nxt.lock_team >= 0).astype(F32))
        return nxt, reward, terminated, truncated, info

    def _update_stats(self, s, seen_m, prep):
        cfg = self.cfg
        nh, nb = cfg.num_hiders, cfg.num_boxes
        st = s.stats
        disp = jnp.sqrt(jnp.sum((s.obj_pos - st.obj_start) ** 2, axis=-1))
        box_move, ramp_move = _max0(disp[:nb]), _max0(disp[nb:])
        locked = s.lock_team >= 0
        box_locks, ramp_locks = _sum0(locked[:nb]), _sum0(locked[nb:])
        sealed = self._door_sealed(s.door_pos, s.obj_pos, s.obj_angle).astype(F32)
        ramp_by_h = _any0(s.lock_team[nb:] == 0).astype(F32)
        rp = s.obj_pos[nb:]
        ramp_in = _any0(ph.in_room(rp[:, 0], rp[:, 1])).astype(F32)
        cur = jnp.stack([box_move, ramp_move, box_locks, ramp_locks, sealed, ramp_by_h,
                         ramp_in]).astype(F32)
        prep_vals = jnp.where(s.t <= self.prep_steps, cur, st.prep)
        hp = s.agent_pos[:nh]
        frac = jnp.mean(ph.in_room(hp[:, 0], hp[:, 1]).astype(F32))
        seen = jnp.any(seen_m)
        high = s.agent_z[nh:] > 0.4
        from_h = jnp.any(jnp.any(seen_m, axis=1) & high)
        live = ~prep
        st = st.replace(
            prep=prep_vals,
            in_room_sum=st.in_room_sum + frac,
            seeker_max_z=jnp.maximum(st.seeker_max_z, jnp.max(s.agent_z[nh:])),
            seen_from_height=jnp.maximum(st.seen_from_height, from_h.astype(F32)),
            seen_any=jnp.maximum(st.seen_any, (seen & live).astype(F32)),
            seen_steps=st.seen_steps + (seen & live).astype(F32),
            steps=st.steps + 1.0,
            live_steps=st.live_steps + live.astype(F32),
        )
        s = s.replace(stats=st)
        steps = jnp.maximum(st.steps, 1.0)
        live_steps = jnp.maximum(st.live_steps, 1.0)
        pv = dict(zip(PREP_STATS, [prep_vals[i] for i in range(len(PREP_STATS))], strict=True))
        info = {
            "ep/box_max_move_prep": pv["box_max_move_prep"],
            "ep/box_max_move": box_move,
            "ep/ramp_max_move_prep": pv["ramp_max_move_prep"],
            "ep/ramp_max_move": ramp_move,
            "ep/box_locks_prep": pv["box_locks_prep"],
            "ep/box_locks": box_locks,
            "ep/ramp_locks_prep": pv["ramp_locks_prep"],
            "ep/ramp_locks": ramp_locks,
            "ep/door_sealed_prep": pv["door_sealed_prep"],
            "ep/hiders_in_room_frac": st.in_room_sum / steps,
            "ep/seeker_max_height": st.seeker_max_z,
            "ep/seen_from_height": st.seen_from_height,
            "ep/ramp_locked_by_hiders_prep": pv["ramp_locked_by_hiders_prep"],
            "ep/ramp_in_room_prep": pv["ramp_in_room_prep"],
            "ep/seen_frac": st.seen_steps / live_steps,
            "ep/success": st.seen_any,
            "door_sealed": sealed,
        }
        return s, info

    # ---- views ------------------------------------------------------------------------------
    def _agent_features(self, s):
        cs, sn = jnp.cos(s.agent_angle), jnp.sin(s.agent_angle)
        team = jnp.asarray(self._team)
        return jnp.stack([
            s.agent_pos[:, 0], s.agent_pos[:, 1], s.agent_vel[:, 0], s.agent_vel[:, 1], cs, sn,
            s.agent_angvel, s.agent_z, (team == 0).astype(F32), (team == 1).astype(F32),
            (s.held >= 0).astype(F32)], axis=-1).astype(F32)

    def _object_features(self, s, mine):
        """(..., no, G) object features; ``mine`` (..., no) is the locked-by-my-team flag."""
        no = self.num_objects
        held = jnp.any(s.held[:, None] == jnp.arange(no)[None, :], axis=0).astype(F32)
        base = [s.obj_pos[:, 0], s.obj_pos[:, 1], s.obj_vel[:, 0], s.obj_vel[:, 1],
                jnp.cos(s.obj_angle), jnp.sin(s.obj_angle), s.obj_angvel,
                (s.lock_team == 0).astype(F32), (s.lock_team == 1).astype(F32)]
        tail = [held, jnp.asarray(self._is_ramp, F32)]
        shape = mine.shape
        base = [jnp.broadcast_to(x, shape) for x in base]
        tail = [jnp.broadcast_to(x, shape) for x in tail]
        return jnp.stack(base + [mine.astype(F32)] + tail, axis=-1).astype(F32)

    def _global_features(self, s):
        on_v = ph.door_on_vertical(s.door_pos).astype(F32)
        if not self.cfg.door:
            on_v = jnp.zeros((), F32)
        t = s.t.astype(F32)
        in_prep = (s.t < self.prep_steps).astype(F32)
        inv = np.float32(1.0 / self.horizon)  # a product, identical jitted and eager
        left = jnp.maximum(self.prep_steps - t, 0.0) * inv
        return jnp.stack([s.door_pos[0], s.door_pos[1], on_v, t * inv, in_prep,
                          left]).astype(F32)

    def observe(self, state):
        na, no = self.num_agents, self.num_objects
        af = take_rows(self._agent_features(state), self._obs_order).reshape(na, -1)
        team = jnp.asarray(self._team)
        parts = [af]
        if no:
            mine = state.lock_team[None, :] == team[:, None]  # (na, no)
            of = self._object_features(state, mine).reshape(na, -1)
            parts.append(of)
        g = jnp.broadcast_to(self._global_features(state), (na, self.nhf))
        parts.append(g)
        return jnp.concatenate(parts, axis=-1)

    def global_state(self, state):
        """Flat: all agents in index order, objects (the my-team slot holds 'locked'),
        globals."""
        parts = [self._agent_features(state).reshape(-1)]
        if self.num_objects:
            of = self._object_features(state, state.lock_team >= 0).reshape(-1)
            parts.append(of)
        parts.append(self._global_features(state))
        return jnp.concatenate(parts)

    def entity_names(self):
        c = self.cfg
        return (*[f"hider {i}" for i in range(c.num_hiders)],
                *[f"seeker {i}" for i in range(c.num_seekers)],
                *[f"box {i}" for i in range(c.num_boxes)],
                *[f"ramp {i}" for i in range(c.num_ramps)])

    def entity_positions(self, state):
        return jnp.concatenate([state.agent_pos, state.obj_pos], axis=0)

    def arena_bounds(self):
        return 0.0, ph.FLOOR

    def state_vector(self, state):
        """The curriculum's distance-test vector (``state_vector_names`` names its entries).

        ``state_features="full"`` (the default), every entry a length in metres, then all
        multiplied by ``state_scale``: agent positions; for every agent but frozen hiders its
        velocity times ``STATE_VELOCITY_TIME``, its facing as a unit vector times
        ``STATE_ANGLE_LENGTH`` (cosines, then sines) and its height; object positions,
        velocities times ``STATE_VELOCITY_TIME``, angles as unit vectors times
        ``STATE_ANGLE_LENGTH`` (a box's angle times 4: a square repeats every quarter turn),
        locked-by-hiders (unless the hiders are frozen), locked-by-seekers and held flags
        times ``STATE_FLAG_LENGTH``; the door position only when the game has a door
        (``cfg.door``). Types are left out (constant), as are angular velocities (they decay
        within a few steps). ``state_features="positions"``: agent, object and door
        positions (zacl 0.1's vector), times ``state_scale``.
        """
        cfg = self.cfg
        scale = np.float32(cfg.state_scale)
        if cfg.state_features == "positions":
            return (scale * jnp.concatenate([state.agent_pos.reshape(-1),
                                             state.obj_pos.reshape(-1),
                                             state.door_pos])).astype(F32)
        tv, la, lf = STATE_VELOCITY_TIME, STATE_ANGLE_LENGTH, STATE_FLAG_LENGTH
        act = self._sv_agents
        ang = state.agent_angle[act]
        parts = [state.agent_pos.reshape(-1), tv * state.agent_vel[act].reshape(-1),
                 la * jnp.cos(ang), la * jnp.sin(ang), state.agent_z[act]]
        no = self.num_objects
        if no:
            oang = state.obj_angle * jnp.asarray(self._angle_sym)
            held = jnp.any(state.held[:, None] == jnp.arange(no)[None, :], axis=0)
            parts += [state.obj_pos.reshape(-1), tv * state.obj_vel.reshape(-1),
                      la * jnp.cos(oang), la * jnp.sin(oang)]
            if not cfg.hider_frozen:
                parts.append(lf * (state.lock_team == 0).astype(F32))
            parts += [lf * (state.lock_team == 1).astype(F32), lf * held.astype(F32)]
        if cfg.door:
            parts.append(state.door_pos)
        vec = jnp.concatenate([jnp.asarray(p, F32).reshape(-1) for p in parts])
        return (scale * vec).astype(F32)


_TOUCH = 5e-3  # an agent within this of an object at a step's start is pushing it (metres)


def _wrap(a):
    return jnp.mod(a + jnp.pi, 2 * jnp.pi) - jnp.pi


def make_hide_and_seek(**kwargs) -> HideAndSeek:
    return HideAndSeek("hide-and-seek", **kwargs)


def make_ramp_use(**kwargs) -> HideAndSeek:
    """Cooperative Ramp-Use task (paper 5.4): no door, horizon 60, no preparation, one still
    hider inside the room, one seeker; the seeker scores +1 (the hider -1) on steps it sees
    the hider; ``ep/success`` is whether it ever did. Its state vector is scaled by
    ``state_scale=2.0``: with three entities (one of them still) against the quadrant game's
    five, delta 2.0 on the unscaled vector leaves the buffer far below K = 10,000 (measured
    in ``docs/hide_and_seek.md``)."""
    base = dict(num_hiders=1, num_seekers=1, num_boxes=0, num_ramps=1, door=False, horizon=60,
                prep_fraction=0.0, hider_frozen=True, hider_spawn="room", ramp_spawn="outside",
                reward_mode="success", state_scale=2.0)
    base.update(kwargs)
    return HideAndSeek("hide-and-seek-ramp-use", **base)
