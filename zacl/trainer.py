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

import dataclasses

import jax
import jax.numpy as jnp

from zacl.config import ENV_SPLIT_SCHEMES, SCHEMES, ConfigError, TrainConfig
from zacl.curriculum.samplers import make_curriculum, variance_scores
from zacl.envs.base import TeamEnv
from zacl.learner.mappo import Layout, Learner, TrainState, make_actor
from zacl.zerosum.schemes import Scheme

__all__ = ["ENV_AXIS", "TrainState", "Trainer", "make_trainer"]

#: the mesh axis over which ``shard = envs`` splits one seed's envs
ENV_AXIS = "envs"


class Trainer:
    """Pure functions for one configuration; holds no state but :meth:`memo`'s cache of
    functions built from them.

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
        # Data-parallel (shard = envs): the parts are built for one device's share of the
        # envs and run inside shard_map over the mesh axis ``axis`` (zacl.train.Run).
        self.shards = cfg.devices if cfg.shard == "envs" else 1
        self.axis = ENV_AXIS if self.shards > 1 else None
        part_cfg = cfg
        if self.axis is not None:
            if cfg.num_envs % self.shards:
                raise ConfigError("--set num_envs", f"{cfg.num_envs} envs cannot be split "
                                  f"evenly over {self.shards} devices (shard = envs)")
            if frozen is None and SCHEMES[cfg.algo] not in ENV_SPLIT_SCHEMES:
                raise ConfigError("--set shard", f"shard=envs splits the envs of self-play "
                                  f"schemes (mappo, zacl, selfplay, rnad) and best "
                                  f"responses; {cfg.algo} plays opponent pools in env blocks "
                                  "(use shard=seeds)")
            part_cfg = dataclasses.replace(cfg, num_envs=cfg.num_envs // self.shards)
        # a best response's frozen team keeps the network it was trained with
        nets = [cfg.frozen_network if frozen is not None and i == frozen[0] else None
                for i in range(2)]
        actors = [make_actor(env, n, cfg, net or None)
                  for n, net in zip(env.team_sizes, nets, strict=True)]
        self.league = Scheme(env, part_cfg, actors, tuple(env.action_dims), frozen)
        lg = self.league
        self.learner = Learner(env, part_cfg, Layout(lg.lat, lg.opp, lg.ngroups, lg.learning),
                               actors, axis=self.axis)
        self.curriculum = make_curriculum(env, part_cfg)

    # ---- the parts' names, as the rest of zacl reads them ---------------------------------
    scheme = property(lambda self: self.league.name)  # "selfplay", "fsp", ... (a string)
    actors = property(lambda self: self.learner.actors)
    critic = property(lambda self: self.learner.critic)
    dims = property(lambda self: self.learner.dims)
    T = property(lambda self: self.learner.T)
    B = property(lambda self: self.cfg.num_envs)  # all devices' envs
    m = property(lambda self: self.learner.m)
    n_team = property(lambda self: self.learner.n_team)
    lat = property(lambda self: self.league.lat)
    opp = property(lambda self: self.league.opp)
    learning = property(lambda self: self.league.learning)
    pool_mode = property(lambda self: self.league.pool_mode)
    pool_cap = property(lambda self: self.league.pool_cap)

    @property
    def steps_per_iteration(self) -> int:
        return self.learner.T * self.cfg.num_envs

    def memo(self, key, build):
        """``build()``, made once per ``key`` for this Trainer: the jitted functions built
        from its parts (the host loop's seed init and chunk, the evaluation games), so runs
        that share a Trainer (``zacl.train.Run`` does, per configuration) trace them once."""
        cache = self.__dict__.setdefault("_memo", {})
        if key not in cache:
            cache[key] = build()
        return cache[key]

    # ---- initialisation -----------------------------------------------------------------
    def init(self, key) -> TrainState:
        """The state before training. Data-parallel, this runs on every device (inside
        shard_map): the networks are the same on all, the envs are each device's own."""
        env, B = self.env, self.learner.B
        keys = jax.random.split(key, 6)
        nets = self.learner.init(keys[0], keys[1])
        k_env = self._per_device(keys[2])
        env_state = jax.vmap(env.sample_initial_state)(jax.random.split(k_env, B))
        return TrainState(
            **nets,
            env_state=env_state,
            obs=jax.vmap(env.observe)(env_state),
            ep_return=jnp.zeros((B, 2), jnp.float32),
            fresh=jnp.ones((B,), bool),
            buffer=self.curriculum.init(keys[5]),
            key=keys[4],
            iteration=jnp.zeros((), jnp.int32),
            extra_steps=jnp.zeros((), jnp.int32),
            hidden={"actors": self.learner.initial_hidden(),
                    "reward": self.league.reward_carry(B),
                    "opp": self.league.initial_opp_memory()},
            **self.league.init(nets["actor_params"]),
        )

    # ---- one iteration --------------------------------------------------------------------
    def iterate(self, ts: TrainState):
        key, k_roll, k_upd, k_cur, k_opp = jax.random.split(ts.key, 5)
        # 1. roll out: starts from the curriculum, opponents from the scheme
        opp_idx = self.league.sample_opponents(ts, k_opp)
        ts = self.league.opponent_memory(ts, opp_idx)  # a new opponent starts without memory
        (env_state, obs, ep_ret, fresh, hidden), traj, stats = self.rollout(
            ts, self._per_device(k_roll), opp_idx)
        ts = ts.replace(env_state=env_state, obs=obs, ep_return=ep_ret, fresh=fresh,
                        hidden=hidden, key=key)
        # 2. learn
        before = ts
        ts, metrics, errors = self.learner.update(ts, traj, self._per_device(k_upd),
                                                  self.curriculum.errors)
        # 3. the curriculum learns where to start next, from what the new critics say; with
        # several devices every device offers it all devices' states (the same update on
        # each, so the curriculum's state stays the same everywhere)
        critique = self.learner.critique(ts, self._gather(errors), before)
        cstate, cmetrics = self.curriculum.update(ts.buffer, k_cur, ts.iteration,
                                                  self._gather(traj.state), critique)
        ts = ts.replace(buffer=cstate)
        metrics.update(cmetrics)
        metrics.update(self._reduce_episode_metrics(self.episode_metrics(stats)))
        # 4. the scheme's bookkeeping: pools, win rates, R-NaD's schedule
        ts, smetrics = self.league.step(ts, opp_idx, stats)
        metrics.update(smetrics)
        return ts.replace(iteration=ts.iteration + 1), metrics

    def iterate_many(self, ts: TrainState, n: int):
        """``n`` iterations in one ``lax.scan``; metrics stacked on a leading axis."""
        return jax.lax.scan(lambda s, _: self.iterate(s), ts, None, n)

    # ---- data-parallel helpers (identities on one device) --------------------------------
    def _per_device(self, key):
        """``key`` made each device's own (the envs' randomness and minibatches)."""
        if self.axis is None:
            return key
        return jax.random.fold_in(key, jax.lax.axis_index(self.axis))

    def _gather(self, tree):
        """(T, B_device, ...) leaves -> (T, B, ...): every device's rollout, device-major."""
        if self.axis is None or tree is None:
            return tree
        return jax.tree.map(lambda x: jax.lax.all_gather(x, self.axis, axis=1, tiled=True),
                            tree)

    def _reduce_episode_metrics(self, metrics: dict) -> dict:
        """Episode sums over all devices; the env's per-step means averaged."""
        if self.axis is None:
            return metrics
        return {k: (jax.lax.pmean if k.startswith("env/") else jax.lax.psum)(v, self.axis)
                for k, v in metrics.items()}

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
