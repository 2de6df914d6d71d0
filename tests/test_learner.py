"""The MAPPO / ZACL learner in-process on a small predator-prey config.

One ZACL trainer (horizon 5, rollout 16, so automatic resets happen inside every rollout)
is initialised and iterated a few times in a module-scoped fixture with one jitted
``iterate``; the tests read that run and reuse the compiled functions.
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from zacl.config import TrainConfig
from zacl.envs import make
from zacl.learner.mappo import Trainer
from zacl.learner.value_norm import ValueNorm

HORIZON = 5
CFG = TrainConfig(num_envs=8, rollout_len=16, epochs=1, minibatches=2, hidden=(16,),
                  capacity=64, max_insert=32, delta=0.3, p_exp=1.0)
N_ITERS = 4


@pytest.fixture(scope="module")
def env():
    return make("predator-prey", horizon=HORIZON)


@pytest.fixture(scope="module")
def run(env):
    tr = Trainer(env, CFG)
    ts0 = jax.jit(tr.init)(jax.random.PRNGKey(0))
    iterate = jax.jit(tr.iterate)
    states, metrics = [ts0], []
    for _ in range(N_ITERS):
        ts, m = iterate(states[-1])
        states.append(ts)
        metrics.append(jax.device_get(m))
    return {"tr": tr, "iterate": iterate, "states": states, "metrics": metrics,
            "vscore": jax.jit(tr.variance_scores)}


# ---- helpers ------------------------------------------------------------------------------
def _members(params):
    """Flattened parameter vector of each member of a stacked ensemble: (m, P)."""
    leaves = jax.tree.leaves(params)
    m = leaves[0].shape[0]
    return np.concatenate([np.asarray(x).reshape(m, -1) for x in leaves], axis=1)


def _adam(opt):
    is_adam = lambda x: isinstance(x, optax.ScaleByAdamState)  # noqa: E731
    found = [x for x in jax.tree.leaves(opt, is_leaf=is_adam) if is_adam(x)]
    assert len(found) == 1
    return found[0]


def _same_members(tree):
    return jax.tree.map(lambda x: jnp.broadcast_to(x[:1], x.shape), tree)


def _glob_batch(env, n=32, seed=1):
    states = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(seed), n))
    return jax.vmap(env.global_state)(states)


def _valid_buffer(buf):
    valid = np.asarray(buf.valid)
    return (valid, np.asarray(buf.vecs)[valid], jax.tree.map(lambda x: np.asarray(x)[valid],
                                                             buf.states))


# ---- iterate ------------------------------------------------------------------------------
def test_iterate_runs_and_metrics_are_finite(run):
    assert int(run["states"][-1].iteration) == N_ITERS
    for m in run["metrics"]:
        for k in ("buffer/size", "buffer/inserted", "episodes", "from_buffer",
                  "predator/value_loss", "prey/entropy"):
            assert k in m, k
        for k, v in m.items():
            assert np.all(np.isfinite(v)), (k, v)
    assert run["metrics"][0]["episodes"] == 3 * CFG.num_envs  # 16 steps, horizon 5


def test_trainer_state_is_finite(run):
    for leaf in jax.tree.leaves(run["states"][-1]):
        leaf = np.asarray(leaf)
        if np.issubdtype(leaf.dtype, np.floating) and leaf.ndim and leaf.size:
            if leaf.shape[0] == CFG.capacity:  # buffer scores may be -inf where empty
                continue
            assert np.all(np.isfinite(leaf))


# ---- critic ensemble ----------------------------------------------------------------------
def test_each_team_has_m_critics_with_own_initialisation(run):
    tr, ts0 = run["tr"], run["states"][0]
    assert tr.m == 3
    for team in range(2):
        for leaf in jax.tree.leaves(ts0.critic_params[team]):
            assert leaf.shape[0] == 3
        p = _members(ts0.critic_params[team])
        for a, b in itertools.combinations(range(3), 2):
            assert not np.allclose(p[a], p[b]), (team, a, b)
    assert not np.allclose(_members(ts0.critic_params[0]), _members(ts0.critic_params[1]))


def test_critics_stay_different_and_all_train(run):
    ts0, ts = run["states"][0], run["states"][-1]
    for team in range(2):
        p0, p = _members(ts0.critic_params[team]), _members(ts.critic_params[team])
        for j in range(3):
            assert not np.allclose(p[j], p0[j]), "a critic member did not train"
        for a, b in itertools.combinations(range(3), 2):
            assert not np.allclose(p[a], p[b])


def test_each_critic_member_has_its_own_optimiser_state(run):
    ts0, ts = run["states"][0], run["states"][-1]
    for team in range(2):
        adam = _adam(ts.critic_opt[team])
        np.testing.assert_array_equal(np.asarray(adam.count), [N_ITERS * CFG.minibatches] * 3)
        for moments in (adam.mu, adam.nu):
            for leaf in jax.tree.leaves(moments):
                assert leaf.shape[0] == 3
            v = _members(moments)
            assert np.all(np.any(v != 0, axis=1))
            for a, b in itertools.combinations(range(3), 2):
                assert not np.allclose(v[a], v[b]), (team, a, b)
        # The initial moments are zero for every member.
        assert not np.any(_members(_adam(ts0.critic_opt[team]).mu))
    # Actors: one optimiser state each, not stacked.
    for team in range(2):
        a = _adam(ts.actor_opt[team])
        assert np.asarray(a.count).shape == ()
        assert int(a.count) == N_ITERS * CFG.minibatches


def test_identical_members_diverge_by_their_own_minibatches(run):
    """Same parameters, same optimiser state, same data: only the minibatch permutation
    differs between members, and it must make them differ after one update."""
    ts = run["states"][-1]
    same = ts.replace(critic_params=tuple(_same_members(p) for p in ts.critic_params),
                      critic_opt=tuple(_same_members(o) for o in ts.critic_opt))
    for team in range(2):
        p = _members(same.critic_params[team])
        assert np.all(p == p[:1])
    out, _ = run["iterate"](same)
    for team in range(2):
        p = _members(out.critic_params[team])
        for a, b in itertools.combinations(range(3), 2):
            assert not np.allclose(p[a], p[b]), (team, a, b)


# ---- variance score -----------------------------------------------------------------------
def test_variance_score_zero_for_identical_critics_positive_otherwise(run, env):
    ts = run["states"][-1]
    glob = _glob_batch(env)
    s = np.asarray(run["vscore"](ts, glob))
    assert s.shape == (32,)
    assert np.all(s > 1e-8), s
    same = ts.replace(critic_params=tuple(_same_members(p) for p in ts.critic_params))
    s0 = np.asarray(run["vscore"](same, glob))
    np.testing.assert_allclose(s0, 0.0, atol=1e-9)
    # Identical critics in one team only: that team contributes nothing.
    half = ts.replace(critic_params=(_same_members(ts.critic_params[0]),
                                     ts.critic_params[1]))
    s_half = np.asarray(run["vscore"](half, glob))
    assert np.all(s_half > 0) and np.all(s_half < s)


def test_variance_score_per_team_and_denormalised(run, env):
    ts = run["states"][-1]
    glob = _glob_batch(env)
    fns = {"both": run["vscore"]}
    for team in ("team0", "team1"):
        fns[team] = jax.jit(Trainer(env, dataclasses.replace(CFG, score_team=team))
                            .variance_scores)
    by_team = {team: np.asarray(f(ts, glob)) for team, f in fns.items()}
    np.testing.assert_allclose(by_team["both"], 0.5 * (by_team["team0"] + by_team["team1"]),
                               rtol=1e-5)
    assert not np.allclose(by_team["team0"], by_team["team1"])
    # The variance is of de-normalised values: it scales with the team's value std squared
    # and ignores its mean.
    f = fns["team0"]

    def with_norm(mean, std):
        vn = ValueNorm(jnp.float32(mean), jnp.float32(std**2 + mean**2), jnp.float32(1.0))
        return ts.replace(vnorm=(vn, ts.vnorm[1]))

    a = np.asarray(f(with_norm(0.0, 1.0), glob))
    b = np.asarray(f(with_norm(5.0, 3.0), glob))
    np.testing.assert_allclose(b, 9.0 * a, rtol=1e-3)


# ---- resets -------------------------------------------------------------------------------
SLOTS = [2, 5, 17, 30, 31, 63]
MARK = np.float32(0.3)
P_EXPS = (1.0, 0.0, 0.3)


def _hand_buffer(env, empty, valid_slots, seed=3):
    """The trainer's ``empty`` buffer with ``valid_slots`` filled by hand.

    Valid slots hold random positions with agent velocity 0.3 (a marker no default state has);
    empty slots hold garbage (position 0.45, velocity -0.77) that must never come out."""
    k = empty.capacity
    e, na = env.num_entities, env.num_agents
    valid = np.zeros(k, bool)
    valid[valid_slots] = True
    rng = np.random.default_rng(seed)
    pos = np.full((k, e, 2), 0.45, np.float32)
    pos[valid] = rng.uniform(-0.4, 0.4, (valid.sum(), e, 2))
    vel = np.zeros((k, e, 2), np.float32)
    vel[:, :na] = np.where(valid[:, None, None], MARK, -0.77)
    scores = np.where(valid, rng.uniform(0.5, 2.0, k), -np.inf).astype(np.float32)
    states = empty.states.replace(pos=jnp.asarray(pos), vel=jnp.asarray(vel),
                                  t=jnp.zeros(k, jnp.int32))
    return empty.replace(states=states, vecs=jnp.asarray(pos.reshape(k, -1)),
                         scores=jnp.asarray(scores), valid=jnp.asarray(valid))


@pytest.fixture(scope="module")
def resets(run, env):
    """800 resets (100 calls of ``sample_resets``) for each p_exp in P_EXPS from the
    hand-filled buffer, and at p_exp = 1 from the empty buffer and from a two-state buffer
    with scores 1 and 3; all in one jitted call."""
    empty = run["states"][0].buffer
    assert int(empty.size) == 0
    hand = _hand_buffer(env, empty, SLOTS)
    two = _hand_buffer(env, empty, [4, 9])
    two = two.replace(scores=two.scores.at[4].set(1.0).at[9].set(3.0))
    fns = {p: jax.vmap(Trainer(env, dataclasses.replace(CFG, p_exp=p)).sample_resets,
                       in_axes=(0, None)) for p in P_EXPS}

    @jax.jit
    def draw(keys, hand, two, empty):
        out = {f"p{p}": f(keys, hand) for p, f in fns.items()}
        out["empty"] = fns[1.0](keys, empty)
        out["two"] = fns[1.0](keys, two)
        return out

    out = draw(jax.random.split(jax.random.PRNGKey(11), 100), hand, two, empty)
    flat = jax.tree.map(lambda x: np.asarray(x).reshape((-1,) + x.shape[2:]), out)
    return {"hand_buf": hand, "two_buf": two, **flat}


def _match_rows(pos, buf_pos):
    """Index of the buffer row equal to each position (-1 where none)."""
    d = np.abs(pos.reshape(len(pos), 1, -1) - buf_pos.reshape(1, len(buf_pos), -1)).max(-1)
    return np.where(d.min(1) < 1e-6, d.argmin(1), -1)


def test_sample_resets_p_exp_one_only_buffer_states(resets, env):
    states, used = resets["p1.0"]
    assert np.all(used)
    rows = _match_rows(states.pos, np.asarray(resets["hand_buf"].states.pos)[SLOTS])
    assert np.all(rows >= 0)
    assert len(set(rows.tolist())) == len(SLOTS)  # every stored state gets drawn
    np.testing.assert_array_equal(states.vel[:, :env.num_agents], MARK)
    np.testing.assert_array_equal(states.t, 0)


def test_sample_resets_p_exp_zero_only_default_states(resets):
    states, used = resets["p0.0"]
    assert not np.any(used)
    np.testing.assert_array_equal(states.vel, 0.0)
    np.testing.assert_array_equal(states.t, 0)
    assert np.all(_match_rows(states.pos, np.asarray(resets["hand_buf"].states.pos)) < 0)
    assert len(np.unique(states.pos.reshape(len(states.pos), -1), axis=0)) == len(states.pos)


def test_sample_resets_empty_buffer_gives_default_states(resets):
    states, used = resets["empty"]
    assert not np.any(used)
    np.testing.assert_array_equal(states.vel, 0.0)
    np.testing.assert_array_equal(states.t, 0)


def test_sample_resets_mixture_at_p_exp(resets, env):
    states, used = resets["p0.3"]
    assert 0.24 < used.mean() < 0.36, used.mean()  # 800 draws: sd 0.016
    rows = _match_rows(states.pos, np.asarray(resets["hand_buf"].states.pos)[SLOTS])
    np.testing.assert_array_equal(rows >= 0, used)  # buffer states exactly where "used"
    np.testing.assert_array_equal(states.vel[used][:, :env.num_agents], MARK)
    np.testing.assert_array_equal(states.vel[~used], 0.0)


def test_sample_resets_follow_scores(resets):
    states, used = resets["two"]
    assert np.all(used)
    rows = _match_rows(states.pos, np.asarray(resets["two_buf"].states.pos)[[4, 9]])
    assert np.all(rows >= 0)
    np.testing.assert_allclose(np.mean(rows == 1), 0.75, atol=0.05)  # 800 draws: sd 0.015


def test_mappo_has_one_critic_and_no_buffer(env):
    tr = Trainer(env, dataclasses.replace(CFG, algo="mappo"))
    assert tr.m == 1 and not tr.cfg.curriculum
    ts = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
    assert ts.buffer is None
    for team in range(2):
        for leaf in jax.tree.leaves(ts.critic_params[team]):
            assert leaf.shape[0] == 1
    states, used = tr.sample_resets(jax.random.PRNGKey(1), None)
    assert not np.any(np.asarray(used))
    np.testing.assert_array_equal(np.asarray(states.vel), 0.0)


# ---- the curriculum in a real run ---------------------------------------------------------
def test_first_iteration_resets_default_then_from_buffer(run):
    m = run["metrics"]
    assert m[0]["from_buffer"] == 0  # the buffer was empty during the first rollout
    for it in m[1:]:
        assert it["episodes"] > 0 and it["starts"] > 0
        assert it["from_buffer"] == it["starts"]  # p_exp = 1


def test_rollout_restarts_from_buffer_states(run, env):
    tr, ts = run["tr"], run["states"][-1]
    assert int(ts.buffer.size) > 0
    _, traj, stats = jax.jit(tr.rollout)(ts, jax.random.PRNGKey(5))
    t = np.asarray(traj.state.t)  # (T, B)
    done = np.asarray(traj.terminated | traj.truncated)
    # Episodes start (t == 0) exactly after a done, inside the rollout.
    np.testing.assert_array_equal(t[1:] == 0, done[:-1])
    starts = t[1:] == 0
    assert starts.sum() >= 2 * CFG.num_envs
    pos = np.asarray(traj.state.pos)[1:][starts]
    vel = np.asarray(traj.state.vel)[1:][starts]
    _, _, bstates = _valid_buffer(ts.buffer)
    # match on positions and velocities: with velocities in the state vector, two stored
    # states may share positions (agents pinned in corners) and differ in velocity
    both = np.concatenate([pos.reshape(len(pos), -1), vel.reshape(len(vel), -1)], 1)
    bboth = np.concatenate([bstates.pos.reshape(len(bstates.pos), -1),
                            bstates.vel.reshape(len(bstates.vel), -1)], 1)
    rows = _match_rows(both, bboth)
    assert np.all(rows >= 0), "an automatic reset did not come from the buffer"
    np.testing.assert_allclose(pos, bstates.pos[rows], atol=1e-6)
    # Starts are counted where they are played: the ones at the beginning of the rollout
    # (envs whose episode ended on the previous rollout's last step) and those inside it.
    n_starts = done[:-1].sum() + np.asarray(ts.fresh).sum()
    assert float(stats["from_buffer"]) == float(stats["starts"]) == n_starts
    assert float(stats["eps_env"].sum()) == done.sum()


def test_buffer_grows_and_stays_delta_apart(run, env):
    sizes = [int(ts.buffer.size) for ts in run["states"]]
    assert sizes[0] == 0
    assert all(b >= a for a, b in zip(sizes, sizes[1:], strict=False)), sizes
    assert sizes[1] > 0 and sizes[-1] > sizes[1], sizes
    assert sizes[-1] <= CFG.capacity
    for ts in run["states"][1:]:
        valid, vecs, states = _valid_buffer(ts.buffer)
        d2 = np.sum((vecs[:, None].astype(np.float64) - vecs[None]) ** 2, -1)
        iu = np.triu_indices(len(vecs), 1)
        assert np.all(d2[iu] > CFG.delta**2 - 1e-4)
        # The stored vectors are the state vectors of the stored states ...
        np.testing.assert_allclose(np.asarray(jax.vmap(env.state_vector)(states)), vecs,
                                   atol=1e-6)
        # ... which are episode starts (t reset to 0), not mid-episode states.
        np.testing.assert_array_equal(states.t, 0)
        scores = np.asarray(ts.buffer.scores)
        assert np.all(np.isfinite(scores[valid])) and np.all(np.isneginf(scores[~valid]))
    m = run["metrics"]
    for i in range(N_ITERS):
        assert 0 <= m[i]["buffer/inserted"] <= CFG.max_insert
        assert m[i]["buffer/size"] == sizes[i + 1]


def test_stored_states_were_visited(run):
    """Every stored state is a state of some earlier rollout, not an invented one: its
    agents move (default states have zero velocity) for most entries."""
    _, _, states = _valid_buffer(run["states"][-1].buffer)
    moving = np.any(states.vel != 0, axis=(1, 2))
    assert moving.mean() > 0.5


def test_relative_score_divides_by_value_and_return_spread(run, env):
    """``score_norm=relative``: each team's ensemble variance over (mean value^2 + the value
    normaliser's variance), averaged over the teams; unchanged when values and returns are
    scaled together."""
    ts = run["states"][-1]
    glob = _glob_batch(env)
    tr = Trainer(env, dataclasses.replace(CFG, score_norm="relative"))
    got = np.asarray(jax.jit(tr.variance_scores)(ts, glob))
    want = []
    for i in range(2):
        v = np.asarray(tr._team_values(ts.critic_params[i], ts.vnorm[i], glob), np.float64)
        std = float(ts.vnorm[i].stats()[1])
        want.append(v.var(axis=0) / (v.mean(axis=0) ** 2 + std**2))
    np.testing.assert_allclose(got, 0.5 * (want[0] + want[1]), rtol=1e-4)
    plain = np.asarray(run["vscore"](ts, glob))
    assert not np.allclose(got, plain)
    vn0, vn1 = ts.vnorm
    scaled = ts.replace(vnorm=tuple(ValueNorm(vn.mean * 4.0, vn.mean_sq * 16.0, vn.debias)
                                    for vn in (vn0, vn1)))
    np.testing.assert_allclose(np.asarray(jax.jit(tr.variance_scores)(scaled, glob)), got,
                               rtol=1e-3)


def test_buffer_scores_are_latest_ensemble_variance(run, env):
    ts = run["states"][-1]
    valid, _, states = _valid_buffer(ts.buffer)
    glob = jax.vmap(env.global_state)(states)
    want = np.asarray(run["vscore"](ts, glob))
    got = np.asarray(ts.buffer.scores)[valid]
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_attention_network_trains_in_the_learner():
    from zacl.networks import EntityActor, EntityCriticEnsemble

    env = make("predator-prey", horizon=HORIZON)
    cfg = dataclasses.replace(CFG, network="attention", embed=16, heads=2, hidden=(16,))
    tr = Trainer(env, cfg)
    assert isinstance(tr.actors[0], EntityActor)
    assert isinstance(tr.critic, EntityCriticEnsemble)
    ts0 = tr.init(jax.random.PRNGKey(0))
    ts1, metrics = jax.jit(tr.iterate)(ts0)
    moved = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), ts0.actor_params,
                         ts1.actor_params)
    assert max(jax.tree.leaves(moved)) > 0
    assert np.isfinite(float(metrics["predator/value_loss"]))


class _TwoHeadGame:
    """A one-step game with two action heads per agent: (3 moves, 2 bets)."""

    @staticmethod
    def make():
        from zacl.envs.games.matrix import RPS
        from zacl.envs.games.matrix_env import MatrixGameEnv

        class TwoHead(MatrixGameEnv):
            @property
            def action_dims(self):
                return (3, 2)

            def step_env(self, key, state, actions):
                a = jnp.asarray(actions)  # (2 agents, 2 heads)
                nxt, r, term, trunc, info = super().step_env(key, state, a[:, 0])
                bet = 1.0 + a[0, 1] + a[1, 1]  # both bets raise the stakes
                return nxt, r * bet, term, trunc, info

        return TwoHead(RPS, name="two-head-rps")


def test_multi_head_actions_learn_and_sum_log_probs():
    from zacl.learner.mappo import logp_heads, sample_heads

    env = _TwoHeadGame.make()
    logits = jnp.array([[0.0, 1.0, 2.0, 0.5, -0.5]])
    acts = sample_heads(jax.random.PRNGKey(0), logits, (3, 2))
    assert acts.shape == (1, 2) and 0 <= int(acts[0, 0]) < 3 and 0 <= int(acts[0, 1]) < 2
    lp, ent = logp_heads(logits, jnp.array([[2, 0]]), (3, 2))
    want = jax.nn.log_softmax(logits[0, :3])[2] + jax.nn.log_softmax(logits[0, 3:])[0]
    np.testing.assert_allclose(lp[0], want, rtol=1e-6)
    for algo in ("selfplay", "fsp"):
        tr = Trainer(env, TrainConfig(env="two-head-rps", algo=algo, num_envs=20, groups=2))
        ts, metrics = jax.jit(tr.iterate)(tr.init(jax.random.PRNGKey(1)))
        assert tr.actors[0].net.out == 5  # logits of both heads, concatenated
        assert np.isfinite(float(metrics["row/policy_loss"]))


def test_own_ensemble_targets_change_only_the_critics(env):
    """``ensemble_targets=own``: each member regresses on the GAE return of its own value.
    The actors learn from the ensemble-mean advantage either way, so one update from the
    same state gives the same actors and different critics."""
    out = {}
    for mode in ("shared", "own"):
        tr = Trainer(env, dataclasses.replace(CFG, ensemble_targets=mode))
        ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
        out[mode], _ = jax.jit(tr.iterate)(ts)
    a, b = out["shared"], out["own"]
    for x, y in zip(jax.tree.leaves(a.actor_params), jax.tree.leaves(b.actor_params),
                    strict=True):
        np.testing.assert_array_equal(x, y)
    diff = max(float(jnp.abs(x - y).max()) for x, y in
               zip(jax.tree.leaves(a.critic_params), jax.tree.leaves(b.critic_params),
                   strict=True))
    assert diff > 1e-6


def test_aligned_rollouts_draw_only_the_last_steps_starts_and_stay_bit_identical(env):
    """With every episode ending on a rollout's last step (fixed-length episodes, rollout =
    horizon), the learner draws only that step's starts: the same training either way."""
    cfg = dataclasses.replace(CFG, rollout_len=0, p_exp=0.5)  # T = the horizon
    fast, slow = Trainer(env, cfg), Trainer(env, cfg)
    assert fast.learner.aligned and not Trainer(env, CFG).learner.aligned  # CFG: T 16, horizon 5
    slow.learner.aligned = False  # every step's starts drawn, as for any env
    out = []
    for tr in (fast, slow):
        ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
        it = jax.jit(tr.iterate)
        for _ in range(3):
            ts, m = it(ts)
        out.append(ts)
    assert int(out[0].buffer.size) > 0 and float(m["from_buffer"]) > 0
    for a, b in zip(jax.tree.leaves(out[0]), jax.tree.leaves(out[1]), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not make("grid-pursuit").fixed_episode_length
    # active at the defaults of both paper games (rollout = horizon), the SACL layout too
    for name in ("predator-prey", "predator-prey-sacl", "hide-and-seek"):
        assert Trainer(make(name), TrainConfig.for_env(name, "zacl")).learner.aligned, name


def test_the_feistel_shuffle_trains_and_only_changes_the_minibatches(env):
    """``shuffle=feistel`` draws other minibatches from the same key: after one iteration
    the parameters differ from the default's, the rollout's statistics do not, and
    training stays finite; the default is unchanged ``jax.random.permutation``."""
    out = []
    for shuffle in ("sort", "feistel"):
        tr = Trainer(env, dataclasses.replace(CFG, shuffle=shuffle))
        ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
        ts, m = jax.jit(tr.iterate)(ts)
        out.append((ts, m))
    (a, ma), (b, mb) = out
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(b.actor_params))
    assert any(not np.array_equal(np.asarray(x), np.asarray(y)) for x, y in
               zip(jax.tree.leaves(a.actor_params), jax.tree.leaves(b.actor_params), strict=True))
    rollout = [k for k in ma if "return" in k or k == "episodes"]
    assert rollout
    for k in rollout:  # the rollout came before the update: its figures are the same
        np.testing.assert_array_equal(np.asarray(ma[k]), np.asarray(mb[k]))
    from zacl.config import ConfigError, validate

    with pytest.raises(ConfigError, match="shuffle"):
        validate(dataclasses.replace(CFG, shuffle="random"))
