"""A two-player zero-sum matrix game as a one-step two-team environment.

Team 0 (one agent) picks a row, team 1 (one agent) a column, simultaneously; the episode
then ends in a real terminal state (``terminated``, no bootstrap) after one step, with team
rewards ``(A[a0, a1], -A[a0, a1])``. Every episode starts from the same state, so the
observation is constant: ``[1.0, t]`` for both agents (``t`` is 0 at the decision and 1 in
the terminal state), and a stationary policy is a mixed strategy of the matrix game.

The learner gives both teams one ``num_actions``, so the payoff must be square. A
rectangular game is refused unless ``pad_rectangular=True``, which pads the smaller side
with strictly dominated strategies (a padded row pays ``min(A) - 1`` against everything, a
padded column ``max(A) + 1``), which leaves the equilibria and the value unchanged (the
pads get zero weight in every equilibrium).

:func:`exact_exploitability_matrix` scores a strategy pair exactly (NashConv / 2,
OpenSpiel's convention; see :mod:`zacl.envs.games.matrix`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from zacl.envs.base import InvalidStateError, TeamEnv, check_state_shapes
from zacl.envs.games.matrix import MatrixGame, exploitability


@struct.dataclass
class MatrixState:
    t: jax.Array  # () int32: 0 before the move, 1 after it (terminal)


def pad_to_square(game: MatrixGame) -> MatrixGame:
    """Pad a rectangular game with strictly dominated strategies to make it square."""
    a = np.asarray(game.payoff, np.float64)
    n, m = a.shape
    if n < m:
        a = np.vstack([a, np.full((m - n, m), a.min() - 1.0)])
    elif m < n:
        a = np.hstack([a, np.full((n, n - m), a.max() + 1.0)])
    nash = None
    if game.nash is not None:
        k = a.shape[0]
        nash = tuple(np.pad(np.asarray(p, np.float64), (0, k - len(p))) for p in game.nash)
    return dataclasses.replace(game, payoff=a, nash=nash)


class MatrixGameEnv(TeamEnv):
    """A :class:`MatrixGame` played once: team sizes (1, 1), horizon 1, terminal after it."""

    team_names = ("row", "column")
    team_sizes = (1, 1)
    horizon = 1
    obs_dim = 2
    global_dim = 2
    state_vector_dim = 1
    #: What one-step games need (the known-answer tests converge with it): many games per
    #: iteration, raw advantages (normalising a one-step batch erases the payoff signal
    #: once a policy is nearly pure), an entropy bonus annealed from 0.5 to 0.02 so
    #: policies stay mixed while they track a moving opponent, FSP's pool a reservoir of
    #: every snapshot (the fictitious-play average), R-NaD with eta 0.5, PSRO with 6
    #: best responses (a 3x3 game needs up to 3 per team plus misses) that are nearly pure
    #: (entropy 0.01, not annealed: a soft best response biases the meta-game).
    config_defaults = {
        "num_envs": 1000, "hidden": (32, 32), "adv_norm": False, "entropy_coef": 0.5,
        "entropy_final": 0.02, "entropy_anneal_iters": 3000, "pool_kind": "reservoir",
        "pool_size": 1000, "snapshot_every": 3, "rnad_eta": 0.5, "psro_population": 6,
        "algo:psro": {"entropy_coef": 0.01, "entropy_anneal_iters": 0},
        "algo:mappo": {"entropy_coef": 0.01, "entropy_anneal_iters": 0},  # best responses
    }

    def __init__(self, game: MatrixGame, name: str | None = None,
                 pad_rectangular: bool = False):
        a = np.asarray(game.payoff, np.float64)
        if a.ndim != 2 or min(a.shape) < 1 or not np.all(np.isfinite(a)):
            raise ValueError(f"payoff must be a finite non-empty matrix, got shape {a.shape}")
        if a.shape[0] != a.shape[1]:
            if not pad_rectangular:
                raise ValueError(
                    f"{game.name}: payoff is {a.shape[0]}x{a.shape[1]}, but both teams share "
                    "one num_actions; pass pad_rectangular=True to pad the smaller side with "
                    "strictly dominated strategies")
            game = pad_to_square(game)
            a = game.payoff
        if a.shape[0] < 2:
            raise ValueError(f"{game.name}: a 1x1 game has no decision to learn")
        self.game = game
        self.name = name or game.name
        self.num_actions = int(a.shape[0])
        self._payoff = a.astype(np.float32)
        self.reward_bounds = (float(a.min()), float(a.max()))

    def sample_initial_state(self, key):
        del key  # one initial state
        return MatrixState(t=jnp.zeros((), jnp.int32))

    def step_env(self, key, state, actions):
        del key
        actions = jnp.asarray(actions)
        r = jnp.asarray(self._payoff)[actions[0], actions[1]]
        next_state = MatrixState(t=jnp.asarray(state.t) + 1)
        terminated = next_state.t >= self.horizon
        truncated = jnp.zeros((), bool)
        return next_state, jnp.stack([r, -r]), terminated, truncated, {}

    def _features(self, state):
        t = jnp.asarray(state.t).astype(jnp.float32) / self.horizon
        return jnp.stack([jnp.ones((), jnp.float32), t])

    def observe(self, state):
        return jnp.broadcast_to(self._features(state), (2, self.obs_dim))

    def global_state(self, state):
        return self._features(state)

    def state_vector(self, state):
        return jnp.asarray(state.t, jnp.float32).reshape(1)

    def check_state(self, state):
        check_state_shapes(self, state)
        t = int(np.asarray(state.t))
        if t != 0:
            raise InvalidStateError(f"{self.name}: t={t}; the only non-terminal state is t=0")

    def episode_start(self, state):
        return state.replace(t=jnp.zeros_like(state.t))


def exact_exploitability_matrix(game: MatrixGame | MatrixGameEnv, p0, p1) -> float:
    """Exploitability (NashConv / 2) of the row strategy ``p0`` and column strategy ``p1``.

    ``game`` is a :class:`MatrixGame` or a :class:`MatrixGameEnv` (then its possibly padded
    payoff is used). A strategy may also be given as a one-agent policy table of shape
    ``(1, n)`` (the team's single agent), as ``policy_tables`` style code produces.
    """
    if isinstance(game, MatrixGameEnv):
        game = game.game
    p0 = np.asarray(p0, np.float64).reshape(-1)
    p1 = np.asarray(p1, np.float64).reshape(-1)
    return exploitability(game, p0, p1)
