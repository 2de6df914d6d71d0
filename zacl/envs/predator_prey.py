"""Predator-prey on MPE particle physics (paper Appendix B; SPEC 5.1).

Team 0 are the predators, team 1 the prey. The physics is MPE's ``simple_tag`` as shipped in
``mpe2`` (sizes, accelerations, speed caps, damping 0.25, dt 0.1, soft contact forces with
force 100 and margin 1e-3; position is advanced with the old velocity, then the velocity is
damped, pushed and capped). What the paper changes, each a switch so the physics can be
checked against ``mpe2.simple_tag_v4`` with the switches off:

- ``hard_boundary``: agents are kept inside the square arena (position clipped so the disc
  stays inside, the outward velocity component zeroed) instead of simple_tag's boundary
  penalty for the prey. The rewards stay strictly zero-sum.
- ``arena_size`` and spawns: the paper's square of side 1.0 with uniform spawns (agents
  anywhere their disc fits, obstacles in the central 90%), or the SACL corner layout.
- ``catch_reward``: ``"any"`` (default, SPEC 5.1: +10 to the predator team and -10 to the
  prey team for every step on which some predator touches the prey, per prey) or
  ``"count"`` (simple_tag: 10 per touching predator-prey pair).

Observation of each agent (fully observable): for every entity, itself first, then the
other agents in index order, then the obstacles: position (2), velocity (2) and a type
one-hot (predator, prey, obstacle), so ``obs_dim = 7 * num_entities``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from zacl.envs.base import InvalidStateError, TeamEnv, check_state_shapes, typed_kwargs

# Discrete actions: idle, -x, +x, -y, +y (MPE's order).
ACTION_DIRECTIONS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.float32)


@struct.dataclass
class PPState:
    pos: jax.Array  # (num_entities, 2): predators, prey, obstacles
    vel: jax.Array  # (num_entities, 2); obstacles always zero
    t: jax.Array  # () int32, steps taken in this episode


@dataclass(frozen=True)
class PredatorPreyConfig:
    num_predators: int = 3
    num_prey: int = 1
    num_obstacles: int = 2
    arena_size: float = 1.0
    horizon: int = 80
    layout: str = "uniform"  # "uniform" (paper) or "corners" (SACL)
    hard_boundary: bool = True
    catch_reward: str = "any"  # "any" or "count"
    reward_scale: float = 10.0
    predator_size: float = 0.075
    prey_size: float = 0.05
    obstacle_size: float = 0.2
    predator_accel: float = 3.0
    prey_accel: float = 4.0
    predator_max_speed: float = 1.0
    prey_max_speed: float = 1.3
    dt: float = 0.1
    damping: float = 0.25
    contact_force: float = 100.0
    contact_margin: float = 1e-3


def _typed_kwargs(kwargs: dict) -> dict:
    return typed_kwargs(PredatorPreyConfig, kwargs, "predator-prey")


class PredatorPrey(TeamEnv):
    team_names = ("predator", "prey")
    num_actions = 5

    def __init__(self, name: str = "predator-prey", **kwargs):
        cfg = PredatorPreyConfig(**_typed_kwargs(kwargs))
        if cfg.num_predators < 1 or cfg.num_prey < 1 or cfg.num_obstacles < 0:
            raise ValueError("predator-prey needs >= 1 predator, >= 1 prey and >= 0 obstacles")
        if cfg.layout not in ("uniform", "corners"):
            raise ValueError(f"layout must be 'uniform' or 'corners', got {cfg.layout!r}")
        if cfg.catch_reward not in ("any", "count"):
            raise ValueError(f"catch_reward must be 'any' or 'count', got {cfg.catch_reward!r}")
        if cfg.horizon < 1 or cfg.arena_size <= 0:
            raise ValueError("horizon must be >= 1 and arena_size > 0")
        self.name = name
        self.cfg = cfg
        npd, npy, nob = cfg.num_predators, cfg.num_prey, cfg.num_obstacles
        self.team_sizes = (npd, npy)
        self.num_entities = npd + npy + nob
        self.horizon = cfg.horizon
        self.obs_dim = 7 * self.num_entities
        self.global_dim = 7 * self.num_entities
        self.state_vector_dim = 2 * self.num_entities
        na = npd + npy
        self._size = np.array([cfg.predator_size] * npd + [cfg.prey_size] * npy
                              + [cfg.obstacle_size] * nob, np.float32)
        self._accel = np.array([cfg.predator_accel] * npd + [cfg.prey_accel] * npy, np.float32)
        self._max_speed = np.array([cfg.predator_max_speed] * npd + [cfg.prey_max_speed] * npy,
                                   np.float32)
        types = np.zeros((self.num_entities, 3), np.float32)
        types[:npd, 0] = 1
        types[npd:na, 1] = 1
        types[na:, 2] = 1
        self._types = types
        # Entity order seen by each agent: itself, the other agents, the obstacles.
        order = [[i] + [j for j in range(na) if j != i] + list(range(na, self.num_entities))
                 for i in range(na)]
        self._obs_order = np.array(order, np.int32)

    # ---- initial states -----------------------------------------------------------------
    def sample_initial_state(self, key):
        cfg = self.cfg
        half = cfg.arena_size / 2
        na = self.num_agents
        k_agents, k_obs = jax.random.split(key)
        if cfg.layout == "uniform":
            lim = half - self._size[:na, None]
            agents = jax.random.uniform(k_agents, (na, 2), minval=-1.0, maxval=1.0) * lim
        else:  # SACL corners: predators lower-left quarter-square, prey upper-right
            u = jax.random.uniform(k_agents, (na, 2))
            lo = np.where(np.arange(na)[:, None] < cfg.num_predators, -half, half / 2)
            lo = lo.astype(np.float32)
            agents = lo + u * (half / 2)
            lim = half - self._size[:na, None]
            agents = jnp.clip(agents, -lim, lim)
        spread = 0.9 * half if cfg.layout == "uniform" else half / 2
        obstacles = jax.random.uniform(k_obs, (cfg.num_obstacles, 2), minval=-spread,
                                       maxval=spread)
        pos = jnp.concatenate([agents, obstacles], axis=0)
        return PPState(pos=pos, vel=jnp.zeros_like(pos), t=jnp.zeros((), jnp.int32))

    def check_state(self, state):
        check_state_shapes(self, state)
        pos, vel, t = (np.asarray(x) for x in (state.pos, state.vel, state.t))
        na = self.num_agents
        if self.cfg.hard_boundary:
            half = self.cfg.arena_size / 2
            lim = half - self._size[:na, None] + 1e-5
            if np.any(np.abs(pos[:na]) > lim):
                raise InvalidStateError(
                    f"{self.name}: an agent lies outside the arena [-{half}, {half}]^2")
            if np.any(np.abs(pos[na:]) > half):
                raise InvalidStateError(f"{self.name}: an obstacle lies outside the arena")
        speed = np.linalg.norm(vel[:na], axis=-1)
        if np.any(speed > self._max_speed + 1e-5):
            raise InvalidStateError(f"{self.name}: an agent moves faster than its max speed")
        if np.any(vel[na:] != 0):
            raise InvalidStateError(f"{self.name}: obstacles cannot move (velocity must be 0)")
        if not 0 <= int(t) < self.horizon:
            raise InvalidStateError(f"{self.name}: t={int(t)} outside [0, {self.horizon})")

    # ---- dynamics -----------------------------------------------------------------------
    def step_env(self, key, state, actions):
        cfg = self.cfg
        na = self.num_agents
        pos, vel = jnp.asarray(state.pos), jnp.asarray(state.vel)
        force_u = jnp.asarray(ACTION_DIRECTIONS)[actions] * self._accel[:, None]
        # Soft contact forces (MPE), unrolled over the pairs that involve an agent: under
        # vmap every term is a vector over the batch, which XLA fuses into one loop.
        k = cfg.contact_margin
        size = self._size
        fx = [force_u[i, 0] for i in range(na)]
        fy = [force_u[i, 1] for i in range(na)]
        px = [pos[i, 0] for i in range(self.num_entities)]
        py = [pos[i, 1] for i in range(self.num_entities)]
        for i in range(na):
            for j in range(i + 1, self.num_entities):
                dx, dy = px[i] - px[j], py[i] - py[j]
                dist = jnp.maximum(jnp.sqrt(dx * dx + dy * dy), 1e-6)  # coincident: no force
                pen = jnp.logaddexp(0.0, -(dist - float(size[i] + size[j])) / k) * k
                c = cfg.contact_force * pen / dist
                fx[i], fy[i] = fx[i] + c * dx, fy[i] + c * dy
                if j < na:
                    fx[j], fy[j] = fx[j] - c * dx, fy[j] - c * dy
        force = jnp.stack([jnp.stack(fx), jnp.stack(fy)], axis=-1)
        # Integrate agents only (obstacles are immovable); mpe2's order.
        a_pos = pos[:na] + vel[:na] * cfg.dt
        a_vel = vel[:na] * (1.0 - cfg.damping) + force * cfg.dt  # mass 1
        speed = jnp.sqrt(jnp.sum(a_vel**2, axis=-1, keepdims=True))
        cap = self._max_speed[:, None]
        a_vel = jnp.where(speed > cap, a_vel / jnp.maximum(speed, 1e-12) * cap, a_vel)
        if cfg.hard_boundary:
            lim = cfg.arena_size / 2 - self._size[:na, None]
            a_pos = jnp.clip(a_pos, -lim, lim)
            outward = (jnp.abs(a_pos) >= lim) & (a_vel * a_pos > 0)  # on the wall, pushing out
            a_vel = jnp.where(outward, 0.0, a_vel)
        new_pos = pos.at[:na].set(a_pos)
        new_vel = vel.at[:na].set(a_vel)
        # Catches on the new positions.
        npd = cfg.num_predators
        d = new_pos[:npd, None, :] - new_pos[None, npd:na, :]
        touch = jnp.sum(d**2, axis=-1) < (self._size[:npd, None] + self._size[None, npd:na]) ** 2
        if cfg.catch_reward == "any":
            catches = jnp.sum(jnp.any(touch, axis=0))
        else:
            catches = jnp.sum(touch)
        r = cfg.reward_scale * catches.astype(jnp.float32)
        reward = jnp.stack([r, -r])
        t = state.t + 1
        next_state = PPState(pos=new_pos, vel=new_vel, t=t)
        truncated = t >= self.horizon
        terminated = jnp.zeros((), bool)
        return next_state, reward, terminated, truncated, {"catches": catches}

    def episode_start(self, state):
        return state.replace(t=jnp.zeros_like(state.t))

    @property
    def entity_layout(self):
        """Per-agent observation blocks (name, count, features) for attention networks:
        the agent itself, the other agents, the obstacles."""
        na, feat = self.num_agents, self.obs_dim // self.num_entities
        return (("self", 1, feat), ("agents", na - 1, feat),
                ("obstacles", self.num_entities - na, feat))

    @property
    def global_layout(self):
        """Global-state blocks for attention critics: every agent, then the obstacles."""
        na, feat = self.num_agents, self.obs_dim // self.num_entities
        return (("agents", na, feat), ("obstacles", self.num_entities - na, feat))

    @property
    def reward_bounds(self) -> tuple[float, float]:
        """Least and greatest team-0 (predator) reward of one step."""
        cfg = self.cfg
        per = cfg.num_prey if cfg.catch_reward == "any" else cfg.num_prey * cfg.num_predators
        return 0.0, cfg.reward_scale * per

    # ---- views --------------------------------------------------------------------------
    def _entity_features(self, state):
        return jnp.concatenate([state.pos, state.vel, jnp.asarray(self._types)], axis=-1)

    def observe(self, state):
        feats = self._entity_features(state)  # (E, 7)
        return feats[self._obs_order].reshape(self.num_agents, self.obs_dim)

    def global_state(self, state):
        return self._entity_features(state).reshape(-1)

    def state_vector(self, state):
        return state.pos.reshape(-1)


def make_paper(**kwargs) -> PredatorPrey:
    return PredatorPrey("predator-prey", **kwargs)


def make_sacl(**kwargs) -> PredatorPrey:
    base = dict(arena_size=4.0, layout="corners", horizon=200)
    base.update(kwargs)
    return PredatorPrey("predator-prey-sacl", **base)
