"""Small games with exact answers, for known-answer tests of the zero-sum stack."""

from zacl.envs.games.matrix import (
    BIASED_RPS,
    RPS,
    MatrixGame,
    best_response_values,
    exploitability,
    fictitious_play,
    nash_conv,
)

__all__ = ["BIASED_RPS", "RPS", "MatrixGame", "best_response_values", "exploitability",
           "fictitious_play", "nash_conv"]
