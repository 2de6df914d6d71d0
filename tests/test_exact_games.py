"""Exact evaluation of the small games: matrix env, grid pursuit and its backward induction.

Known answers worked by hand, brute-force enumeration of deterministic policies on tiny
grids, and consistency between the JAX env and the numpy transition model of the solver.
"""

from __future__ import annotations

import functools
import itertools
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.envs.games import (
    BIASED_RPS,
    RPS,
    GridPursuit,
    GridState,
    MatrixGame,
    MatrixGameEnv,
    exact_exploitability_matrix,
    exploitability,
    register_games,
)
from zacl.evaluation.exact import (
    PursuitModel,
    exact_exploitability,
    factor_joint,
    policy_tables,
    solve_game,
)
from zacl.zerosum import solve_zero_sum


@functools.cache
def _model(**kwargs) -> PursuitModel:
    return PursuitModel(GridPursuit(**kwargs))


@functools.cache
def _solution(**kwargs):
    return _model(**kwargs).solve()


def _random_tables(model, team, rng, sharp=1.0):
    k = model.team_sizes[team]
    logits = sharp * rng.normal(size=(model.horizon, model.num_states, k, 5))
    p = np.exp(logits)
    return p / p.sum(-1, keepdims=True)


# ---- matrix env ---------------------------------------------------------------------------
@pytest.mark.parametrize("game", [RPS, BIASED_RPS])
def test_matrix_env_rewards_and_terminal(game):
    env = MatrixGameEnv(game)
    assert env.team_sizes == (1, 1) and env.num_actions == 3 and env.horizon == 1
    state = env.sample_initial_state(jax.random.PRNGKey(0))
    env.check_state(state)
    obs0 = np.asarray(env.observe(state))
    np.testing.assert_array_equal(obs0, [[1.0, 0.0], [1.0, 0.0]])
    step_env = jax.jit(env.step_env)
    for a0, a1 in itertools.product(range(3), range(3)):
        nxt, reward, term, trunc, _ = step_env(jax.random.PRNGKey(1), state,
                                               jnp.array([a0, a1]))
        np.testing.assert_allclose(reward, [game.payoff[a0, a1], -game.payoff[a0, a1]])
        assert bool(term) and not bool(trunc)  # a real terminal: no bootstrap
        assert int(nxt.t) == 1
        np.testing.assert_array_equal(env.observe(nxt), [[1.0, 1.0], [1.0, 1.0]])
    # step() restarts from the supplied state after every move
    res = jax.jit(env.step)(jax.random.PRNGKey(2), state, jnp.array([0, 1]), state)
    assert bool(res.terminated) and int(res.state.t) == 0
    np.testing.assert_array_equal(res.obs, obs0)
    np.testing.assert_array_equal(res.final_global, [1.0, 1.0])


def test_matrix_env_exploitability_and_shapes():
    env = MatrixGameEnv(BIASED_RPS)
    u = np.full(3, 1 / 3)
    assert exact_exploitability_matrix(env, u, u) == pytest.approx(1 / 3)
    assert exact_exploitability_matrix(BIASED_RPS, u[None], u[None]) == pytest.approx(1 / 3)
    assert exact_exploitability_matrix(env, *BIASED_RPS.nash) == pytest.approx(0, abs=1e-12)


def test_matrix_env_rectangular():
    game = MatrixGame("rect", np.array([[1.0, -1.0, 5.0], [-1.0, 1.0, 5.0]]))
    with pytest.raises(ValueError, match="pad_rectangular"):
        MatrixGameEnv(game)
    env = MatrixGameEnv(game, pad_rectangular=True)
    assert env.num_actions == 3 and env.game.payoff.shape == (3, 3)
    x, y, v = solve_zero_sum(env.game.payoff)
    np.testing.assert_allclose(x, [0.5, 0.5, 0.0], atol=1e-9)  # the pad row gets no weight
    np.testing.assert_allclose(y, [0.5, 0.5, 0.0], atol=1e-9)
    assert v == pytest.approx(0.0, abs=1e-12)
    assert exact_exploitability_matrix(env, x, y) == pytest.approx(0.0, abs=1e-9)
    cols = MatrixGameEnv(MatrixGame("c", np.array([[1.0], [0.0]])), pad_rectangular=True)
    assert cols.num_actions == 2 and solve_zero_sum(cols.game.payoff)[2] == pytest.approx(1)


