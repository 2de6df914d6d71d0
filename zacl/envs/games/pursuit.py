"""Grid pursuit: a tiny simultaneous-move predator-prey game that is solved exactly.

Team 0 are ``num_predators`` predators (default 2), team 1 ``num_prey`` prey (default 1),
on a ``height x width`` grid (default 3x3). Every step all agents move at once with one of
5 actions: 0 stay, 1 up (row - 1), 2 down (row + 1), 3 left (col - 1), 4 right (col + 1);
a move into a wall leaves the agent where it is. Any number of agents may share a cell.

Reward: after the move, every prey that shares its cell with at least one predator is
*caught*; the predator team receives ``catch_reward`` (default 1) per caught prey and the
prey team its negative (strictly zero-sum). Agents that swap cells pass each other without
a catch. A catch does **not** end the episode (a per-step reward, as in predator-prey);
nothing is terminal and the episode is truncated at the horizon (default 8; the protocol
tests step ``2 * horizon`` times and index states up to step 13, hence 8 rather than 6).

Initial distribution rho_0: all agents on distinct cells, uniformly over the ordered
tuples of distinct cells (a uniform random permutation of the cells), ``t = 0``.

State: ``pos`` (num_agents, 2) float32 holding integral (row, col) coordinates, agents in
index order (predators, then prey), and ``t`` () int32 the steps taken so far.

Observation of each agent (fully observable): the one-hot cell (``height * width``) of
itself, then of its teammates, then of its opponents (each in index order), then a one-hot
of the remaining steps ``horizon - t`` (``horizon + 1`` entries, so the terminal state
``t = horizon`` has its own code). ``obs_dim = num_agents * cells + horizon + 1``. The
critic's global state is the same with the agents in index order. ``state_vector`` is the
flat (row, col) positions.

:mod:`zacl.evaluation.exact` enumerates the states of this game and computes exact
policy values, best responses, exploitability and the game value.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from zacl.envs.base import InvalidStateError, TeamEnv, check_state_shapes, take_rows

#: (d_row, d_col) of the 5 actions: stay, up, down, left, right
MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], np.int32)


@struct.dataclass
class GridState:
    pos: jax.Array  # (num_agents, 2) float32, integral (row, col)
    t: jax.Array  # () int32


def _as_int(name: str, value) -> int:
    if isinstance(value, bool) or not (isinstance(value, int | np.integer)
                                       or (isinstance(value, float) and value.is_integer())):
        raise ValueError(f"grid-pursuit parameter {name} must be an integer, got {value!r}")
    return int(value)


class GridPursuit(TeamEnv):
    team_names = ("predator", "prey")
    num_actions = 5

    def __init__(self, height: int = 3, width: int = 3, num_predators: int = 2,
                 num_prey: int = 1, horizon: int = 8, catch_reward: float = 1.0,
                 name: str = "grid-pursuit"):
        height, width = _as_int("height", height), _as_int("width", width)
        num_predators, num_prey = _as_int("num_predators", num_predators), _as_int(
            "num_prey", num_prey)
        horizon = _as_int("horizon", horizon)
        if height < 1 or width < 1:
            raise ValueError("grid-pursuit needs height >= 1 and width >= 1")
        if num_predators < 1 or num_prey < 1:
            raise ValueError("grid-pursuit needs >= 1 predator and >= 1 prey")
        if num_predators + num_prey > height * width:
            raise ValueError(f"{num_predators + num_prey} agents do not fit on distinct cells "
                             f"of a {height}x{width} grid")
        if horizon < 1:
            raise ValueError("horizon must be >= 1")
        if isinstance(catch_reward, bool) or not np.isfinite(float(catch_reward)):
            raise ValueError(f"catch_reward must be a finite number, got {catch_reward!r}")
        self.name = name
        self.height, self.width = height, width
        self.num_predators, self.num_prey = num_predators, num_prey
        self.catch_reward = float(catch_reward)
        self.reward_bounds = (0.0, self.catch_reward * num_prey)
        self.num_cells = height * width
        self.team_sizes = (num_predators, num_prey)
        self.horizon = horizon
        na = num_predators + num_prey
        self.obs_dim = na * self.num_cells + horizon + 1
        self.global_dim = self.obs_dim
        self.state_vector_dim = 2 * na
        team = [0] * num_predators + [1] * num_prey
        order = []
        for i in range(na):
            mates = [j for j in range(na) if j != i and team[j] == team[i]]
            opps = [j for j in range(na) if team[j] != team[i]]
            order.append([i] + mates + opps)
        self._obs_order = np.array(order, np.int32)

    # ---- states -------------------------------------------------------------------------
    def sample_initial_state(self, key):
        cells = jax.random.permutation(key, self.num_cells)[: self.num_agents]
        pos = jnp.stack([cells // self.width, cells % self.width], axis=-1)
        return GridState(pos=pos.astype(jnp.float32), t=jnp.zeros((), jnp.int32))

    def check_state(self, state):
        check_state_shapes(self, state)
        pos = np.asarray(state.pos, np.float64)
        if np.any(pos != np.round(pos)):
            raise InvalidStateError(f"{self.name}: positions must be integral cell coordinates")
        if np.any(pos < 0) or np.any(pos[:, 0] > self.height - 1) or np.any(
                pos[:, 1] > self.width - 1):
            raise InvalidStateError(
                f"{self.name}: an agent lies outside the {self.height}x{self.width} grid")
        t = int(np.asarray(state.t))
        if not 0 <= t < self.horizon:
            raise InvalidStateError(f"{self.name}: t={t} outside [0, {self.horizon})")

    def episode_start(self, state):
        return state.replace(t=jnp.zeros_like(state.t))

    # ---- dynamics -----------------------------------------------------------------------
    def step_env(self, key, state, actions):
        del key  # deterministic
        pos = jnp.asarray(state.pos)
        move = jnp.asarray(MOVES)[jnp.asarray(actions)].astype(pos.dtype)
        hi = jnp.array([self.height - 1, self.width - 1], pos.dtype)
        new_pos = jnp.clip(pos + move, 0, hi)
        npd = self.num_predators
        same = jnp.all(new_pos[:npd, None, :] == new_pos[None, npd:, :], axis=-1)  # (npd, nprey)
        catches = jnp.sum(jnp.any(same, axis=0))
        r = self.catch_reward * catches.astype(jnp.float32)
        t = jnp.asarray(state.t) + 1
        next_state = GridState(pos=new_pos, t=t)
        return (next_state, jnp.stack([r, -r]), jnp.zeros((), bool), t >= self.horizon,
                {"catches": catches})

    # ---- views --------------------------------------------------------------------------
    def _cells(self, state):
        pos = jnp.asarray(state.pos).astype(jnp.int32)
        return pos[:, 0] * self.width + pos[:, 1]

    def _time_code(self, state):
        remaining = jnp.clip(self.horizon - jnp.asarray(state.t), 0, self.horizon)
        return jax.nn.one_hot(remaining, self.horizon + 1, dtype=jnp.float32)

    def observe(self, state):
        onehot = jax.nn.one_hot(self._cells(state), self.num_cells, dtype=jnp.float32)
        per_agent = take_rows(onehot, self._obs_order).reshape(self.num_agents, -1)
        time = jnp.broadcast_to(self._time_code(state), (self.num_agents, self.horizon + 1))
        return jnp.concatenate([per_agent, time], axis=-1)

    def global_state(self, state):
        onehot = jax.nn.one_hot(self._cells(state), self.num_cells, dtype=jnp.float32)
        return jnp.concatenate([onehot.reshape(-1), self._time_code(state)])

    def state_vector(self, state):
        return jnp.asarray(state.pos, jnp.float32).reshape(-1)
