"""One training iteration of paper Alg. 1, composed from three parts that do not know each
other:

- the **scheme** (:class:`zacl.zerosum.schemes.Scheme`): who plays whom in which
  environments, the opponent pools and R-NaD's reward transform;
- the **curriculum** (:mod:`zacl.curriculum.samplers`): where episodes start;
- the **learner** (:class:`zacl.learner.mappo.Learner`): rollouts with the starts and
  opponents it is handed, and the PPO update of actors and critic ensembles.

``Trainer(env, cfg).init(key)`` builds the whole :class:`TrainState` and
``iterate(state)`` is one pure iteration (:meth:`Trainer.iterate` reads top to bottom).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from zacl.config import ConfigError, TrainConfig
from zacl.curriculum.samplers import make_curriculum, variance_scores
from zacl.envs.base import TeamEnv
from zacl.learner.mappo import Layout, Learner, TrainState, make_actor
from zacl.zerosum.schemes import Scheme

__all__ = ["TrainState", "Trainer", "make_trainer"]


class Trainer:
    """Pure functions for one configuration; holds no mutable state.

    ``frozen = (team, capacity)`` builds an exploitability learner: ``team`` never learns
    and plays from a pool of ``capacity`` policies (filled in by the caller, see
    :mod:`zacl.evaluation.exploit`); the other team trains against it.
    """

    def __init__(self, env: TeamEnv, cfg: TrainConfig, frozen: tuple[int, int] | None = None):
        cfg = cfg.resolved()
        self.env, self.cfg, self.frozen = env, cfg, frozen
        T = cfg.rollout_len or env.horizon
        if T * cfg.num_envs < cfg.minibatches:
            raise ConfigError("--set minibatches", f"num_envs * rollout_len = "
                              f"{T * cfg.num_envs} must be >= minibatches = {cfg.minibatches}")
        # a best response's frozen team keeps the network it was trained with
        nets = [cfg.frozen_network if frozen is not None and i == frozen[0] else None
                for i in range(2)]
        actors = [make_actor(env, n, cfg, net or None)
                  for n, net in zip(env.team_sizes, nets, strict=True)]
        self.league = Scheme(env, cfg, actors, tuple(env.action_dims), frozen)
        lg = self.league
        self.learner = Learner(env, cfg, Layout(lg.lat, lg.opp, lg.ngroups, lg.learning),
                               actors)
        self.curriculum = make_curriculum(env, cfg)

    # ---- the parts' names, as the rest of zacl reads them ---------------------------------
    scheme = property(lambda self: self.league.name)  # "selfplay", "fsp", ... (a string)
    actors = property(lambda self: self.learner.actors)
    critic = property(lambda self: self.learner.critic)
    dims = property(lambda self: self.learner.dims)
    T = property(lambda self: self.learner.T)
    B = property(lambda self: self.learner.B)
    m = property(lambda self: self.learner.m)
    n_team = property(lambda self: self.learner.n_team)
    lat = property(lambda self: self.league.lat)
    opp = property(lambda self: self.league.opp)
    learning = property(lambda self: self.league.learning)
    pool_mode = property(lambda self: self.league.pool_mode)
    pool_cap = property(lambda self: self.league.pool_cap)

    @property
    def steps_per_iteration(self) -> int:
        return self.learner.T * self.learner.B

    # ---- initialisation -----------------------------------------------------------------
    def init(self, key) -> TrainState:
        env = self.env
        keys = jax.random.split(key, 6)
        nets = self.learner.init(keys[0], keys[1])
        env_state = jax.vmap(env.sample_initial_state)(jax.random.split(keys[2], self.B))
        return TrainState(
            **nets,
            env_state=env_state,
            obs=jax.vmap(env.observe)(env_state),
            ep_return=jnp.zeros((self.B, 2), jnp.float32),
            fresh=jnp.ones((self.B,), bool),
            buffer=self.curriculum.init(keys[5]),
            key=keys[4],
            iteration=jnp.zeros((), jnp.int32),
            extra_steps=jnp.zeros((), jnp.int32),
            hidden={"actors": self.learner.initial_hidden(),
                    "reward": self.league.reward_carry(self.B),
                    "opp": self.league.initial_opp_memory()},
            **self.league.init(nets["actor_params"]),
        )

    # ---- one iteration --------------------------------------------------------------------
    def iterate(self, ts: TrainState):
        key, k_roll, k_upd, k_cur, k_opp = jax.random.split(ts.key, 5)
        # 1. roll out: starts from the curriculum, opponents from the scheme
        opp_idx = self.league.sample_opponents(ts, k_opp)
        ts = self.league.opponent_memory(ts, opp_idx)  # a new opponent starts without memory
        (env_state, obs, ep_ret, fresh, hidden), traj, stats = self.rollout(ts, k_roll, opp_idx)
        ts = ts.replace(env_state=env_state, obs=obs, ep_return=ep_ret, fresh=fresh,
                        hidden=hidden, key=key)
        # 2. learn
        before = ts
        ts, metrics, errors = self.learner.update(ts, traj, k_upd, self.curriculum.errors)
        # 3. the curriculum learns where to start next, from what the new critics say
        critique = self.learner.critique(ts, errors, before)
        cstate, cmetrics = self.curriculum.update(ts.buffer, k_cur, ts.iteration, traj.state,
                                                  critique)
        ts = ts.replace(buffer=cstate)
        metrics.update(cmetrics)
        metrics.update(self.episode_metrics(stats))
        # 4. the scheme's bookkeeping: pools, win rates, R-NaD's schedule
        ts, smetrics = self.league.step(ts, opp_idx, stats)
        metrics.update(smetrics)
        return ts.replace(iteration=ts.iteration + 1), metrics

    def iterate_many(self, ts: TrainState, n: int):
        """``n`` iterations in one ``lax.scan``; metrics stacked on a leading axis."""
        return jax.lax.scan(lambda s, _: self.iterate(s), ts, None, n)

    def rollout(self, ts: TrainState, key, opp_idx=(None, None)):
        """The learner's rollout with this run's curriculum starts, the scheme's opponents
        ``opp_idx`` (pool slots per team) and reward transform."""
        return self.learner.rollout(ts, key, lambda k: self.curriculum.starts(ts.buffer, k),
                                    self.league.opponent_params(ts, opp_idx),
                                    self.league.reward_fn(ts))

    def episode_metrics(self, stats) -> dict:
        """Returns and episode counts of one rollout, and the env's own statistics."""
        metrics = {}
        for i, name in enumerate(self.env.team_names):
            # A team's return is that of its latest policy (all envs when it has none).
            blk = self.lat[i] if self.lat[i] is not None else slice(0, self.B)
            metrics[f"{name}/return_sum"] = jnp.sum(stats["ret_env"][blk, i])
            metrics[f"{name}/episodes"] = jnp.sum(stats["eps_env"][blk])
        metrics["episodes"] = jnp.sum(stats["eps_env"])
        metrics["from_buffer"] = stats["from_buffer"]
        metrics["starts"] = stats["starts"]
        metrics.update({f"env/{k}": v for k, v in stats["info"].items()})
        metrics.update(stats["ep_info"])  # sums over finished episodes
        return metrics

    # ---- pieces the tests and tools call directly -----------------------------------------
    def act(self, actor_params, key, obs, opp_params=(None, None)):
        return self.learner.act(actor_params, key, obs, opp_params)

    def sample_resets(self, key, buffer):
        """One candidate episode start per env from the curriculum (state ``buffer``)."""
        return self.curriculum.starts(buffer, key)

    def sample_opponents(self, ts: TrainState, key):
        return self.league.sample_opponents(ts, key)

    def win_rate(self, team: int, returns):
        return self.league.win_rate(team, returns)

    def variance_scores(self, ts: TrainState, glob):
        """ZACL's score of states with global inputs ``glob`` (..., global_dim)."""
        return variance_scores(self.cfg, self.learner.critique(ts), glob)

    def _team_values(self, critic_params, vnorm, glob):
        return self.learner._team_values(critic_params, vnorm, glob)


def make_trainer(env: TeamEnv, cfg: TrainConfig) -> Trainer:
    return Trainer(env, cfg)