def test_register_games():
    reg = {}
    register_games(lambda name, factory: reg.__setitem__(name, factory))
    assert sorted(reg) == ["biased-rps", "grid-pursuit", "memory-cue", "rps"]
    assert reg["rps"]().name == "rps" and reg["biased-rps"]().game is BIASED_RPS
    env = reg["grid-pursuit"](horizon=6)
    assert env.name == "grid-pursuit" and env.horizon == 6 and env.team_sizes == (2, 1)
    assert reg["memory-cue"](delay=6).horizon == 7


# ---- grid pursuit env ---------------------------------------------------------------------
def test_grid_pursuit_layout():
    env = GridPursuit(horizon=6)
    assert env.team_sizes == (2, 1) and env.num_actions == 5
    assert env.obs_dim == 3 * 9 + 7 == env.global_dim and env.state_vector_dim == 6
    state = GridState(pos=jnp.array([[0, 0], [1, 2], [2, 1]], jnp.float32),
                      t=jnp.asarray(2, jnp.int32))
    env.check_state(state)
    obs = np.asarray(env.observe(state))
    cells = obs[:, :27].reshape(3, 3, 9).argmax(-1)
    # self first, then teammates, then opponents: cells 0, 5, 7
    np.testing.assert_array_equal(cells, [[0, 5, 7], [5, 0, 7], [7, 0, 5]])
    np.testing.assert_array_equal(obs[:, 27:].argmax(-1), [4, 4, 4])  # 6 - 2 steps left
    g = np.asarray(env.global_state(state))
    np.testing.assert_array_equal(g[:27].reshape(3, 9).argmax(-1), [0, 5, 7])
    # moves: predator 0 up into the wall stays; predator 1 left; prey right into the wall
    nxt, reward, term, trunc, info = env.step_env(jax.random.PRNGKey(0), state,
                                                  jnp.array([1, 3, 4]))
    np.testing.assert_array_equal(nxt.pos, [[0, 0], [1, 1], [2, 2]])
    np.testing.assert_array_equal(reward, [0.0, 0.0])
    # predator 1 steps down onto the prey's cell: caught, and the episode goes on
    state2 = state.replace(pos=jnp.array([[0, 0], [1, 1], [2, 1]], jnp.float32))
    nxt, reward, term, trunc, info = env.step_env(jax.random.PRNGKey(0), state2,
                                                  jnp.array([0, 2, 0]))
    np.testing.assert_array_equal(reward, [1.0, -1.0])
    assert int(info["catches"]) == 1 and not bool(term) and not bool(trunc)
    # swapping cells is no catch
    state3 = state.replace(pos=jnp.array([[0, 0], [2, 0], [2, 1]], jnp.float32))
    _, reward, *_ = env.step_env(jax.random.PRNGKey(0), state3, jnp.array([0, 4, 3]))
    np.testing.assert_array_equal(reward, [0.0, 0.0])
    last = state.replace(t=jnp.asarray(5, jnp.int32))
    _, _, term, trunc, _ = env.step_env(jax.random.PRNGKey(0), last, jnp.array([0, 0, 0]))
    assert bool(trunc) and not bool(term)


def test_grid_pursuit_initial_states_distinct_and_uniform():
    env = GridPursuit(height=1, width=3, horizon=2)
    states = jax.jit(jax.vmap(env.sample_initial_state))(
        jax.random.split(jax.random.PRNGKey(0), 6000))
    pos = np.asarray(states.pos)
    assert np.all(pos[:, :, 0] == 0) and np.all(np.asarray(states.t) == 0)
    cols = pos[:, :, 1].astype(int)
    assert np.all(np.sort(cols, axis=1) == [0, 1, 2])  # all distinct
    _, counts = np.unique(cols, axis=0, return_counts=True)
    assert len(counts) == 6 and counts.min() > 850 and counts.max() < 1150  # ~1000 each
    rho = PursuitModel(env).initial_distribution
    assert np.count_nonzero(rho) == 6 and rho.max() == pytest.approx(1 / 6)


