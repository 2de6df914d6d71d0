"""Exact exploitability on matrix games against analytic answers."""

import numpy as np
import pytest

from zacl.envs.games import BIASED_RPS, RPS, exploitability, fictitious_play, nash_conv


@pytest.mark.parametrize("game", [RPS, BIASED_RPS])
def test_known_nash_has_zero_exploitability(game):
    x, y = game.nash
    assert exploitability(game, x, y) == pytest.approx(0.0, abs=1e-12)


def test_biased_rps_nash_is_not_uniform():
    u = np.full(3, 1 / 3)
    # by hand, with a, b, c = 1, 2, 3 and u uniform:
    # A u = (b - a, a - c, c - b) / 3 = (1, -2, 1) / 3     -> row best response gains 1/3
    # u A = (a - b, c - a, b - c) / 3 = (-1, 2, -1) / 3    -> column best response gains 1/3
    assert nash_conv(BIASED_RPS, u, u) == pytest.approx(2 / 3)
    assert exploitability(BIASED_RPS, u, u) == pytest.approx(1 / 3)


def test_pure_strategy_in_rps():
    rock = np.array([1.0, 0, 0])
    # paper beats rock (+1) for either side: nash_conv = 1 + 1
    assert nash_conv(RPS, rock, rock) == pytest.approx(2.0)


@pytest.mark.parametrize("game", [RPS, BIASED_RPS])
def test_fictitious_play_average_converges(game):
    x, y, curve = fictitious_play(game, 3000, average=True)
    assert curve[-1] < 0.05
    np.testing.assert_allclose(x, game.nash[0], atol=0.05)


def test_naive_self_play_does_not_converge_on_rps():
    _, _, curve = fictitious_play(RPS, 3000, average=False)
    # best response to the latest strategy cycles among pure strategies
    assert np.min(curve[100:]) >= 0.5


def test_bad_profile_is_refused():
    with pytest.raises(ValueError, match="probability vector"):
        exploitability(RPS, [0.5, 0.5], [1 / 3] * 3)
    with pytest.raises(ValueError, match="probability vector"):
        exploitability(RPS, [0.5, 0.6, -0.1], [1 / 3] * 3)
