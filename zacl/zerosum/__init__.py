"""Zero-sum game tools: exact matrix-game solvers shared by PSRO's meta-solver and the
exact-exploitability evaluation."""

from zacl.zerosum.nash import game_value, solve_zero_sum

__all__ = ["game_value", "solve_zero_sum"]
