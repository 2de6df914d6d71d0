"""PSRO on the MAPPO learner: populations, a simulated payoff matrix, a Nash meta-solver.

Each team's population lives in its opponent pool (:mod:`zacl.zerosum.pool`): slot 0 holds
the initial (random) policy, slots ``1..N`` the ``N = psro_population`` policies PSRO
trains. The budget is split into ``N`` generations of equal length. In generation ``k`` each
team's latest policy is trained, on its half of the environments, as a best response to the
other team's meta-strategy (generation 1: to the initial policy); each best response starts
from a fresh actor (the critics carry over). At the end of a generation
(:func:`end_generation`, on the host between jitted calls):

1. both latest policies are stored in slot ``k`` of their pools;
2. the new payoff entries (slot ``k`` against slots ``1..k`` and back, ``2k - 1`` pairs) are
   estimated by simulating ``psro_eval_episodes`` episodes each from the default initial
   distribution; these steps count as samples (``TrainState.extra_steps``);
3. the zero-sum meta-game over slots ``1..k`` is solved exactly by linear programming
   (:func:`zacl.zerosum.nash.solve_zero_sum`) and the solution becomes the pools' sampling
   weights, i.e. the opponents of the next generation and the final output (a mixture).

Total samples = training steps + ``N^2 * psro_eval_episodes * horizon``; a budget that
leaves fewer than one iteration per generation is refused.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from zacl.config import ConfigError
from zacl.zerosum import pool as zpool
from zacl.zerosum.nash import solve_zero_sum


def eval_steps(cfg, env) -> int:
    """Samples spent on payoff estimation over a whole run."""
    return cfg.psro_population ** 2 * cfg.psro_eval_episodes * env.horizon


def plan(trainer, total_steps: int) -> tuple[int, list[int]]:
    """Training iterations and the iteration counts at which generations end."""
    cfg, n = trainer.cfg, trainer.cfg.psro_population
    left = total_steps - eval_steps(cfg, trainer.env)
    iters = left // trainer.steps_per_iteration
    if iters < n:
        need = eval_steps(cfg, trainer.env) + n * trainer.steps_per_iteration
        raise ConfigError("--steps", f"psro with psro_population = {n} needs at least {need:,} "
                          f"env steps ({n} training iterations of "
                          f"{trainer.steps_per_iteration:,} steps plus {n}^2 x "
                          f"{cfg.psro_eval_episodes} payoff episodes), got {total_steps:,}")
    return int(iters), [round(k * iters / n) for k in range(1, n + 1)]


def generation_of(boundaries: list[int], iteration: int) -> int:
    """1-based generation that ends exactly at ``iteration`` (0 if none does)."""
    return boundaries.index(iteration) + 1 if iteration in boundaries else 0


class PayoffEstimator:
    """Compiled once per run: payoffs of ``2N - 1`` slot pairs for every seed."""

    def __init__(self, trainer):
        from zacl.evaluation.play import make_matchup

        self.trainer = trainer
        self.n = trainer.cfg.psro_population
        self.e = trainer.cfg.psro_eval_episodes
        self.pairs = 2 * self.n - 1
        matchup = make_matchup(trainer, self.pairs * self.e)

        def one_seed(key, pools, rows, cols):
            p0 = zpool.gather(pools[0], jnp.repeat(rows, self.e))
            p1 = zpool.gather(pools[1], jnp.repeat(cols, self.e))
            ret = matchup(key, p0, p1)[:, 0]
            return ret.reshape(self.pairs, self.e).mean(axis=1)

        self.fn = jax.jit(jax.vmap(one_seed, in_axes=(0, 0, None, None)))

        def add_latest(ts):
            # Store both best responses, then restart the actors from scratch: a best
            # response that converged to a deterministic policy cannot move away from it
            # under a softmax policy gradient, so warm starting would freeze the population.
            pools = tuple(zpool.add(ts.pools[i], ts.actor_params[i]) for i in range(2))
            key, k_new = jax.random.split(ts.key)
            fresh = trainer.init(k_new)
            # a recurrent actor's memory belonged to the policy just stored: start from zero
            return ts.replace(pools=pools, key=key, actor_params=fresh.actor_params,
                              actor_opt=fresh.actor_opt, hidden=fresh.hidden)

        self.add = jax.jit(jax.vmap(add_latest))

    def pairs_for(self, k: int):
        """Row and column slots of generation ``k``'s new entries, padded to 2N - 1."""
        rows = [k] * k + list(range(1, k))
        cols = list(range(1, k + 1)) + [k] * (k - 1)
        pad = self.pairs - len(rows)
        return np.array(rows + [1] * pad, np.int32), np.array(cols + [1] * pad, np.int32), len(rows)


def end_generation(est: PayoffEstimator, ts, k: int, key):
    """Host step closing generation ``k`` (1-based) for every seed of the batched ``ts``."""
    ts = est.add(ts)  # slot k of each pool (pool.next runs 1, 2, ...)
    rows, cols, real = est.pairs_for(k)
    seeds = ts.iteration.shape[0]
    vals = np.asarray(est.fn(jax.random.split(key, seeds), ts.pools, rows, cols))
    payoff = np.array(ts.payoff)
    w0 = np.zeros(payoff.shape[:2])
    w1 = np.zeros(payoff.shape[:2])
    for s in range(seeds):
        payoff[s, rows[:real], cols[:real]] = vals[s, :real]
        x, y, _ = solve_zero_sum(payoff[s, 1:k + 1, 1:k + 1])
        w0[s, 1:k + 1], w1[s, 1:k + 1] = x, y
    pools = (ts.pools[0].replace(weights=jnp.asarray(w0, jnp.float32)),
             ts.pools[1].replace(weights=jnp.asarray(w1, jnp.float32)))
    extra = ts.extra_steps + real * est.e * est.trainer.env.horizon
    return ts.replace(pools=pools, payoff=jnp.asarray(payoff, jnp.float32), extra_steps=extra)