def test_grid_pursuit_invalid_states():
    from zacl.envs.base import InvalidStateError

    env = GridPursuit()
    good = env.sample_initial_state(jax.random.PRNGKey(0))
    pos = np.array(good.pos)
    for bad, match in ((0.5, "integral"), (3.0, "outside"), (-1.0, "outside")):
        p = pos.copy()
        p[2, 1] = bad
        with pytest.raises(InvalidStateError, match=match):
            env.check_state(good.replace(pos=p))
    with pytest.raises(InvalidStateError, match="t="):
        env.check_state(good.replace(t=np.int32(env.horizon)))
    with pytest.raises(ValueError, match="distinct"):
        GridPursuit(height=1, width=2)


@pytest.mark.parametrize("kwargs", [{}, {"height": 2, "width": 3, "num_prey": 2,
                                          "num_predators": 1, "catch_reward": 2.5}])
def test_env_matches_solver_transition_model(kwargs):
    env = GridPursuit(horizon=6, **kwargs)
    model = PursuitModel(env)
    rng = np.random.default_rng(0)
    n, batch = env.num_agents, 512
    rows = rng.integers(0, env.height, size=(batch, n))
    cols = rng.integers(0, env.width, size=(batch, n))
    actions = rng.integers(0, 5, size=(batch, n))
    t = rng.integers(0, env.horizon, size=batch)
    states = GridState(pos=jnp.asarray(np.stack([rows, cols], -1), jnp.float32),
                       t=jnp.asarray(t, jnp.int32))
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    nxt, reward, term, trunc, _ = jax.jit(jax.vmap(env.step_env))(keys, states,
                                                                   jnp.asarray(actions))
    s = model.state_index(rows * env.width + cols)
    k0 = env.team_sizes[0]
    j0 = actions[:, :k0] @ (5 ** np.arange(k0 - 1, -1, -1))
    j1 = actions[:, k0:] @ (5 ** np.arange(n - k0 - 1, -1, -1))
    npos = np.asarray(nxt.pos).astype(int)
    np.testing.assert_array_equal(model.next_state[s, j0, j1],
                                  model.state_index(npos[..., 0] * env.width + npos[..., 1]))
    np.testing.assert_allclose(model.reward[s, j0, j1], np.asarray(reward)[:, 0])
    np.testing.assert_array_equal(np.asarray(trunc), t + 1 == env.horizon)
    assert not np.asarray(term).any()
    assert model.reward.max() > 0  # catches do happen in the table


# ---- exact evaluation: hand-worked answers ------------------------------------------------
def test_one_by_two_duel_by_hand():
    """1x2 grid, one predator, one prey, H = 1: a matching-pennies step.

    The predator reaches the other cell with 1 action of 5 (the other 4 stay), so does the
    prey. Uniform pair: catch prob 4/5 * 1/5 + 1/5 * 4/5 = 8/25. Predator BR vs uniform
    prey: stay, catch if the prey moves (1/5), or move, catch if it stays (4/5): 4/5.
    Prey BR vs uniform predator: caught with prob 1/5 at best. NashConv = (4/5 - 8/25) +
    (-1/5 + 8/25) = 3/5, exploitability 3/10; game value 1/2.
    """
    m = _model(height=1, width=2, num_predators=1, num_prey=1, horizon=1)
    r = m.evaluate(m.uniform(0), m.uniform(1))
    assert r.value == pytest.approx(8 / 25)
    assert r.br0 == pytest.approx(4 / 5) and r.br1 == pytest.approx(-1 / 5)
    assert r.nash_conv == pytest.approx(3 / 5) and r.exploitability == pytest.approx(3 / 10)
    assert m.solve().value == pytest.approx(1 / 2)
    # every stage of the two-step game is the same matching pennies: value 1
    assert _model(height=1, width=2, num_predators=1, num_prey=1, horizon=2).solve().value \
        == pytest.approx(1.0)


