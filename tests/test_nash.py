"""The LP zero-sum solver against analytic equilibria and LP duality."""

import numpy as np
import pytest

from zacl.envs.games import BIASED_RPS, RPS
from zacl.zerosum import game_value, solve_zero_sum


def _is_simplex(p, n):
    return p.shape == (n,) and np.all(p >= 0) and abs(p.sum() - 1) < 1e-12


def _check_duality(a, x, y, v, tol=1e-7):
    a = np.asarray(a, np.float64)
    assert _is_simplex(x, a.shape[0]) and _is_simplex(y, a.shape[1])
    assert (x @ a).min() == pytest.approx(v, abs=tol)  # x guarantees v against every column
    assert (a @ y).max() == pytest.approx(v, abs=tol)  # y concedes at most v to every row


def test_rps_uniform_value_zero():
    x, y, v = solve_zero_sum(RPS.payoff)
    np.testing.assert_allclose(x, 1 / 3, atol=1e-9)
    np.testing.assert_allclose(y, 1 / 3, atol=1e-9)
    assert v == pytest.approx(0.0, abs=1e-12)


def test_biased_rps():
    x, y, v = solve_zero_sum(BIASED_RPS.payoff)
    np.testing.assert_allclose(x, [1 / 2, 1 / 3, 1 / 6], atol=1e-9)
    np.testing.assert_allclose(y, [1 / 2, 1 / 3, 1 / 6], atol=1e-9)
    assert v == pytest.approx(0.0, abs=1e-12)


def test_matching_pennies_and_a_skewed_2x2():
    x, y, v = solve_zero_sum([[1, -1], [-1, 1]])
    np.testing.assert_allclose(x, 0.5, atol=1e-9)
    np.testing.assert_allclose(y, 0.5, atol=1e-9)
    assert v == pytest.approx(0.0, abs=1e-12)
    # [[3, -1], [-2, 1]]: x = (3, 4)/7, y = (2, 5)/7, value 1/7 (indifference by hand)
    a = [[3, -1], [-2, 1]]
    x, y, v = solve_zero_sum(a)
    np.testing.assert_allclose(x, [3 / 7, 4 / 7], atol=1e-9)
    np.testing.assert_allclose(y, [2 / 7, 5 / 7], atol=1e-9)
    assert v == pytest.approx(1 / 7, abs=1e-12)


def test_dominated_strategy_gets_no_weight():
    # row 2 is strictly dominated by row 0; the rest is matching pennies shifted by +2
    a = [[3, 1], [1, 3], [0, 0]]
    x, y, v = solve_zero_sum(a)
    np.testing.assert_allclose(x, [0.5, 0.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(y, [0.5, 0.5], atol=1e-9)
    assert v == pytest.approx(2.0, abs=1e-12)
    # iterated dominance: column 1 is dominated for the minimiser, then row 1 for the
    # maximiser; the pure saddle (0, 0) with value 2 remains
    x, y, v = solve_zero_sum([[2, 4], [1, 5], [1, 3]])
    np.testing.assert_allclose(x, [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(y, [1, 0], atol=1e-9)
    assert v == pytest.approx(2.0, abs=1e-12)


def test_rectangular_games():
    # 2x3: the column player mixes its first two columns, the third is dominated
    a = [[1, -1, 5], [-1, 1, 5]]
    x, y, v = solve_zero_sum(a)
    np.testing.assert_allclose(x, [0.5, 0.5], atol=1e-9)
    np.testing.assert_allclose(y, [0.5, 0.5, 0.0], atol=1e-9)
    assert v == pytest.approx(0.0, abs=1e-12)
    # 2x4: checked through duality and against the value worked by hand
    a = [[2, 3, 1, 5], [4, 1, 6, 0]]
    x, y, v = solve_zero_sum(a)
    _check_duality(a, x, y, v)
    # by hand: with weight p on row 0 the columns pay 4 - 2p, 1 + 2p, 6 - 5p, 5p; the lower
    # envelope peaks where 1 + 2p = 6 - 5p: p = 5/7, value 17/7 (columns 1 and 2 mixed)
    np.testing.assert_allclose(x, [5 / 7, 2 / 7], atol=1e-9)
    assert v == pytest.approx(17 / 7, abs=1e-9)


def test_one_by_one_row_and_column():
    x, y, v = solve_zero_sum([[4.5]])
    assert x.tolist() == [1.0] and y.tolist() == [1.0] and v == 4.5
    x, y, v = solve_zero_sum([[3, -2, 7]])  # a single row: the column player picks the min
    np.testing.assert_allclose(y, [0, 1, 0], atol=1e-9)
    assert v == pytest.approx(-2.0)
    x, y, v = solve_zero_sum([[3], [-2], [7]])  # a single column: the row player picks the max
    np.testing.assert_allclose(x, [0, 0, 1], atol=1e-9)
    assert v == pytest.approx(7.0)
    assert game_value([3, -2, 7]) == pytest.approx(-2.0)  # 1-D is one row


def test_constant_matrix():
    x, y, v = solve_zero_sum(np.full((3, 4), -2.5))
    np.testing.assert_allclose(x, 1 / 3)
    np.testing.assert_allclose(y, 1 / 4)
    assert v == -2.5


def test_degenerate_saddle_with_ties():
    # many equilibria (rows 0 and 1 identical, a saddle at value 1)
    a = [[1, 2, 1], [1, 2, 1], [0, 3, -1]]
    x, y, v = solve_zero_sum(a)
    _check_duality(a, x, y, v)
    assert v == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("shape", [(2, 2), (3, 5), (7, 3), (10, 10), (25, 5), (1, 6)])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_random_games_satisfy_lp_duality(shape, scale):
    rng = np.random.default_rng(hash((shape, scale)) % 2**32)
    for _ in range(10):
        a = rng.normal(size=shape) * scale
        x, y, v = solve_zero_sum(a)
        _check_duality(a, x, y, v, tol=1e-7 * max(1.0, scale))
        assert v == pytest.approx(x @ a @ y, abs=1e-12 * max(1.0, scale))


def test_integer_games_with_many_ties():
    rng = np.random.default_rng(1)
    for _ in range(30):
        a = rng.integers(-1, 2, size=(rng.integers(1, 7), rng.integers(1, 7)))
        x, y, v = solve_zero_sum(a)
        _check_duality(a, x, y, v)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="2-D"):
        solve_zero_sum(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="non-empty"):
        solve_zero_sum(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="NaN"):
        solve_zero_sum([[0.0, np.nan]])
