"""Predator-prey on MPE particle physics (paper Appendix B; SPEC 5.1).

Team 0 are the predators, team 1 the prey. The physics is MPE's ``simple_tag`` as shipped in
``mpe2`` (sizes, accelerations, speed caps, damping 0.25, dt 0.1, soft contact forces with
force 100 and margin 1e-3; position is advanced with the old velocity, then the velocity is
damped, pushed and capped). What the paper changes, each a switch so the physics can be
checked against ``mpe2.simple_tag_v4`` with the switches off:

- ``hard_boundary``: agents are kept inside the square arena (position clipped so the disc
  stays inside, the outward velocity component zeroed) instead of simple_tag's boundary
  penalty for the prey. The rewards stay strictly zero-sum.
- ``arena_size`` and spawns: MPE's square [-1, 1]^2 (side 2.0; see docs/design.md for why
  not the paper's literal "side length 1.0") with uniform spawns (agents anywhere their disc
  fits, obstacles in the central 90%, as simple_tag), or the SACL corner layout. With
  ``valid_spawns`` (default) a start never has an agent overlapping an obstacle or another
  agent, so the prey never starts caught: each agent is placed in turn, the first of
  ``spawn_tries`` uniform candidates clear of everything placed before it, and the whole
  draw is repeated (``lax.while_loop``) in the rare case that no candidate was clear.
- ``catch_reward``: ``"any"`` (default, SPEC 5.1: +10 to the predator team and -10 to the
  prey team for every step on which some predator touches the prey, per prey) or
  ``"count"`` (simple_tag: 10 per touching predator-prey pair).

State vector (the curriculum's distance test): the positions of all entities and the
velocities of the agents (obstacles never move, so their zero velocities are left out), in
arena units; ``state_velocities=False`` keeps positions only (runs made before v0.2).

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

from zacl.envs.base import InvalidStateError, TeamEnv, check_state_shapes, take_rows, typed_kwargs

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
    arena_size: float = 2.0  # MPE's [-1, 1]^2 (docs/design.md: "State scale")
    horizon: int = 80
    layout: str = "uniform"  # "uniform" (paper) or "corners" (SACL)
    hard_boundary: bool = True
    catch_reward: str = "any"  # "any" or "count"
    valid_spawns: bool = True  # no overlaps at the start (False: independent uniform draws)
    spawn_tries: int = 8  # candidates per agent and round of the valid-spawn sampler
    state_velocities: bool = True  # agents' velocities enter the state vector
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


#: keep the contact-force sums out of the fusion that stacks them (see ``step_env``); read
#: when a step is traced, switchable only for ``benchmarks/contact_forces.py``
CONTACT_BARRIER = True


def _typed_kwargs(kwargs: dict) -> dict:
    return typed_kwargs(PredatorPreyConfig, kwargs, "predator-prey")


class PredatorPrey(TeamEnv):
    team_names = ("predator", "prey")
    fixed_episode_length = True  # no termination; every start has t = 0
    num_actions = 5
    #: a best response's own PPO settings (zacl.evaluation.exploit.br_config): 8x the
    #: training's gradient steps per sample and twice its step size. Against a ZACL prey
    #: trained for 2M steps these reach a 33% higher return in the same 4M steps than the
    #: training defaults (282 against 212; benchmarks/br_tuning.py, docs/zerosum.md)
    br_defaults = {"minibatches": 16, "lr": 1e-3}
    #: training defaults of one algo on this env (TrainConfig.for_env): PSRO's population
    #: chosen by the tuning sweep (benchmarks/sweeps.sh, docs/zerosum.md: 5 beat 3 beyond
    #: noise at 3 seeds x 1M steps)
    config_defaults = {"algo:psro": {"psro_population": 5}}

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
        if cfg.spawn_tries < 1:
            raise ValueError(f"spawn_tries must be >= 1, got {cfg.spawn_tries}")
        self.name = name
        self.cfg = cfg
        npd, npy, nob = cfg.num_predators, cfg.num_prey, cfg.num_obstacles
        self.team_sizes = (npd, npy)
        self.num_entities = npd + npy + nob
        self.horizon = cfg.horizon
        self.obs_dim = 7 * self.num_entities
        self.global_dim = 7 * self.num_entities
        na = npd + npy
        self.state_vector_dim = 2 * self.num_entities + (2 * na if cfg.state_velocities else 0)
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
    def _agent_boxes(self, layout=None):
        """Per agent the (lo, hi) corner of the square its centre is drawn from, (na, 2)."""
        cfg, na = self.cfg, self.num_agents
        half = cfg.arena_size / 2
        lim = half - self._size[:na, None]  # the disc stays inside the arena
        if (layout or cfg.layout) == "uniform":
            return -lim, lim
        # SACL corners: predators in the lower-left quarter square, prey in the upper-right
        pred = (np.arange(na)[:, None] < cfg.num_predators)
        lo = np.where(pred, -half, half / 2).astype(np.float32)
        hi = lo + half / 2
        return np.maximum(lo, -lim), np.minimum(hi, lim)

    def _draw_obstacles(self, key, layout=None):
        cfg = self.cfg
        half = cfg.arena_size / 2
        spread = 0.9 * half if (layout or cfg.layout) == "uniform" else half / 2
        return jax.random.uniform(key, (cfg.num_obstacles, 2), minval=-spread, maxval=spread)

    def _draw_independent(self, key):
        """Every entity uniform in its box, ignoring the others (``valid_spawns=False``, the
        sampler of runs made before v0.2, kept draw for draw)."""
        cfg, na = self.cfg, self.num_agents
        half = cfg.arena_size / 2
        k_agents, k_obs = jax.random.split(key)
        lim = half - self._size[:na, None]
        if cfg.layout == "uniform":
            agents = jax.random.uniform(k_agents, (na, 2), minval=-1.0, maxval=1.0) * lim
        else:
            u = jax.random.uniform(k_agents, (na, 2))
            lo = np.where(np.arange(na)[:, None] < cfg.num_predators, -half, half / 2)
            agents = jnp.clip(lo.astype(np.float32) + u * (half / 2), -lim, lim)
        return jnp.concatenate([agents, self._draw_obstacles(k_obs)], axis=0)

    def _draw_clear(self, key, layout=None):
        """Obstacles uniform, then each agent at the first of ``spawn_tries`` candidates whose
        disc overlaps nothing placed before it. Returns (positions, all agents clear)."""
        cfg, na = self.cfg, self.num_agents
        keys = jax.random.split(key, na + 1)
        lo, hi = self._agent_boxes(layout)
        placed = self._draw_obstacles(keys[0], layout)
        radii = self._size[na:]
        ok_all = jnp.ones((), bool)
        agents = []
        for i in range(na):
            cand = lo[i] + jax.random.uniform(keys[i + 1], (cfg.spawn_tries, 2)) * (hi[i] - lo[i])
            if placed.shape[0]:
                d2 = jnp.sum((cand[:, None, :] - placed[None]) ** 2, axis=-1)
                clear = jnp.all(d2 > (self._size[i] + radii[None]) ** 2, axis=-1)
            else:
                clear = jnp.ones((cfg.spawn_tries,), bool)
            j = jnp.argmax(clear)  # the first clear candidate (0 if none)
            ok_all = ok_all & clear[j]
            agents.append(cand[j])
            placed = jnp.concatenate([placed, cand[j][None]], axis=0)
            radii = np.append(radii, self._size[i])
        return jnp.concatenate([jnp.stack(agents), placed[: cfg.num_obstacles]], axis=0), ok_all

    def sample_initial_state(self, key):
        if self.cfg.valid_spawns:
            def redraw(carry):
                k, _, _ = carry
                k, sub = jax.random.split(k)
                return (k, *self._draw_clear(sub))

            pos, ok = self._draw_clear(key)
            _, pos, _ = jax.lax.while_loop(lambda c: ~c[2], redraw,
                                           (jax.random.fold_in(key, 1), pos, ok))
        else:
            pos = self._draw_independent(key)
        return PPState(pos=pos, vel=jnp.zeros_like(pos), t=jnp.zeros((), jnp.int32))

    def sample_uniform_state(self, key):
        """A state drawn uniformly over the valid state space (the ``uniform`` curriculum),
        not from rho_0: every entity where the paper layout may put it (the whole arena,
        for SACL's corner layout too), no agent overlapping another entity, and every agent
        moving with a velocity uniform in the disc of its maximum speed."""
        k_pos, k_retry, k_speed, k_dir = jax.random.split(key, 4)

        def redraw(carry):
            k, _, _ = carry
            k, sub = jax.random.split(k)
            return (k, *self._draw_clear(sub, "uniform"))

        pos, ok = self._draw_clear(k_pos, "uniform")
        _, pos, _ = jax.lax.while_loop(lambda c: ~c[2], redraw, (k_retry, pos, ok))
        na = self.num_agents
        speed = jnp.sqrt(jax.random.uniform(k_speed, (na,))) * self._max_speed  # uniform in
        angle = jax.random.uniform(k_dir, (na,), minval=-jnp.pi, maxval=jnp.pi)  # the disc
        vel = jnp.concatenate([(speed * 0.999)[:, None] * jnp.stack(
            [jnp.cos(angle), jnp.sin(angle)], axis=-1),
            jnp.zeros((self.cfg.num_obstacles, 2))], axis=0)
        return PPState(pos=pos, vel=vel.astype(pos.dtype), t=jnp.zeros((), jnp.int32))

    def _project(self, vec):
        """The state a state vector stands for, clipped into the valid box: agents inside
        the arena (as :meth:`sample_uniform_state` places them), obstacles within their
        spread, velocities within the disc of each agent's maximum speed."""
        cfg, na, ne = self.cfg, self.num_agents, self.num_entities
        half = cfg.arena_size / 2
        pos = vec[: 2 * ne].reshape(ne, 2)
        lim = half - self._size[:na, None]
        spread = 0.9 * half
        pos = jnp.concatenate([jnp.clip(pos[:na], -lim, lim),
                               jnp.clip(pos[na:], -spread, spread)], axis=0)
        if cfg.state_velocities:
            v = vec[2 * ne:].reshape(na, 2)
            speed = jnp.sqrt(jnp.sum(v**2, axis=-1, keepdims=True))
            cap = 0.999 * self._max_speed[:, None]
            v = v * jnp.minimum(1.0, cap / jnp.maximum(speed, 1e-12))
        else:
            v = jnp.zeros((na, 2), pos.dtype)
        vel = jnp.concatenate([v, jnp.zeros((cfg.num_obstacles, 2), pos.dtype)], axis=0)
        return PPState(pos=pos.astype(jnp.float32), vel=vel.astype(jnp.float32),
                       t=jnp.zeros((), jnp.int32))

    def vector_is_valid(self, vec):
        """Whether a state vector already is a valid start (inside the box, no overlap)."""
        s = self._project(vec)
        return jnp.allclose(self.state_vector(s), vec) & self.start_is_clear(s)

    def state_from_vector(self, key, vec):
        """A valid start near a state vector (the ``gmm`` and ``goalgan`` curricula's
        proposals): clipped into the box (:meth:`_project`), then every agent that overlaps
        another entity redrawn uniformly over the arena, up to ``spawn_tries`` rounds;
        a uniform valid state if overlaps remain (rare: only in crowded arenas)."""
        cfg, na = self.cfg, self.num_agents
        state = self._project(vec)
        lo, hi = self._agent_boxes("uniform")
        r = self._size[:na, None] + self._size[None, :]
        not_self = ~np.eye(na, self.num_entities, dtype=bool)

        def clashing(pos):
            d2 = jnp.sum((pos[:na, None, :] - pos[None, :, :]) ** 2, axis=-1)
            return jnp.any((d2 <= r**2) & not_self, axis=1)  # (na,)

        def body(carry):
            k, pos, n = carry
            k, sub = jax.random.split(k)
            redraw = lo + jax.random.uniform(sub, (na, 2)) * (hi - lo)
            bad = clashing(pos)
            # Redraw one clashing agent per round (the first), so a resolved pair stays put.
            first = jnp.arange(na) == jnp.argmax(bad)
            agents = jnp.where((first & bad)[:, None], redraw, pos[:na])
            return k, pos.at[:na].set(agents), n + 1

        k_fix, k_fall = jax.random.split(key)
        _, pos, _ = jax.lax.while_loop(
            lambda c: jnp.any(clashing(c[1])) & (c[2] < cfg.spawn_tries), body,
            (k_fix, state.pos, jnp.zeros((), jnp.int32)))
        fixed = state.replace(pos=pos)
        ok = self.start_is_clear(fixed)
        fallback = self.sample_uniform_state(k_fall)
        return jax.tree.map(lambda a, b: jnp.where(ok, a, b), fixed, fallback)

    def start_is_clear(self, state):
        """Whether no agent's disc overlaps an obstacle or another agent (a valid spawn)."""
        na = self.num_agents
        d2 = jnp.sum((state.pos[:na, None, :] - state.pos[None, :, :]) ** 2, axis=-1)
        r = self._size[:na, None] + self._size[None, :]
        clash = (d2 <= r**2) & ~np.eye(na, self.num_entities, dtype=bool)
        return ~jnp.any(clash)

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
        # The barrier keeps the sums as their own buffers. Without it, jax 0.12's XLA:CPU
        # fuses them into the stack below and recomputes every pair's term once per output
        # element (2.4-2.7M against 0.5-0.7M env steps/s at batch 4096; jax 0.10: 1.0-1.1x).
        # Bit-identical to the code without it on both (benchmarks/contact_forces.py).
        if CONTACT_BARRIER:
            fx, fy = jax.lax.optimization_barrier((fx, fy))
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

    def legacy_kwargs(self) -> dict:
        """The parameters that rebuild this env as zacl 0.1 made it (for run directories
        written before env parameters were recorded): side-1.0 arena for ``predator-prey``,
        independent spawns, positions-only state vector."""
        old = {"valid_spawns": False, "state_velocities": False}
        if self.name == "predator-prey":
            old["arena_size"] = 1.0
        return old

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
        return take_rows(feats, self._obs_order).reshape(self.num_agents, self.obs_dim)

    def global_state(self, state):
        return self._entity_features(state).reshape(-1)

    def entity_names(self):
        c = self.cfg
        return (*[f"predator {i}" for i in range(c.num_predators)],
                *[f"prey {i}" for i in range(c.num_prey)],
                *[f"obstacle {i}" for i in range(c.num_obstacles)])

    def entity_positions(self, state):
        return state.pos

    def arena_bounds(self):
        return -self.cfg.arena_size / 2, self.cfg.arena_size / 2

    def state_vector(self, state):
        """Positions of all entities, then (``state_velocities``) the agents' velocities."""
        parts = [state.pos.reshape(-1)]
        if self.cfg.state_velocities:
            parts.append(state.vel[: self.num_agents].reshape(-1))
        return jnp.concatenate(parts)


def make_paper(**kwargs) -> PredatorPrey:
    return PredatorPrey("predator-prey", **kwargs)


def make_sacl(**kwargs) -> PredatorPrey:
    base = dict(arena_size=4.0, layout="corners", horizon=200)
    base.update(kwargs)
    return PredatorPrey("predator-prey-sacl", **base)