def test_one_by_three_two_predators_by_hand():
    """1x3 grid, two predators, one prey, H = 1.

    Prey at an end: the predators cover both of its reachable cells (the nearer one steps
    onto the prey's cell, the other onto the middle): caught surely, value 1 (4 of the 6
    starts). Prey in the middle between the predators: the predators' joint actions cover
    the cell sets {0, 2}, {1, 2}, {0, 1} or {1}, the prey picks a cell in {0, 1, 2}; both
    mixing uniformly over the three 2-covers / three cells gives value 2/3. rho_0 value:
    (4 * 1 + 2 * 2/3) / 6 = 8/9.
    """
    m = _model(height=1, width=3, num_predators=2, num_prey=1, horizon=1)
    sol = m.solve()
    assert sol.value == pytest.approx(8 / 9)
    s_mid = int(m.state_index(np.array([0, 2, 1])))
    s_end = int(m.state_index(np.array([0, 1, 2])))
    assert sol.values[0, s_mid] == pytest.approx(2 / 3)
    assert sol.values[0, s_end] == pytest.approx(1.0)
    # the prey's equilibrium strategy in the middle: each cell with probability 1/3
    move = m.moved_cell[1]
    cell_prob = np.bincount(move, weights=sol.joint1[0, s_mid], minlength=3)
    np.testing.assert_allclose(cell_prob, 1 / 3, atol=1e-9)


def test_game_value_matches_normal_form_on_a_tiny_game():
    """Backward induction vs the normal form of all deterministic policies (Kuhn: perfect
    recall, so mixtures of pure policies are as good as behavioural policies)."""
    m = _model(height=1, width=2, num_predators=1, num_prey=1, horizon=1)
    starts = np.nonzero(m.initial_distribution)[0]
    pure = list(itertools.product(range(5), repeat=len(starts)))  # an action per start
    payoff = np.zeros((len(pure), len(pure)))
    for i, p0 in enumerate(pure):
        for j, p1 in enumerate(pure):
            payoff[i, j] = np.mean([m.reward[s, p0[k], p1[k]] for k, s in enumerate(starts)])
    assert solve_zero_sum(payoff)[2] == pytest.approx(m.solve().value, abs=1e-9)


def _brute_force_best_response(team, other_probs):
    """Best deterministic policy of ``team`` on the 1x2, 1 vs 1, H = 2 game by enumerating
    all 5^6 policies (an action at each of the 2 start states and the 4 states at t = 1),
    with its own forward simulation (cells 0 and 1; only action 3 (left) and 4 (right)
    move)."""

    def move(cell, a):
        return np.clip(cell + np.where(a == 4, 1, 0) - np.where(a == 3, 1, 0), 0, 1)

    pols = np.array(list(itertools.product(range(5), repeat=6)))  # (15625, 6)
    total = np.zeros(len(pols))
    # policy columns: 0, 1 the starts (0, 1) and (1, 0); 2 + s the t = 1 state s
    for col, (c_pred, c_prey) in enumerate(((0, 1), (1, 0))):  # the starts, 1/2 each
        s0 = c_pred * 2 + c_prey
        for b0 in range(5):
            w0 = other_probs[0, s0, 0, b0]
            if team == 0:
                a_pred, a_prey = pols[:, col], b0
            else:
                a_pred, a_prey = b0, pols[:, col]
            p1, q1 = move(np.full(len(pols), c_pred), a_pred), move(np.full(len(pols), c_prey),
                                                                    a_prey)
            r = (p1 == q1).astype(float)
            s1 = p1 * 2 + q1
            cont = np.zeros(len(pols))
            for b1 in range(5):
                if team == 0:
                    a2, b2 = pols[np.arange(len(pols)), 2 + s1], b1
                else:
                    a2, b2 = b1, pols[np.arange(len(pols)), 2 + s1]
                w1 = other_probs[1, s1, 0, b1]
                cont += w1 * (move(p1, a2) == move(q1, b2))
            total += 0.5 * w0 * (r + cont)
    return total.max() if team == 0 else -total.min()


def test_best_responses_match_brute_force_enumeration():
    m = _model(height=1, width=2, num_predators=1, num_prey=1, horizon=2)
    rng = np.random.default_rng(3)
    p0, p1 = _random_tables(m, 0, rng, 2.0), _random_tables(m, 1, rng, 2.0)
    r = m.evaluate(p0, p1)
    assert r.br0 == pytest.approx(_brute_force_best_response(0, p1), abs=1e-12)
    assert r.br1 == pytest.approx(_brute_force_best_response(1, p0), abs=1e-12)


