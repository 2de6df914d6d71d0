"""Small games with exact answers, for known-answer tests of the zero-sum stack.

- :mod:`~zacl.envs.games.matrix`: matrix games (RPS, biased RPS) and their exploitability;
- :mod:`~zacl.envs.games.matrix_env`: a matrix game as a one-step two-team env;
- :mod:`~zacl.envs.games.pursuit`: a tiny grid pursuit game, solved exactly by
  :mod:`zacl.evaluation.exact`;
- :mod:`~zacl.envs.games.memory`: a cue shown once and answered later, which only a policy
  with memory solves (the recurrent-policy tests).

:func:`register_games` adds them to an env registry (``zacl.envs`` calls it); it is a
function so that this package never imports ``zacl.envs`` itself (no import cycle).
"""

from collections.abc import Callable

from zacl.envs.games.matrix import (
    BIASED_RPS,
    RPS,
    MatrixGame,
    best_response_values,
    exploitability,
    fictitious_play,
    nash_conv,
)
from zacl.envs.games.matrix_env import MatrixGameEnv, exact_exploitability_matrix
from zacl.envs.games.memory import MemoryCue
from zacl.envs.games.pursuit import GridPursuit, GridState


def make_rps(**kwargs) -> MatrixGameEnv:
    return MatrixGameEnv(RPS, name="rps", **kwargs)


def make_biased_rps(**kwargs) -> MatrixGameEnv:
    return MatrixGameEnv(BIASED_RPS, name="biased-rps", **kwargs)


def make_grid_pursuit(**kwargs) -> GridPursuit:
    return GridPursuit(name="grid-pursuit", **kwargs)


def make_memory_cue(**kwargs) -> MemoryCue:
    return MemoryCue(name="memory-cue", **kwargs)


def register_games(register: Callable) -> None:
    """Register "rps", "biased-rps", "grid-pursuit" and "memory-cue" with
    ``register(name, factory)``."""
    register("rps", make_rps)
    register("biased-rps", make_biased_rps)
    register("grid-pursuit", make_grid_pursuit)
    register("memory-cue", make_memory_cue)


__all__ = ["BIASED_RPS", "RPS", "GridPursuit", "GridState", "MatrixGame", "MatrixGameEnv",
           "MemoryCue", "make_memory_cue",
           "best_response_values", "exact_exploitability_matrix", "exploitability",
           "fictitious_play", "make_biased_rps", "make_grid_pursuit", "make_rps", "nash_conv",
           "register_games"]
