"""Known-answer tests on the tiny grid pursuit game (3x3, two predators, one prey, horizon
6), scored exactly by backward induction (:mod:`zacl.evaluation.exact`). Slow: minutes each.

- The approximate best-response pipeline (``zacl exploit``: MAPPO against a frozen team)
  reaches the exact best-response value within 5%.
- FSP, PFSP, R-NaD and PSRO lower the exact exploitability below that of the initial (near
  uniform) policies. FSP's output is its pool's mixture: the test checks both its per-state
  average policy and an upper bound on the episode-level mixture's exploitability (each
  member best-responded to separately, weighted), which bounds the true value from above.
  PSRO's output is its Nash mixture over a few members, scored by the belief-grid bounds of
  :meth:`PursuitModel.mixture_best_response` (the best response may use the history).

Self-play and ZACL (self-play with the curriculum) with an entropy bonus of 0.2 lower it
too (last iterates; measured 1.24 and 1.20 at 1M steps).

Measured on the 2-core VM (see the issue notes): naive self-play (entropy 0.01) does *not*
lower it at these budgets (2.2-2.6), nor does PSRO with nearly deterministic best
responses (entropy 0.01: 2.46 with population 3, 2.38 with 6); with soft best responses
(entropy 0.2) and population 6 PSRO does. Only the soft variants are asserted.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.config import TrainConfig, apply_overrides
from zacl.evaluation.exact import PursuitModel, policy_tables
from zacl.train import Run, load_state, train

pytestmark = pytest.mark.slow
BASE = ["env.horizon=6", "iters_per_call=20", "checkpoint_every=100000"]
FSP = ["adv_norm=off", "pool_size=300", "snapshot_every=5", "pool_kind=reservoir",
       "entropy_coef=0.3", "entropy_final=0.02", "entropy_anneal_iters=1600"]
RNAD = ["num_envs=500", "lr=1e-4", "rnad_reg_every=100", "rnad_eta=0.5"]
PSRO = ["psro_population=6", "entropy_coef=0.2"]
SOFT = ["entropy_coef=0.2"]  # self-play with an entropy bonus: soft best responses


def _run(tmp_path, algo, steps, extra=()):
    cfg = apply_overrides(TrainConfig.for_env("grid-pursuit", algo), BASE + list(extra))
    run = Run(cfg, 1, steps, str(tmp_path / algo))
    if steps:
        train(run, progress=False, evaluate=False, log=lambda *a: None)
        ts, _ = load_state(run)
    else:
        ts = run.init_state()
    return run, ts


def _fn(run, i, params):
    return lambda o: run.trainer.actors[i].logits(params, o)


def _latest(ts, i):
    return jax.tree.map(lambda x: x[0], ts.actor_params[i])


def _mixture_fn(run, ts, i):
    pool = jax.tree.map(lambda x: x[0], ts.pools[i])
    w = pool.valid.astype(jnp.float32)
    w = w / w.sum()

    def fn(o):
        pr = jax.vmap(lambda p: jax.nn.softmax(run.trainer.actors[i].logits(p, o)))(pool.params)
        return jnp.log(jnp.einsum("p,p...->...", w, pr) + 1e-12)

    return fn, pool, np.asarray(w)


@pytest.fixture(scope="module")
def initial(tmp_path_factory):
    run, ts = _run(tmp_path_factory.mktemp("init"), "selfplay", 0)
    model = PursuitModel(run.env)
    res = model.evaluate(*policy_tables(run.env, _fn(run, 0, _latest(ts, 0)),
                                        _fn(run, 1, _latest(ts, 1)), model=model))
    return model, res


def test_best_response_pipeline_matches_exact_value(tmp_path, initial):
    import json
    import os

    from zacl import checkpoint
    from zacl.evaluation.exploit import exploit

    model, res = initial
    run, ts = _run(tmp_path, "selfplay", 0)
    os.makedirs(run.out)  # an untrained run directory: the initial policies
    checkpoint.save(run.path("checkpoint.npz"), ts, {"iteration": 0, "env_steps": 0})
    with open(run.path("config.json"), "w") as f:
        json.dump(run.config_record(), f)
    out = exploit(run.out, "prey", 2_000_000, str(tmp_path / "br"), progress=False,
                  overrides=["lr=1e-3"], log=lambda *a: None)
    exact = res.br0  # the predators' exact best-response return against the initial prey
    se = out["episode_std_per_seed"][0] / np.sqrt(out["episodes_per_seed"])
    assert out["br_return_mean"] <= exact + 3 * se
    assert out["br_return_mean"] >= 0.95 * exact, (out["br_return_mean"], exact)


@pytest.mark.parametrize("algo, steps, extra", [("fsp", 1_000_000, FSP),
                                                ("pfsp", 1_000_000, FSP),
                                                ("rnad", 2_000_000, RNAD),
                                                ("selfplay", 1_000_000, SOFT),
                                                ("zacl", 1_000_000, SOFT)])
def test_scheme_lowers_exact_exploitability(tmp_path, initial, algo, steps, extra):
    model, res0 = initial
    run, ts = _run(tmp_path, algo, steps, extra)
    if algo in ("rnad", "selfplay", "zacl"):  # the last iterate
        res = model.evaluate(*policy_tables(run.env, _fn(run, 0, _latest(ts, 0)),
                                            _fn(run, 1, _latest(ts, 1)), model=model))
        assert res.exploitability < res0.exploitability, (res, res0)
        return
    fns = [_mixture_fn(run, ts, i) for i in range(2)]
    avg = model.evaluate(*policy_tables(run.env, fns[0][0], fns[1][0], model=model))
    assert avg.exploitability < res0.exploitability, (avg, res0)
    # upper bound for the episode-level mixture: sum_p w_p * BR(member p)
    lat = [_latest(ts, i) for i in range(2)]
    br0 = br1 = 0.0
    _, pool1, w1 = fns[1]
    for k in np.nonzero(w1 > 0)[0]:
        p = jax.tree.map(lambda x, k=k: x[k], pool1.params)
        br0 += w1[k] * model.evaluate(*policy_tables(
            run.env, _fn(run, 0, lat[0]), _fn(run, 1, p), model=model)).br0
    _, pool0, w0 = fns[0]
    for k in np.nonzero(w0 > 0)[0]:
        p = jax.tree.map(lambda x, k=k: x[k], pool0.params)
        br1 += w0[k] * model.evaluate(*policy_tables(
            run.env, _fn(run, 0, p), _fn(run, 1, lat[1]), model=model)).br1
    assert (br0 + br1) / 2 < res0.exploitability, ((br0 + br1) / 2, res0)


def test_psro_mixture_lowers_exact_exploitability(tmp_path, initial):
    model, res0 = initial
    run, ts = _run(tmp_path, "psro", 1_000_000, PSRO)
    tables, weights = [[], []], []
    for i in range(2):
        pool = jax.tree.map(lambda x: x[0], ts.pools[i])
        weights.append(np.asarray(pool.weights, np.float64))
        for k in range(len(weights[i])):
            p = jax.tree.map(lambda x, k=k: x[k], pool.params)
            fns = [_fn(run, 0, p if i == 0 else _latest(ts, 0)),
                   _fn(run, 1, p if i == 1 else _latest(ts, 1))]
            tables[i].append(policy_tables(run.env, *fns, model=model)[i])
    assert weights[0][0] == 0 and weights[1][0] == 0  # the initial policy is not a member
    lower, upper = model.mixture_exploitability(tables[0], weights[0], tables[1], weights[1])
    assert lower <= upper + 1e-9
    assert upper < res0.exploitability, (lower, upper, res0)
