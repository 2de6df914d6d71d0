"""The ZACL curriculum: a diversified state buffer scored by learning progress."""

from zacl.curriculum.buffer import StateBuffer, init_buffer, insert, rescore, sample_indices
from zacl.curriculum.scores import SCORES, combine_teams, ensemble_variance

__all__ = ["SCORES", "StateBuffer", "combine_teams", "ensemble_variance", "init_buffer",
           "insert", "rescore", "sample_indices"]