# ---- exact evaluation: the default 3x3 game -----------------------------------------------
def test_uniform_pair_is_exploitable_and_bounds_hold():
    m = _model(horizon=6)
    r = m.evaluate(m.uniform(0), m.uniform(1))
    assert r.exploitability > 0.5
    assert r.br0 >= r.value and -r.br1 <= r.value
    assert r.nash_conv == pytest.approx(r.br0 + r.br1)
    rng = np.random.default_rng(0)
    v_star = _solution(horizon=6).value
    for sharp in (0.5, 3.0):
        p0, p1 = _random_tables(m, 0, rng, sharp), _random_tables(m, 1, rng, sharp)
        r = m.evaluate(p0, p1)
        assert r.br0 >= r.value - 1e-12 and -r.br1 <= r.value + 1e-12
        # any policy's best response brackets the game value
        assert r.br0 >= v_star - 1e-9 and -r.br1 <= v_star + 1e-9
        assert r.exploitability > 0


def test_solved_equilibrium_is_unexploitable():
    m = _model(horizon=6)
    sol = _solution(horizon=6)
    # the equilibrium value of every state equals the stage-game value with continuation
    assert 0 < sol.value < 6
    np.testing.assert_array_equal(sol.values[-1], 0)
    # joint tables: the correlated predator team and the prey
    r = m.evaluate(sol.joint0, sol.joint1)
    assert r.value == pytest.approx(sol.value, abs=1e-9)
    assert r.exploitability == pytest.approx(0.0, abs=1e-7)
    # the prey's Nash policy (one agent: joint == per-agent) as a per-agent table: the
    # predators' best response to it is exactly the game value
    prey = sol.joint1[:, :, None, :]
    r = m.evaluate(m.uniform(0), prey)
    assert r.br0 == pytest.approx(sol.value, abs=1e-7)
    # the predators' joint Nash concedes no more than the value to a best-responding prey
    r = m.evaluate(sol.joint0, m.uniform(1))
    assert -r.br1 == pytest.approx(sol.value, abs=1e-7)
    # the LP's joint predator strategy need not factor into independent per-agent
    # policies; independent agents playing its marginals are exploitable by no less
    marg, exact = factor_joint(sol.joint0, 2)
    r = m.evaluate(marg, prey)
    assert r.exploitability >= -1e-9
    if exact:
        assert r.exploitability == pytest.approx(0.0, abs=1e-7)


def test_factor_joint():
    rng = np.random.default_rng(0)
    a, b = rng.dirichlet(np.ones(5), size=4), rng.dirichlet(np.ones(5), size=4)
    joint = (a[:, :, None] * b[:, None, :]).reshape(4, 25)
    marg, exact = factor_joint(joint, 2)
    assert exact
    np.testing.assert_allclose(marg[:, 0], a)
    np.testing.assert_allclose(marg[:, 1], b)
    corr = np.zeros(25)
    corr[[0, 6]] = 0.5  # (0, 0) or (1, 1): perfectly correlated
    marg, exact = factor_joint(corr, 2)
    assert not exact
    np.testing.assert_allclose(marg, [[0.5, 0.5, 0, 0, 0]] * 2)


