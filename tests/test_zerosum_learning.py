"""Known-answer tests of the whole zero-sum stack: every scheme runs on the MAPPO learner
through ``train()``, and what it produces is scored exactly.

Matrix games (rock-paper-scissors and the biased variant with Nash (1/2, 1/3, 1/6)): naive
self-play does not converge; FSP's average (its pool's uniform mixture), R-NaD's last
iterate and Nash-PSRO's meta-strategy mixture reach exploitability below 0.05. The games'
preset (``MatrixGameEnv.config_defaults``: 1000 envs, raw advantages, entropy annealed
from 0.5 to 0.02, a reservoir pool of every snapshot; PSRO with 6 near-pure best
responses) is what they converge with. Naive self-play runs without the entropy bonus.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from zacl.config import TrainConfig, apply_overrides
from zacl.envs.games.matrix_env import exact_exploitability_matrix
from zacl.train import Run, load_state, train

STEPS = 3_000_000  # 3000 iterations of 1000 one-step games


def _policies(run, ts):
    """Per team: the latest policy and, where the run has a pool, its output mixture."""
    env = run.env
    obs = env.observe(env.sample_initial_state(jax.random.PRNGKey(0)))
    out = {}
    for i, sl in enumerate(env.team_slices):
        actor = run.trainer.actors[i]
        out[("latest", i)] = np.asarray(jax.nn.softmax(actor.logits(
            jax.tree.map(lambda x: x[0], ts.actor_params[i]), obs[sl]))[0])
        pool = ts.pools[i]
        if pool is not None:
            params = jax.tree.map(lambda x: x[0], pool.params)
            probs = np.asarray(jax.vmap(
                lambda p, a=actor, o=obs[sl]: jax.nn.softmax(a.logits(p, o))[0])(params))
            w = np.asarray(pool.weights[0] if run.trainer.scheme == "psro"
                           else pool.valid[0], np.float64)
            out[("mixture", i)] = (w / w.sum()) @ probs
    return out


_RUNS: dict = {}


def _train(tmp_path, env, algo, steps=STEPS, extra=()):
    """Train once per (env, algo, steps, extra) per session; later tests reuse the run."""
    key = (env, algo, steps, tuple(extra))
    if key not in _RUNS:
        cfg = TrainConfig.for_env(env, algo)
        cfg = apply_overrides(cfg, ["iters_per_call=100", "checkpoint_every=100000", *extra])
        out = tmp_path / f"{env}-{algo}"
        run = Run(cfg, 1, steps, str(out))
        train(run, progress=False, evaluate=False, log=lambda *a: None)
        ts, _ = load_state(run)
        _RUNS[key] = (run, _policies(run, ts))
    return _RUNS[key]


def _expl(run, p, kind):
    return exact_exploitability_matrix(run.env, p[(kind, 0)], p[(kind, 1)])


NAIVE = ["entropy_coef=0", "entropy_anneal_iters=0"]  # latest vs latest, unregularised


@pytest.fixture(scope="module")
def tmp(tmp_path_factory):
    return tmp_path_factory.mktemp("zs-learning")


# biased-rps: out of CI for its 20-minute budget (run with -m slow)
BIASED_SLOW = pytest.param("biased-rps", marks=pytest.mark.slow)


@pytest.mark.slow  # a negative control; out of CI for its 20-minute budget
@pytest.mark.parametrize("env", ["rps", BIASED_SLOW])
def test_naive_selfplay_does_not_converge(tmp, env):
    run, p = _train(tmp, env, "selfplay", 1_000_000, NAIVE)
    assert _expl(run, p, "latest") > 0.3, p


@pytest.mark.parametrize("env", ["rps", BIASED_SLOW])
def test_fsp_average_converges(tmp, env):
    run, p = _train(tmp, env, "fsp")
    assert _expl(run, p, "mixture") < 0.05, p


@pytest.mark.parametrize("env", ["rps", BIASED_SLOW])
def test_rnad_last_iterate_converges(tmp, env):
    run, p = _train(tmp, env, "rnad")
    assert _expl(run, p, "latest") < 0.05, p


@pytest.mark.parametrize("env", ["rps", BIASED_SLOW])
def test_nash_psro_converges(tmp, env):
    run, p = _train(tmp, env, "psro", 600_000)
    assert _expl(run, p, "mixture") < 0.05, p


@pytest.mark.parametrize("algo, extra, policy", [
    ("selfplay", NAIVE, "latest"),  # a pure column strategy: a deterministic best response
    pytest.param("fsp", (), "mixture",  # a mixed one near the Nash equilibrium
                 marks=pytest.mark.slow),  # out of CI for time (73 s); run with -m slow
])
def test_best_response_pipeline_matches_the_exact_value(tmp, algo, extra, policy):
    from zacl.evaluation.exploit import exploit

    steps = 1_000_000 if algo == "selfplay" else STEPS
    run, p = _train(tmp, "biased-rps", algo, steps, extra)
    y = p[(policy, 1)]
    exact = float(np.max(run.env.game.payoff @ y))  # the row player's best-response value
    res = exploit(run.out, "column", 300_000, str(tmp / f"br-{algo}"), policy=policy,
                  episodes=4000, progress=False, log=lambda *a: None)
    assert res["br_team"] == "row"
    # 4000 episodes: the standard error of the mean is at most 3 / sqrt(4000) < 0.05
    assert abs(res["br_return_mean"] - exact) < 0.1, (res["br_return_mean"], exact, y)
