"""Exact evaluation of :class:`~zacl.envs.games.pursuit.GridPursuit` by backward induction.

Every state ``(positions, t)`` is enumerated: a position state is the tuple of the agents'
cells (``cell = row * width + col``, agents in index order) with index
``s = sum_i cell_i * C^(n-1-i)`` (``C`` cells, ``n`` agents), so there are ``S = C^n``
position states at each of the ``horizon`` decision times. The transition model (moves,
walls, catches) is written here in numpy, independently of the JAX env; a test checks the
two agree.

Policies. A team's policy is a probability table over its agents' actions for every
decision time and state:

- per-agent table, shape ``(horizon, S, k, 5)`` (``k`` agents of the team): decentralised
  agents that all see the full state; the team's joint action distribution is the product
  of its agents' distributions (what a MAPPO actor is);
- joint table, shape ``(horizon, S, 5^k)``: any correlated joint distribution, joint
  action index ``sum_i a_i * 5^(k-1-i)`` (agent 0 most significant). A one-agent team's
  two forms coincide up to the agent axis.

Functions accept either form (told apart by ``ndim``). :func:`policy_tables` builds
per-agent tables from actor logits functions, so a trained actor is scored exactly.

Conventions. Team 0's payoff is the predators' return (sum of rewards over the episode),
team 1's is its negative. A best response may be taken deterministic per (time, state)
and joint over the team's agents, since every agent sees the full state: the best-response
value maximises over the ``5^k`` joint actions at each state. For a policy pair with
team-0 value ``v``: ``nash_conv = (br0 - v) + (br1 - (-v))`` where ``br0`` is team 0's
best-response return against team 1's policy and ``br1`` team 1's best-response return (its
own payoff) against team 0's; ``exploitability = nash_conv / 2`` (OpenSpiel's convention).
All values are expectations over the initial distribution ``rho_0`` (uniform over
distinct cells, as the env samples it) unless ``init`` is given.

The game value solves, at every (time, state), the stage matrix game between team 0's
joint actions and team 1's joint actions with payoff ``reward + V_{t+1}(next state)``,
with :func:`zacl.zerosum.solve_zero_sum` (a pure saddle point is detected without an LP;
identical stage matrices are solved once).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import jax
import jax.numpy as jnp
import numpy as np

from zacl.envs.games.pursuit import MOVES, GridPursuit, GridState

NUM_ACTIONS = 5


@dataclass(frozen=True)
class ExactResult:
    """Exact scores of a policy pair (team-0 units for ``value``; see module docstring)."""

    value: float  # team 0's expected return of the pair (team 1's is -value)
    br0: float  # team 0's best-response return against team 1's policy (>= value)
    br1: float  # team 1's best-response return (its own payoff) against team 0's (>= -value)

    @property
    def nash_conv(self) -> float:
        return (self.br0 - self.value) + (self.br1 + self.value)

    @property
    def exploitability(self) -> float:
        return self.nash_conv / 2


@dataclass(frozen=True)
class GameSolution:
    """The exact solution of the game: value and one Nash equilibrium (joint tables)."""

    value: float  # team 0's equilibrium return from the initial distribution
    values: np.ndarray  # (horizon + 1, S) equilibrium value of every (time, state)
    joint0: np.ndarray  # (horizon, S, 5^k0) team 0's equilibrium joint strategy
    joint1: np.ndarray  # (horizon, S, 5^k1) team 1's equilibrium joint strategy
    num_lps: int  # stage games that needed an LP (after saddle detection and de-duplication)


class PursuitModel:
    """Tabular model of a :class:`GridPursuit` game: transitions, rewards, rho_0."""

    def __init__(self, env: GridPursuit):
        self.env = env
        self.height, self.width = env.height, env.width
        self.horizon = env.horizon
        self.team_sizes = tuple(env.team_sizes)
        self.num_agents = sum(self.team_sizes)
        self.num_cells = c = env.num_cells
        self.num_states = c**self.num_agents
        self.num_joint = tuple(NUM_ACTIONS**k for k in self.team_sizes)

    @cached_property
    def cells(self) -> np.ndarray:
        """(S, n) the agents' cells in every position state."""
        s = np.arange(self.num_states)
        n, c = self.num_agents, self.num_cells
        return np.stack([(s // c ** (n - 1 - i)) % c for i in range(n)], axis=-1)

    def state_index(self, cells: np.ndarray) -> np.ndarray:
        """Position-state index of cell tuples ``(..., n)``."""
        cells = np.asarray(cells, np.int64)
        n, c = self.num_agents, self.num_cells
        weights = c ** np.arange(n - 1, -1, -1, dtype=np.int64)
        return cells @ weights

    @cached_property
    def moved_cell(self) -> np.ndarray:
        """(C, 5) the cell an agent reaches from each cell with each action."""
        c = np.arange(self.num_cells)
        row, col = c // self.width, c % self.width
        r = np.clip(row[:, None] + MOVES[None, :, 0], 0, self.height - 1)
        q = np.clip(col[:, None] + MOVES[None, :, 1], 0, self.width - 1)
        return r * self.width + q

    def joint_actions(self, team: int) -> np.ndarray:
        """(5^k, k) the agents' actions of every joint action index of ``team``."""
        k = self.team_sizes[team]
        j = np.arange(NUM_ACTIONS**k)
        return np.stack([(j // NUM_ACTIONS ** (k - 1 - i)) % NUM_ACTIONS for i in range(k)],
                        axis=-1).reshape(-1, k)

    @cached_property
    def _tables(self):
        k0, k1 = self.team_sizes
        j0, j1 = self.joint_actions(0), self.joint_actions(1)
        cells = self.cells  # (S, n)
        a0 = np.broadcast_to(j0[:, None, :], (len(j0), len(j1), k0))
        a1 = np.broadcast_to(j1[None, :, :], (len(j0), len(j1), k1))
        acts = np.concatenate([a0, a1], axis=-1)  # (J0, J1, n)
        n = self.num_agents
        new = self.moved_cell[cells[:, None, None, :], acts[None]]  # (S, J0, J1, n)
        nxt = self.state_index(new)
        pred, prey = new[..., :k0], new[..., k0:]
        caught = np.any(pred[..., :, None] == prey[..., None, :], axis=-2)  # (S, J0, J1, k1)
        reward = self.env.catch_reward * caught.sum(-1).astype(np.float64)
        assert new.shape[-1] == n
        return nxt, reward

    @property
    def next_state(self) -> np.ndarray:
        """(S, 5^k0, 5^k1) the next position state of every state and joint action pair."""
        return self._tables[0]

    @property
    def reward(self) -> np.ndarray:
        """(S, 5^k0, 5^k1) team 0's reward of every transition."""
        return self._tables[1]

    @cached_property
    def initial_distribution(self) -> np.ndarray:
        """(S,) rho_0: uniform over the states whose agents are on distinct cells."""
        c = np.sort(self.cells, axis=-1)
        distinct = np.all(c[:, 1:] != c[:, :-1], axis=-1) if self.num_agents > 1 else (
            np.ones(self.num_states, bool))
        return distinct / distinct.sum()

    def states(self, t: int | np.ndarray = 0) -> GridState:
        """Every position state at time(s) ``t`` as a batched env state (leading axis S)."""
        cells = self.cells
        pos = np.stack([cells // self.width, cells % self.width], axis=-1).astype(np.float32)
        t = np.broadcast_to(np.asarray(t, np.int32), (self.num_states,))
        return GridState(pos=jnp.asarray(pos), t=jnp.asarray(t))

    # ---- policies -----------------------------------------------------------------------
    def joint(self, probs, team: int) -> np.ndarray:
        """A team's policy as a joint table ``(horizon, S, 5^k)``; see the module docstring."""
        p = np.asarray(probs, np.float64)
        h, s, k, j = self.horizon, self.num_states, self.team_sizes[team], self.num_joint[team]
        if p.ndim == 4:
            if p.shape != (h, s, k, NUM_ACTIONS):
                raise ValueError(f"team {team} per-agent table has shape {p.shape}, expected "
                                 f"{(h, s, k, NUM_ACTIONS)}")
            out = p[:, :, 0, :]
            for i in range(1, k):
                out = (out[..., :, None] * p[:, :, i, None, :]).reshape(h, s, -1)
            p = out
        elif p.ndim != 3 or p.shape != (h, s, j):
            raise ValueError(f"team {team} policy has shape {p.shape}; expected a per-agent "
                             f"table {(h, s, k, NUM_ACTIONS)} or a joint table {(h, s, j)}")
        if np.any(p < -1e-9) or np.any(np.abs(p.sum(-1) - 1) > 1e-6):
            raise ValueError(f"team {team} policy is not a probability table")
        return p

    def uniform(self, team: int) -> np.ndarray:
        """The uniformly random per-agent table of ``team``."""
        k = self.team_sizes[team]
        return np.full((self.horizon, self.num_states, k, NUM_ACTIONS), 1 / NUM_ACTIONS)

    def _rho(self, init) -> np.ndarray:
        if init is None:
            return self.initial_distribution
        rho = np.asarray(init, np.float64)
        if rho.shape == ():
            out = np.zeros(self.num_states)
            out[int(rho)] = 1.0
            return out
        if rho.shape != (self.num_states,) or abs(rho.sum() - 1) > 1e-9 or np.any(rho < 0):
            raise ValueError("init must be a state index or a distribution over the S states")
        return rho

    # ---- backward induction -------------------------------------------------------------
    def _q(self, v_next: np.ndarray) -> np.ndarray:
        return self.reward + v_next[self.next_state]  # (S, J0, J1)

    def values(self, probs0, probs1, best_response: int | None = None) -> np.ndarray:
        """(horizon + 1, S) team-0 values of every (time, state).

        With ``best_response=None`` both policies are followed; with ``0`` (``1``) that team
        plays a best response to the other's policy (team 0 maximises, team 1 minimises
        team 0's return) and its own table is ignored.
        """
        q0 = None if best_response == 0 else self.joint(probs0, 0)
        q1 = None if best_response == 1 else self.joint(probs1, 1)
        v = np.zeros((self.horizon + 1, self.num_states))
        for t in range(self.horizon - 1, -1, -1):
            q = self._q(v[t + 1])
            if best_response == 0:
                v[t] = np.einsum("sab,sb->sa", q, q1[t]).max(-1)
            elif best_response == 1:
                v[t] = np.einsum("sab,sa->sb", q, q0[t]).min(-1)
            else:
                v[t] = np.einsum("sab,sa,sb->s", q, q0[t], q1[t])
        return v

    def evaluate(self, probs0, probs1, init=None) -> ExactResult:
        """Exact value, best responses, NashConv and exploitability of a policy pair."""
        rho = self._rho(init)
        value = float(rho @ self.values(probs0, probs1)[0])
        br0 = float(rho @ self.values(probs0, probs1, best_response=0)[0])
        br1 = -float(rho @ self.values(probs0, probs1, best_response=1)[0])
        return ExactResult(value=value, br0=br0, br1=br1)

    def mixture_best_response(self, tables, weights, team: int, resolution: int | None = None,
                              init=None, chunk: int = 32) -> MixtureResponse:
        """Best response of the other team to an *episode-level* mixture of ``team``'s
        policies: member ``p`` (policy table ``tables[p]``) is drawn with probability
        ``weights[p]`` once per episode and played throughout.

        The responder sees the state (every agent's cell), not the frozen team's actions:
        moves into a wall leave an agent where it is, so actions with the same outcome are
        told apart by nobody and are merged into one observation (the frozen team's next
        cells). It may condition on the history: it faces a POMDP whose hidden state is the
        member, and its belief over members is the sufficient statistic. The value
        ``V_t(s, b)`` is convex in the belief ``b``; backward induction on a regular belief
        grid (resolution ``N``) gives two bounds:

        - ``upper``: the next-step value at an off-grid belief is replaced by its barycentric
          interpolation between grid points, which by convexity is an upper bound, so the
          recursion bounds every response from above;
        - ``lower``: at every grid point the member-conditional values (alpha vectors) of the
          chosen plan are carried, choosing at each off-grid belief the best plan among
          the cell's vertices; these are the exact values of an actual response policy.

        Both are in the responding team's own payoff (for ``team=1`` the predators' return,
        for ``team=0`` the prey's, i.e. minus the predators'). One member gives the ordinary
        best response (``lower == upper``). Members with zero weight are dropped. The
        default resolution is the largest with at most 120 grid points.
        """
        w = np.asarray(weights, np.float64)
        if w.ndim != 1 or len(w) != len(tables) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError("weights must be one non-negative weight per table")
        keep = np.nonzero(w > 0)[0]
        w = w[keep] / w[keep].sum()
        pis = np.stack([self.joint(tables[i], team) for i in keep])  # (M, h, S, B)
        pis = self._merge_same_outcome(pis, team)
        m = len(keep)
        if resolution is None:
            resolution = 1
            while m > 1 and math.comb(resolution + 1 + m - 1, m - 1) <= 120:
                resolution += 1
        grid = SimplexGrid(m, resolution)
        if team == 1:
            nxt, rew = self.next_state, self.reward  # (S, A, B): responder = team 0
        else:
            nxt = self.next_state.transpose(0, 2, 1)
            rew = -self.reward.transpose(0, 2, 1)
        s_n = self.num_states
        up = np.zeros((s_n, len(grid)))  # U_{t+1}(s, grid point)
        alpha = np.zeros((s_n, len(grid), m))  # member values of the lower-bound plans
        for t in range(self.horizon - 1, -1, -1):
            q = grid.points if t > 0 else w[None]
            up, alpha = self._mixture_step(pis[:, t], q, nxt, rew, up, alpha, grid, chunk)
        rho = self._rho(init)
        return MixtureResponse(lower=float(rho @ (alpha[:, 0] @ w)), upper=float(rho @ up[:, 0]),
                               members=m, resolution=resolution)

    def mixture_exploitability(self, tables0, weights0, tables1, weights1,
                               resolution: int | None = None) -> tuple[float, float]:
        """Bounds ``(lower, upper)`` on the exploitability of a pair of episode-level
        mixtures (each team draws one member per episode): ``(br0 + br1) / 2`` with both
        best responses bounded by :meth:`mixture_best_response` (the pair's own value
        cancels)."""
        r0 = self.mixture_best_response(tables1, weights1, team=1, resolution=resolution)
        r1 = self.mixture_best_response(tables0, weights0, team=0, resolution=resolution)
        return (r0.lower + r1.lower) / 2, (r0.upper + r1.upper) / 2

    def _merge_same_outcome(self, pis: np.ndarray, team: int) -> np.ndarray:
        """Move the probability of every joint action of ``team`` onto the lowest-indexed
        joint action with the same outcome (the team's next cells, which with the other
        team's cells fix the next state and the reward), so the observation is the outcome."""
        cells = self.cells[:, self.env.team_slices[team]]  # (S, k)
        acts = self.joint_actions(team)  # (B, k)
        new = self.moved_cell[cells[:, None, :], acts[None]]  # (S, B, k)
        key = new @ (self.num_cells ** np.arange(new.shape[-1] - 1, -1, -1))  # (S, B)
        same = key[:, :, None] == key[:, None, :]  # (S, B, B')
        rep = np.argmax(same, axis=-1)  # first joint action with the same outcome
        onto = np.zeros(same.shape)
        np.put_along_axis(onto, rep[..., None], 1.0, axis=-1)  # (S, B, B'=rep)
        return np.einsum("mhsb,sbc->mhsc", pis, onto)

    @staticmethod
    def _mixture_step(pi, q, nxt, rew, up_next, alpha_next, grid, chunk):
        """One backward step at the query beliefs ``q (Q, M)`` for every state."""
        s_n, m = nxt.shape[0], q.shape[1]
        up = np.zeros((s_n, len(q)))
        alpha = np.zeros((s_n, len(q), m))
        for lo in range(0, s_n, chunk):
            sl = slice(lo, min(lo + chunk, s_n))
            pi_s = pi[:, sl]  # (M, s, B)
            joint = q[:, None, None, :] * np.moveaxis(pi_s, 0, -1)[None]  # (Q, s, B, M)
            prob = joint.sum(-1)  # (Q, s, B) P(b | belief, s)
            post = np.where(prob[..., None] > 0, joint / np.maximum(prob, 1e-300)[..., None],
                            q[:, None, None, :])
            idx, lam = grid.interpolate(post)  # (Q, s, B, M[k])
            sp = nxt[sl]  # (s, A, B)
            vi = idx[:, :, None, :, :]  # (Q, s, 1, B, K)
            spi = sp[None, :, :, :, None]  # (1, s, A, B, 1)
            u = (up_next[spi, vi] * lam[:, :, None]).sum(-1)  # (Q, s, A, B)
            r = rew[sl]  # (s, A, B)
            qv = np.einsum("qsb,sab->qsa", prob, r) + np.einsum("qsb,qsab->qsa", prob, u)
            up[sl] = qv.max(-1).T
            # lower bound: per (b), the vertex plan best for the posterior
            cand = alpha_next[spi, vi]  # (Q, s, A, B, K, M)
            score = np.einsum("qsbm,qsabkm->qsabk", joint, cand)
            best = np.take_along_axis(cand, score.argmax(-1)[..., None, None], -2)[..., 0, :]
            # alpha_a[m] = sum_b pi_m(b|s) (r(s,a,b) + best[m])
            alph = np.einsum("msb,sab->sam", pi_s, r)[None] + np.einsum("msb,qsabm->qsam",
                                                                        pi_s, best)
            a_star = np.einsum("qm,qsam->qsa", q, alph).argmax(-1)  # (Q, s)
            alpha[sl] = np.take_along_axis(alph, a_star[..., None, None], 2)[:, :, 0].transpose(
                1, 0, 2)
        return up, alpha

    def solve(self, init=None, tol: float = 1e-12) -> GameSolution:
        """Solve the game exactly (one Nash equilibrium, joint strategies per team)."""
        from zacl.zerosum.nash import solve_zero_sum_batch

        h, s = self.horizon, self.num_states
        j0, j1 = self.num_joint
        v = np.zeros((h + 1, s))
        x = np.zeros((h, s, j0))
        y = np.zeros((h, s, j1))
        num_lps = 0
        for t in range(h - 1, -1, -1):
            q = self._q(v[t + 1])
            lower = q.min(-1).max(-1)  # team 0's pure maximin
            upper = q.max(-2).min(-1)  # team 1's pure minimax
            saddle = upper - lower <= tol
            idx = np.nonzero(saddle)[0]
            x[t, idx, q[idx].min(-1).argmax(-1)] = 1.0
            y[t, idx, q[idx].max(-2).argmin(-1)] = 1.0
            v[t, idx] = lower[idx]
            rest = np.nonzero(~saddle)[0]
            if rest.size:
                keys = np.round(q[rest].reshape(rest.size, -1), 12)
                _, first, inverse = np.unique(keys, axis=0, return_index=True,
                                              return_inverse=True)
                xs, ys, vals = solve_zero_sum_batch(q[rest[first]])
                inverse = inverse.reshape(-1)
                x[t, rest], y[t, rest], v[t, rest] = xs[inverse], ys[inverse], vals[inverse]
                num_lps += len(first)
        value = float(self._rho(init) @ v[0])
        return GameSolution(value=value, values=v, joint0=x, joint1=y, num_lps=num_lps)


@dataclass(frozen=True)
class MixtureResponse:
    """Bounds on the best-response return against an episode-level mixture of policies.

    ``lower <= exact <= upper`` in the responding team's own payoff (see
    :meth:`PursuitModel.mixture_best_response`)."""

    lower: float  # the value of an actual (history-dependent) response policy
    upper: float  # an upper bound on every response's value
    members: int  # mixture members with positive weight
    resolution: int  # belief-grid resolution

    @property
    def gap(self) -> float:
        return self.upper - self.lower


class SimplexGrid:
    """The regular grid ``{n / N : n in Z^m, n >= 0, sum n = N}`` on the probability simplex,
    with Freudenthal-triangulation (Lovejoy's) barycentric interpolation."""

    def __init__(self, m: int, resolution: int):
        if m < 1 or resolution < 1:
            raise ValueError("a simplex grid needs m >= 1 and resolution >= 1")
        self.m, self.n = m, resolution
        counts = [c for c in itertools.product(range(resolution + 1), repeat=m - 1)
                  if sum(c) <= resolution]
        counts = np.array([list(c) + [resolution - sum(c)] for c in counts], np.int64)
        self.counts = counts.reshape(-1, m)
        self.points = self.counts / resolution  # (G, m)
        self._lookup = np.full((resolution + 1,) * (m - 1), -1, np.int64)
        if m > 1:
            self._lookup[tuple(self.counts[:, :-1].T)] = np.arange(len(self.counts))

    def __len__(self) -> int:
        return len(self.points)

    def interpolate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid-point indices ``(..., m)`` and barycentric weights ``(..., m)`` of the grid
        cell containing each distribution ``x (..., m)``; ``sum_k w_k points[i_k] == x``."""
        x = np.asarray(x, np.float64)
        n, m = self.n, self.m
        x = np.clip(x, 0.0, None)
        x = x / x.sum(-1, keepdims=True)
        z = n * np.flip(np.cumsum(np.flip(x, -1), -1), -1)  # z_i = N sum_{j >= i} x_j
        z = np.clip(z, 0.0, n)
        z[..., 0] = n
        v = np.floor(z)
        d = z - v
        d[..., 0] = 0.0
        order = np.argsort(-d, axis=-1, kind="stable")
        ds = np.take_along_axis(d, order, -1)  # decreasing
        lam = np.concatenate([1 - ds[..., :1], ds[..., :-1] - ds[..., 1:]], -1)  # (..., m)
        steps = np.zeros(x.shape + (m,))  # vertex k adds e_{order_1..order_k}
        onehot = np.eye(m)[order]  # (..., m[k], m)
        steps[..., 1:, :] = np.cumsum(onehot[..., :-1, :], axis=-2)
        verts = v[..., None, :] + steps  # (..., m[k], m) cumulative coordinates
        cnt = verts - np.concatenate([verts[..., 1:], np.zeros(verts.shape[:-1] + (1,))], -1)
        cnt = np.rint(cnt).astype(np.int64)
        ok = np.all(cnt >= 0, -1) & (cnt.sum(-1) == n)
        if np.any(~ok & (lam > 1e-9)):
            raise AssertionError("simplex interpolation produced an invalid vertex")
        cnt = np.where(ok[..., None], cnt, self.counts[0])
        lam = np.where(ok, lam, 0.0)
        idx = self._lookup[tuple(np.moveaxis(cnt[..., :-1], -1, 0))] if m > 1 else (
            np.zeros(cnt.shape[:-1], np.int64))
        return idx, lam


def factor_joint(joint: np.ndarray, k: int, atol: float = 1e-9):
    """Split a joint table ``(..., 5^k)`` into per-agent marginals ``(..., k, 5)``.

    Returns ``(marginals, exact)`` where ``exact`` says whether the joint distribution is
    the product of its marginals everywhere (within ``atol``), i.e. whether independent
    per-agent policies can play it.
    """
    joint = np.asarray(joint, np.float64)
    lead = joint.shape[:-1]
    p = joint.reshape(lead + (NUM_ACTIONS,) * k)
    axes = range(len(lead), len(lead) + k)
    marg = np.stack([p.sum(axis=tuple(a for a in axes if a != ax)) for ax in axes], axis=-2)
    prod = marg[..., 0, :]
    for i in range(1, k):
        prod = (prod[..., :, None] * marg[..., i, None, :]).reshape(lead + (-1,))
    return marg, bool(np.allclose(prod, joint, atol=atol))


def policy_tables(env: GridPursuit, logits_fn_team0: Callable, logits_fn_team1: Callable,
                  model: PursuitModel | None = None):
    """Per-agent probability tables of two actors on every (time, state) of ``env``.

    ``logits_fn_teamX`` maps that team's observations ``(batch, k, obs_dim)`` (its agents'
    rows of ``env.observe``, in agent order) to logits ``(batch, k, 5)``; numpy or JAX
    arrays. Returns ``(probs0, probs1)`` of shapes ``(horizon, S, k0, 5)`` and
    ``(horizon, S, k1, 5)`` (softmax of the logits, float64).
    """
    model = model or PursuitModel(env)
    h, s = env.horizon, model.num_states
    cells = model.cells
    pos = np.stack([cells // env.width, cells % env.width], axis=-1).astype(np.float32)
    pos = np.broadcast_to(pos[None], (h,) + pos.shape).reshape(h * s, -1, 2)
    t = np.repeat(np.arange(h, dtype=np.int32), s)
    obs = jax.jit(jax.vmap(env.observe))(GridState(pos=jnp.asarray(pos), t=jnp.asarray(t)))
    out = []
    for team, fn in enumerate((logits_fn_team0, logits_fn_team1)):
        sl = env.team_slices[team]
        logits = np.asarray(fn(obs[:, sl]), np.float64)
        k = env.team_sizes[team]
        if logits.shape != (h * s, k, NUM_ACTIONS):
            raise ValueError(f"team {team} logits have shape {logits.shape}, expected "
                             f"{(h * s, k, NUM_ACTIONS)}")
        logits = logits - logits.max(-1, keepdims=True)
        p = np.exp(logits)
        out.append((p / p.sum(-1, keepdims=True)).reshape(h, s, k, NUM_ACTIONS))
    return out[0], out[1]


def exact_exploitability(env: GridPursuit, probs0, probs1, init=None) -> ExactResult:
    """Exact value / best responses / exploitability of a policy pair on ``env``."""
    return PursuitModel(env).evaluate(probs0, probs1, init=init)


def solve_game(env: GridPursuit, init=None) -> GameSolution:
    """The exact game value and a Nash equilibrium of ``env``."""
    return PursuitModel(env).solve(init=init)
