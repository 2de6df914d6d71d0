"""The ZACL curriculum: a diversified state buffer scored by learning progress."""

from zacl.curriculum.buffer import StateBuffer, init_buffer, insert, rescore, sample_indices
from zacl.curriculum.scores import (
    SCORE_NORMS,
    SCORES,
    combine_teams,
    ensemble_variance,
    relative_variance,
)

__all__ = ["SCORES", "SCORE_NORMS", "StateBuffer", "combine_teams", "ensemble_variance",
           "init_buffer", "insert", "relative_variance", "rescore", "sample_indices"]
