"""The curriculum is live at the shipped defaults, not only correct.

A buffer whose invariants hold but which never fills or evicts passes every unit test; zacl
0.1 shipped exactly that (a side-1 arena at delta 1.0 held ~300 of 2000 states). These tests
train with each predator-prey env's default ZACL config (the paper's delta = 1.0, K = 2000,
P_exp 0.7; smaller networks and fewer epochs only where they do not touch the buffer) and
fail if the buffer goes quiet: it must fill to capacity, then keep inserting and evicting,
keep sampling young states, and hold states that move away from rho_0's over training.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from zacl.config import TrainConfig
from zacl.envs import make
from zacl.learner.mappo import Trainer

ITERS = 24  # 24 x 8000 env steps


def _train(env_name: str, iters: int, **overrides):
    cfg = TrainConfig.for_env(env_name, "zacl", **overrides)
    env = make(env_name, **cfg.env_kwargs)
    tr = Trainer(env, cfg)
    ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
    ts, metrics = jax.jit(tr.iterate_many, static_argnums=1)(ts, iters)
    return tr, ts, {k: np.asarray(v) for k, v in metrics.items()}


@pytest.fixture(scope="module", params=["predator-prey", "predator-prey-sacl"])
def live(request):
    # epochs and hidden sizes cut the cost of the update; the rollout, the buffer settings
    # (delta, capacity, max_insert, p_exp) and the ensemble are the shipped defaults
    return request.param, *_train(request.param, ITERS, epochs=1, hidden=(32, 32))


def test_defaults_are_the_papers(live):
    name, tr, _, _ = live
    cfg = tr.cfg
    assert (cfg.delta, cfg.capacity, cfg.p_exp, cfg.ensemble) == (1.0, 2000, 0.7, 3)
    assert tr.T * tr.B == 8000 if name == "predator-prey" else tr.T * tr.B == 20000


def test_buffer_fills_to_capacity_then_evicts(live):
    name, tr, ts, m = live
    size, ins, ev = m["buffer/size"], m["buffer/inserted"], m["buffer/evicted"]
    full = np.flatnonzero(size == tr.cfg.capacity)
    assert full.size, f"{name}: the buffer never filled (largest size {size.max():.0f})"
    first = full[0]
    assert first <= 16, f"{name}: filled only at iteration {first}"
    after = slice(first + 1, None)
    assert np.all(size[after] == tr.cfg.capacity)
    # full and still taking states in: every later iteration inserts and evicts
    assert np.all(ins[after] > 20), ins[after]
    assert np.all(ev[after] > 20), ev[after]
    np.testing.assert_array_equal(ins[after], ev[after])  # full: one out for each one in
    assert int(ts.buffer.valid.sum()) == tr.cfg.capacity


def test_buffer_turns_over_and_samples_young_states(live):
    name, tr, ts, m = live
    born = np.asarray(ts.buffer.born)
    # the stored states are not the frozen early set: most entered in the last half
    assert np.mean(born >= ITERS // 2) > 0.5, np.bincount(born)
    assert m["buffer/age_sampled"][-1] < ITERS / 2
    # sampling is spread over many states, not stuck on a handful
    assert m["buffer/ess_frac"][-1] > 0.2
    # and the episodes do start from it at about p_exp
    share = m["from_buffer"][-4:].sum() / m["starts"][-4:].sum()
    assert 0.6 < share < 0.8, share


def test_stored_states_move_away_from_rho0(live):
    name, tr, ts, m = live
    d = m["buffer/rho0_dist"]
    assert d[-1] > 1.05 and d[-1] > d[3], d


# ---- hide-and-seek: the paper's delta 2.0; K = 10,000 at scale (slow), 1,000 in CI --------
HNS_FAST = dict(network="mlp", hidden=(32,), epochs=1, phase_eval_episodes=0)


def _check_fill_then_evict(m, capacity, by):
    size, ins, ev = m["buffer/size"], m["buffer/inserted"], m["buffer/evicted"]
    full = np.flatnonzero(size == capacity)
    assert full.size and full[0] <= by, f"not full by iteration {by}: sizes {size}"
    after = slice(full[0] + 1, None)
    assert np.all(ins[after] > 20) and np.all(ev[after] > 20), (ins, ev)
    assert m["buffer/rho0_dist"][-1] > 1.0


@pytest.mark.parametrize("name", ["hide-and-seek", "hide-and-seek-ramp-use"])
def test_hide_and_seek_buffer_fills_and_evicts(name):
    tr, ts, m = _train(name, 8, capacity=1000, **HNS_FAST)
    assert tr.cfg.delta == 2.0 and tr.cfg.max_insert == 256
    _check_fill_then_evict(m, 1000, by=5)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["hide-and-seek", "hide-and-seek-ramp-use"])
def test_hide_and_seek_buffer_fills_and_evicts_at_paper_capacity(name):
    """The same at K = 10,000 (256 inserts per iteration at most: full after ~40)."""
    tr, ts, m = _train(name, 50, **HNS_FAST)
    assert tr.cfg.capacity == 10_000
    _check_fill_then_evict(m, 10_000, by=45)


def test_ramp_use_easy_prior_enters_the_buffer():
    """All prior_states easy starts enter (the prior skips the distance test: at delta 2.0
    only about a tenth of them are delta apart)."""
    cfg = TrainConfig.for_env("hide-and-seek-ramp-use", "zacl", prior_states=200,
                              **HNS_FAST)
    tr = Trainer(make("hide-and-seek-ramp-use"), cfg)
    ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
    assert int(ts.buffer.size) == 200
    np.testing.assert_array_equal(np.asarray(ts.buffer.scores)[np.asarray(ts.buffer.valid)], 1)