def test_policy_tables_score_actor_functions():
    env = GridPursuit(horizon=6)
    m = _model(horizon=6)
    rng = np.random.default_rng(1)
    w0 = rng.normal(size=(env.obs_dim, 5)).astype(np.float32)
    w1 = rng.normal(size=(env.obs_dim, 5)).astype(np.float32)

    def actor0(obs):  # (batch, 2, obs_dim) -> (batch, 2, 5), a JAX function
        return jnp.asarray(obs) @ w0

    def actor1(obs):  # a numpy function
        return np.asarray(obs) @ w1

    p0, p1 = policy_tables(env, actor0, actor1, model=m)
    assert p0.shape == (6, 729, 2, 5) and p1.shape == (6, 729, 1, 5)
    for t, s in ((0, 5), (3, 400), (5, 728)):
        cells = m.cells[s]
        state = GridState(pos=jnp.asarray(np.stack([cells // 3, cells % 3], -1), jnp.float32),
                          t=jnp.asarray(t, jnp.int32))
        obs = np.asarray(env.observe(state))
        want = jax.nn.softmax(obs @ w0, axis=-1)
        np.testing.assert_allclose(p0[t, s], want[:2], atol=1e-6)
        np.testing.assert_allclose(p1[t, s], jax.nn.softmax(obs @ w1, axis=-1)[2:], atol=1e-6)
    # constant logits are the uniform policies
    zeros = lambda obs: np.zeros(obs.shape[:-1] + (5,))  # noqa: E731
    u0, u1 = policy_tables(env, zeros, zeros, model=m)
    np.testing.assert_allclose(u0, m.uniform(0))
    r = exact_exploitability(env, p0, p1)
    assert r.exploitability > 0
    with pytest.raises(ValueError, match="logits"):
        policy_tables(env, lambda o: np.zeros(o.shape[:-1] + (4,)), zeros, model=m)


def test_exact_evaluation_is_fast():
    env = GridPursuit(horizon=6)
    start = time.perf_counter()
    model = PursuitModel(env)
    r = model.evaluate(model.uniform(0), model.uniform(1))
    elapsed = time.perf_counter() - start
    assert np.isfinite(r.exploitability)
    assert elapsed < 1.0, f"exact evaluation of 3x3, H=6 took {elapsed:.2f}s"
    assert solve_game(GridPursuit(height=1, width=3, horizon=2)).num_lps >= 1


def test_policy_shapes_are_checked():
    m = _model(horizon=6)
    with pytest.raises(ValueError, match="per-agent"):
        m.evaluate(np.full((6, 729, 2, 4), 0.25), m.uniform(1))
    with pytest.raises(ValueError, match="probability"):
        m.evaluate(np.full((6, 729, 2, 5), 0.3), m.uniform(1))
    with pytest.raises(ValueError, match="joint table"):
        m.evaluate(np.full((6, 729, 24), 1 / 24), m.uniform(1))


def test_matrix_exploitability_reuses_matrix_module():
    x = np.array([0.2, 0.5, 0.3])
    y = np.array([0.6, 0.1, 0.3])
    assert exact_exploitability_matrix(RPS, x, y) == exploitability(RPS, x, y)


# ---- best responses to episode-level mixtures ------------------------------------------------
def _history_best_response(m, tables, weights, team):
    """Exact best response to an episode-level mixture by enumerating every history of
    states (the responder sees cells, not the other team's actions): its value at
    (t, s, unnormalised member weights u) is
    max_a sum_{s'} [ |u_{s'}| r(s, a, s') + V(t + 1, s', u_{s'}) ] with
    u_{s'} = sum over the actions b leading to s' of u * pi(b|s)."""
    pis = np.stack([m.joint(tb, team) for tb in tables])  # (M, h, S, B)
    nxt, rew = (m.next_state, m.reward) if team == 1 else (
        m.next_state.transpose(0, 2, 1), -m.reward.transpose(0, 2, 1))

    def value(t, s, u):
        if t == m.horizon:
            return 0.0
        best = -np.inf
        for a in range(nxt.shape[1]):
            groups: dict = {}
            for b in range(nxt.shape[2]):
                sp = int(nxt[s, a, b])
                u_b = u * pis[:, t, s, b]
                if sp in groups:
                    assert groups[sp][1] == rew[s, a, b]  # the reward is the outcome's
                    groups[sp][0] += u_b
                else:
                    groups[sp] = [u_b, rew[s, a, b]]
            tot = 0.0
            for sp, (ub, r) in groups.items():
                if ub.sum() > 0:
                    tot += ub.sum() * r + value(t + 1, sp, ub)
            best = max(best, tot)
        return best

    w = np.asarray(weights, np.float64)
    rho = m.initial_distribution
    return sum(rho[s] * value(0, s, w) for s in np.nonzero(rho)[0])


@pytest.mark.parametrize("team, kwargs", [
    (0, dict(height=1, width=3, num_predators=1, num_prey=1, horizon=3)),
    (1, dict(height=1, width=3, num_predators=1, num_prey=1, horizon=3)),
    (0, dict(height=2, width=2, num_predators=2, num_prey=1, horizon=2)),
    (1, dict(height=2, width=2, num_predators=2, num_prey=1, horizon=2)),
])
def test_mixture_best_response_brackets_history_enumeration(team, kwargs):
    m = _model(**kwargs)
    rng = np.random.default_rng(7 + team)
    tables = [_random_tables(m, team, rng, 3.0) for _ in range(3)]
    w = np.array([0.5, 0.3, 0.2])
    exact = _history_best_response(m, tables, w, team)
    r = m.mixture_best_response(tables, w, team, resolution=40)
    assert r.lower <= exact + 1e-9 and exact <= r.upper + 1e-9, (r, exact)
    assert r.gap < 0.01 * abs(exact) + 1e-6, (r, exact)
    coarse = m.mixture_best_response(tables, w, team, resolution=4)
    assert coarse.lower <= exact + 1e-9 and exact <= coarse.upper + 1e-9
    # a history-dependent response beats the best response to the average policy ...
    avg = sum(wi * m.joint(tb, team) for wi, tb in zip(w, tables, strict=True))
    other = m.uniform(1 - team)
    per_state = (m.evaluate(other, avg).br0 if team == 1 else m.evaluate(avg, other).br1)
    assert exact >= per_state - 1e-9
    # ... and is beaten by the clairvoyant one that knows the member
    bound = sum(wi * (m.evaluate(other, tb).br0 if team == 1 else m.evaluate(tb, other).br1)
                for wi, tb in zip(w, tables, strict=True))
    assert exact <= bound + 1e-9


def test_mixture_responder_cannot_tell_apart_moves_with_one_outcome():
    """1x3, horizon 2: prey member A stays then moves left, member B moves up (into the
    wall: the same outcome as staying) then right. Seeing only cells, the predator cannot
    tell them apart after the first step; seeing actions it would (value 1 + 2/3 from
    rho_0, against 1 + 1/6)."""
    m = _model(height=1, width=3, num_predators=1, num_prey=1, horizon=2)
    a, b = np.zeros((2, m.num_states, 1, 5)), np.zeros((2, m.num_states, 1, 5))
    a[0, :, 0, 0], a[1, :, 0, 3] = 1, 1  # stay, then left
    b[0, :, 0, 1], b[1, :, 0, 4] = 1, 1  # up (a wall), then right
    exact = _history_best_response(m, [a, b], [0.5, 0.5], team=1)
    assert exact == pytest.approx(1 + 1 / 6)
    r = m.mixture_best_response([a, b], [0.5, 0.5], team=1, resolution=20)
    assert r.lower <= exact + 1e-9 <= r.upper + 2e-9
    assert r.upper < 1 + 2 / 3 - 0.1, r  # not the value of a responder that sees actions


def test_mixture_best_response_reduces_to_the_ordinary_one():
    m = _model(horizon=4)
    rng = np.random.default_rng(1)
    a, b = _random_tables(m, 1, rng, 2.0), _random_tables(m, 1, rng, 2.0)
    br = m.evaluate(m.uniform(0), a).br0
    one = m.mixture_best_response([a, b], [1.0, 0.0], team=1)
    same = m.mixture_best_response([a, a], [0.4, 0.6], team=1, resolution=5)
    assert one.members == 1 and one.lower == pytest.approx(br) and one.upper == pytest.approx(br)
    assert same.lower == pytest.approx(br) and same.upper == pytest.approx(br)
    with pytest.raises(ValueError, match="weights"):
        m.mixture_best_response([a, b], [1.0], team=1)


def test_simplex_grid_interpolation():
    from zacl.evaluation.exact import SimplexGrid

    rng = np.random.default_rng(0)
    for dims, res in ((2, 5), (3, 7), (4, 3)):
        g = SimplexGrid(dims, res)
        assert len(g) == len({tuple(c) for c in g.counts}) and np.all(g.counts.sum(1) == res)
        x = np.concatenate([rng.dirichlet(np.ones(dims), 500), g.points])
        idx, lam = g.interpolate(x)
        assert np.all(lam >= -1e-12) and np.allclose(lam.sum(-1), 1)
        assert np.allclose((lam[..., None] * g.points[idx]).sum(-2), x)
        # only vertices of x's own cell: within 2 / res in every coordinate
        near = np.abs(g.points[idx] - x[:, None]).max(-1)
        assert np.all(np.where(lam > 1e-12, near, 0) <= 2 / res + 1e-9)
