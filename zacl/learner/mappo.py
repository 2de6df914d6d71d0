"""MAPPO with a critic ensemble per team, and the ZACL curriculum around it.

``make_trainer(env, cfg)`` returns a :class:`Trainer` whose ``init(key)`` builds the whole
training state and whose ``iterate(state)`` is one pure iteration of paper Alg. 1:

1. roll out ``num_envs`` environments for ``rollout_len`` steps; every episode start,
   automatic resets included, comes from the state buffer with probability ``p_exp``
   (states drawn in proportion to their score), otherwise from the env's default
   distribution;
2. per team: GAE on the ensemble-mean value (bootstrapping on time limits), then clipped
   PPO for the team's shared actor and clipped Huber regression for each of the ``m``
   critics, each with its own optimiser state and minibatch permutation;
3. buffer update (Alg. 2): re-score the stored states with the new ensemble, offer the
   visited states of the rollout.

With ``cfg.curriculum`` off and ``m = 1`` this is plain MAPPO. Team-level critics: one
value per team per global state.

Zero-sum schemes (:mod:`zacl.zerosum`) share this learner. The ``num_envs`` environments
form static blocks: in self-play (``selfplay``, ``zacl``, ``mappo``, ``rnad``) both teams'
latest policies play every environment and learn from all of it. With opponent pools
(``fsp``, ``pfsp``, ``psro``) the first half of the environments trains team 0's latest
policy against team 1's pool and the second half trains team 1 against team 0's pool; each
half is split into ``groups`` groups that draw one opponent each per rollout, and the
opponents' parameters are gathered from the stacked pool and applied under ``vmap`` over
the groups. An exploitability run freezes one team: every environment trains the other
team's latest policy against the frozen team's pool (a single policy or a mixture). A team
learns only from the environments in which its latest policy plays. R-NaD transforms the
rewards the learner sees (:mod:`zacl.zerosum.rnad`); logged returns are always the game's.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from zacl.config import SCHEMES, ConfigError, TrainConfig
from zacl.curriculum import buffer as cbuf
from zacl.curriculum import scores as cscores
from zacl.envs.base import TeamEnv
from zacl.learner.gae import gae, td_errors
from zacl.learner.value_norm import ValueNorm
from zacl.networks import Actor, CriticEnsemble
from zacl.zerosum import pool as zpool
from zacl.zerosum import rnad as zrnad


@struct.dataclass
class TrainState:
    actor_params: tuple
    critic_params: tuple  # per team, leaves stacked (m, ...)
    actor_opt: tuple
    critic_opt: tuple  # per team, leaves stacked (m, ...)
    vnorm: tuple  # per team ValueNorm
    env_state: Any  # batched (num_envs, ...)
    obs: jax.Array  # (num_envs, num_agents, obs_dim)
    ep_return: jax.Array  # (num_envs, 2) running episode returns
    fresh: jax.Array  # (num_envs,) bool: the env's state is an episode start not yet played
    buffer: Any  # StateBuffer, or None without curriculum
    key: jax.Array
    iteration: jax.Array
    pools: tuple = (None, None)  # per team OpponentPool, or None where the team has none
    rnad: Any = None  # R-NaD regularisation policies, or None
    extra_steps: Any = None  # () int32: samples spent outside rollouts (PSRO payoffs)
    payoff: Any = None  # PSRO: (P, P) team-0 returns of pool slot pairs, or None


class Transition(NamedTuple):
    obs: jax.Array
    glob: jax.Array
    actions: jax.Array
    logp: jax.Array
    reward: jax.Array  # what the learner optimises (the game's reward unless R-NaD)
    terminated: jax.Array
    truncated: jax.Array
    final_glob: jax.Array
    state: Any


def _where_batch(cond, a, b):
    """``where`` over pytrees whose leaves have the batch on axis 0 and ``cond`` is (B,)."""
    return jax.tree.map(
        lambda x, y: jnp.where(cond.reshape(cond.shape + (1,) * (x.ndim - 1)), x, y), a, b
    )


def _categorical(key, logits):
    """Sample by inverse CDF (one uniform per agent): cheaper than Gumbel on CPU."""
    p = jax.nn.softmax(logits, axis=-1)
    u = jax.random.uniform(key, logits.shape[:-1] + (1,))
    a = jnp.sum((jnp.cumsum(p, axis=-1) < u).astype(jnp.int32), axis=-1)
    return jnp.minimum(a, logits.shape[-1] - 1)


def sample_heads(key, logits, dims):
    """Sample every action head; ``logits`` (..., sum(dims)). One head: actions (...),
    several: (..., heads)."""
    if len(dims) == 1:
        return _categorical(key, logits)
    parts = jnp.split(logits, np.cumsum(dims)[:-1], axis=-1)
    keys = jax.random.split(key, len(dims))
    return jnp.stack([_categorical(k, p) for k, p in zip(keys, parts, strict=True)], axis=-1)


def logp_heads(logits, actions, dims):
    """Log-probability of ``actions`` (summed over heads) and the policy entropy."""
    parts = [logits] if len(dims) == 1 else jnp.split(logits, np.cumsum(dims)[:-1], axis=-1)
    acts = [actions] if len(dims) == 1 else [actions[..., h] for h in range(len(dims))]
    logp, ent = 0.0, 0.0
    for p, a in zip(parts, acts, strict=True):
        lp = jax.nn.log_softmax(p)
        logp = logp + jnp.take_along_axis(lp, a[..., None], -1)[..., 0]
        ent = ent - jnp.sum(jnp.exp(lp) * lp, axis=-1)
    return logp, ent


def make_actor(env: TeamEnv, n_agents: int, cfg: TrainConfig):
    """The actor network of one team of ``n_agents`` for ``env`` and ``cfg``."""
    dims = tuple(env.action_dims)
    out = dims[0] if len(dims) == 1 else dims
    if cfg.network == "attention":
        from zacl.networks import EntityActor

        layout = getattr(env, "entity_layout", None)
        if layout is None:
            raise ConfigError("--set network", f"{env.name} declares no entity_layout for the "
                              "attention network (use network=mlp)")
        return EntityActor(env.obs_dim, n_agents, out, cfg.hidden, layout, embed=cfg.embed,
                           heads=cfg.heads, blocks=cfg.attn_blocks)
    return Actor(env.obs_dim, n_agents, out, cfg.hidden)


def make_critic(env: TeamEnv, cfg: TrainConfig):
    """The critic ensemble (``cfg.ensemble`` members) on ``env``'s global state. With the
    attention network it reads the env's ``global_layout`` (an MLP if there is none)."""
    m = cfg.resolved().ensemble
    layout = getattr(env, "global_layout", None)
    if cfg.network == "attention" and layout is not None:
        from zacl.networks import EntityCriticEnsemble

        return EntityCriticEnsemble(env.global_dim, m, cfg.hidden, layout, embed=cfg.embed,
                                    heads=cfg.heads, blocks=cfg.attn_blocks)
    return CriticEnsemble(env.global_dim, m, cfg.hidden)


class Trainer:
    """Pure functions for one configuration; holds no mutable state.

    ``frozen = (team, capacity)`` builds an exploitability learner: ``team`` never learns
    and plays from a pool of ``capacity`` policies (filled in by the caller, see
    :mod:`zacl.evaluation.exploit`); the other team trains against it.
    """

    def __init__(self, env: TeamEnv, cfg: TrainConfig, frozen: tuple[int, int] | None = None):
        cfg = cfg.resolved()
        self.env, self.cfg = env, cfg
        self.T = cfg.rollout_len or env.horizon
        self.B = cfg.num_envs
        self.m = cfg.ensemble
        self.dims = tuple(env.action_dims)
        self.scheme = SCHEMES[cfg.algo]
        self.frozen = frozen
        self.actors = [make_actor(env, n, cfg) for n in env.team_sizes]
        self.critic = make_critic(env, cfg)
        self.tx = optax.chain(
            optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=cfg.adam_eps)
        )
        n = self.T * self.B
        if n < cfg.minibatches:
            raise ConfigError("--set minibatches", f"num_envs * rollout_len = {n} must be >= "
                              f"minibatches = {cfg.minibatches}")
        self.mb_size = n // cfg.minibatches
        self._layout()

    def _layout(self):
        """Static env blocks: per team the slice its latest policy plays (``lat``, or None)
        and the slice its pool plays (``opp``, or None) in ``ngroups`` groups."""
        cfg, B = self.cfg, self.B
        self.lat, self.opp, self.ngroups = [None, None], [None, None], [0, 0]
        self.pool_mode, self.pool_cap = [None, None], [0, 0]
        if self.frozen is not None:
            f, cap = self.frozen
            if f not in (0, 1):
                raise ConfigError("--team", f"team index must be 0 or 1, got {f}")
            if B % cfg.groups:
                raise ConfigError("--set groups", f"num_envs = {B} is not divisible by "
                                  f"groups = {cfg.groups}")
            self.lat[1 - f] = slice(0, B)
            self.opp[f], self.ngroups[f] = slice(0, B), cfg.groups
            self.pool_mode[f], self.pool_cap[f] = "weights", cap
        elif self.scheme in ("fsp", "pfsp", "psro"):
            if B % (2 * cfg.groups):
                raise ConfigError("--set groups", f"{cfg.algo} splits num_envs = {B} into 2 x "
                                  f"groups = {2 * cfg.groups} equal groups; it does not divide")
            h = B // 2
            self.lat = [slice(0, h), slice(h, B)]
            self.opp = [slice(h, B), slice(0, h)]
            self.ngroups = [cfg.groups, cfg.groups]
            mode = {"fsp": "uniform", "pfsp": "pfsp", "psro": "weights"}[self.scheme]
            cap = cfg.pool_size if self.scheme != "psro" else cfg.psro_population + 1
            self.pool_mode, self.pool_cap = [mode, mode], [cap, cap]
            if self.scheme == "pfsp" and self.env.reward_bounds is None:
                raise ConfigError("--algo pfsp", f"{self.env.name} declares no reward_bounds, "
                                  "which PFSP needs to map returns to win rates")
        else:
            self.lat = [slice(0, B), slice(0, B)]
        self.learning = tuple(i for i in range(2) if self.lat[i] is not None)
        self.rnad = cfg.algo == "rnad"
        n_team = {self.lat[i].stop - self.lat[i].start for i in self.learning}
        if len(n_team) != 1:  # pragma: no cover - every layout above is balanced
            raise ValueError("learning teams must see equally many environments")
        self.n_team = self.T * n_team.pop()
        if self.n_team < cfg.minibatches:
            raise ConfigError("--set minibatches", f"each team learns from {self.n_team} "
                              f"samples per iteration, fewer than minibatches = "
                              f"{cfg.minibatches}")
        self.mb_size = self.n_team // cfg.minibatches

    @property
    def steps_per_iteration(self) -> int:
        return self.T * self.B

    # ---- initialisation -----------------------------------------------------------------
    def init(self, key) -> TrainState:
        env, cfg = self.env, self.cfg
        keys = jax.random.split(key, 6)
        actor_params = tuple(a.init(k) for a, k in zip(self.actors, jax.random.split(keys[0], 2),
                                                       strict=True))
        critic_params = tuple(self.critic.init(k) for k in jax.random.split(keys[1], 2))
        actor_opt = tuple(self.tx.init(p) for p in actor_params)
        critic_opt = tuple(jax.vmap(self.tx.init)(p) for p in critic_params)
        env_state = jax.vmap(env.sample_initial_state)(jax.random.split(keys[2], self.B))
        obs = jax.vmap(env.observe)(env_state)
        buffer = None
        if cfg.curriculum:
            example = env.sample_initial_state(keys[3])
            buffer = cbuf.init_buffer(example, env.state_vector_dim, cfg.capacity)
            if cfg.prior_states:
                buffer = self.seed_buffer(buffer, keys[5])
        pools = tuple(zpool.init_pool(actor_params[i], self.pool_cap[i])
                      if self.pool_mode[i] else None for i in range(2))
        return TrainState(
            actor_params=actor_params,
            critic_params=critic_params,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            vnorm=(ValueNorm.create(), ValueNorm.create()),
            env_state=env_state,
            obs=obs,
            ep_return=jnp.zeros((self.B, 2), jnp.float32),
            fresh=jnp.ones((self.B,), bool),
            buffer=buffer,
            key=keys[4],
            iteration=jnp.zeros((), jnp.int32),
            pools=pools,
            rnad=zrnad.init(actor_params) if self.rnad else None,
            extra_steps=jnp.zeros((), jnp.int32),
            payoff=(jnp.zeros((self.pool_cap[0],) * 2, jnp.float32)
                    if self.scheme == "psro" and self.frozen is None else None),
        )

    # ---- acting ---------------------------------------------------------------------------
    def team_logits(self, i, params, opp_params, obs):
        """Team ``i``'s logits on ``obs`` (B, num_agents, obs_dim): its latest ``params`` on
        its latest block, the group-wise pool policies ``opp_params`` (leading axis
        ``ngroups[i]``) on its pool block."""
        obs_t = obs[:, self.env.team_slices[i]]
        actor = self.actors[i]
        parts = []
        if self.lat[i] is not None:
            parts.append((self.lat[i].start, actor.logits(params, obs_t[self.lat[i]])))
        if self.opp[i] is not None:
            o = obs_t[self.opp[i]]
            g = self.ngroups[i]
            o = o.reshape((g, o.shape[0] // g) + o.shape[1:])
            lo = jax.vmap(actor.logits)(opp_params, o)
            parts.append((self.opp[i].start, lo.reshape((-1,) + lo.shape[2:])))
        parts.sort(key=lambda p: p[0])
        return parts[0][1] if len(parts) == 1 else jnp.concatenate([p[1] for p in parts])

    def act(self, actor_params, key, obs, opp_params=(None, None)):
        """Sample actions for all agents: obs (B, num_agents, obs_dim) -> actions, logp, and
        per team the logits (for R-NaD's transform)."""
        acts, logps, logits_all = [], [], []
        for i in range(2):
            logits = self.team_logits(i, actor_params[i], opp_params[i], obs)
            a = sample_heads(jax.random.fold_in(key, i), logits, self.dims)
            lp, _ = logp_heads(logits, a, self.dims)
            acts.append(a)
            logps.append(lp)
            logits_all.append(logits)
        return jnp.concatenate(acts, axis=1), jnp.concatenate(logps, axis=1), logits_all

    def sample_resets(self, key, buffer):
        """One candidate episode start per env: buffer w.p. p_exp, else rho_0."""
        k_def, k_idx, k_use = jax.random.split(key, 3)
        default = jax.vmap(self.env.sample_initial_state)(jax.random.split(k_def, self.B))
        if buffer is None:
            return default, jnp.zeros((self.B,), bool)
        idx = cbuf.sample_indices(buffer, k_idx, self.B, self.cfg.score_floor)
        from_buf = jax.tree.map(lambda x: x[idx], buffer.states)
        use = (jax.random.uniform(k_use, (self.B,)) < self.cfg.p_exp) & (buffer.size > 0)
        return _where_batch(use, from_buf, default), use

    def sample_opponents(self, ts: TrainState, key):
        """Per team with a pool: the slots (ngroups,) its pool block plays this rollout."""
        idx = []
        for i in range(2):
            if self.pool_mode[i] is None:
                idx.append(None)
                continue
            idx.append(zpool.sample(ts.pools[i], jax.random.fold_in(key, i), self.ngroups[i],
                                    self.pool_mode[i], self.cfg.pfsp_uniform))
        return idx

    def rollout(self, ts: TrainState, key, opp_idx=(None, None)):
        env = self.env
        vstep = jax.vmap(env.step)
        vglob = jax.vmap(env.global_state)
        opp_params = tuple(None if opp_idx[i] is None else zpool.gather(ts.pools[i], opp_idx[i])
                           for i in range(2))

        def step(carry, xs):
            env_state, obs, ep_ret, stats = carry
            k, t = xs
            k_act, k_reset, k_env = jax.random.split(k, 3)
            actions, logp, logits = self.act(ts.actor_params, k_act, obs, opp_params)
            resets, used = self.sample_resets(k_reset, ts.buffer)
            res = vstep(jax.random.split(k_env, self.B), env_state, actions, resets)
            done = res.terminated | res.truncated
            ep_ret = ep_ret + res.reward
            done_f = done.astype(jnp.float32)
            # A start drawn on the last step is drawn again, from the updated buffer, when
            # the next rollout begins (``fresh``); count starts where they are played.
            started = done_f * (t < self.T - 1)
            info = {k: v for k, v in res.info.items() if not k.startswith("ep/")}
            ep_info = {k: v for k, v in res.info.items() if k.startswith("ep/")}
            stats = {
                "ret_env": stats["ret_env"] + ep_ret * done_f[:, None],
                "eps_env": stats["eps_env"] + done_f,
                "starts": stats["starts"] + jnp.sum(started),
                "from_buffer": stats["from_buffer"] + jnp.sum(started * used),
                "info": jax.tree.map(lambda s, x: s + jnp.mean(x.astype(jnp.float32)),
                                     stats["info"], info),
                "ep_info": jax.tree.map(lambda s, x: s + jnp.sum(x.astype(jnp.float32) * done_f),
                                        stats["ep_info"], ep_info),
            }
            ep_ret = jnp.where(done[:, None], 0.0, ep_ret)
            reward = res.reward
            if self.rnad:
                reward = reward + zrnad.reward_terms(self, ts, obs, actions, logits)
            tr = Transition(obs, vglob(env_state), actions, logp, reward, res.terminated,
                            res.truncated, res.final_global, env_state)
            return (res.state, res.obs, ep_ret, stats), tr

        info_spec = jax.eval_shape(
            lambda s, a: env.step_env(jax.random.PRNGKey(0), s, a)[4],
            jax.tree.map(lambda x: x[0], ts.env_state), env.random_actions(jax.random.PRNGKey(0)))
        # Episodes that start now draw their initial state from the buffer as it is after
        # the last update (Alg. 1: s_0 ~ Q, then roll out, train, update Q).
        k0, key = jax.random.split(key)
        resets, used = self.sample_resets(k0, ts.buffer)
        env_state = _where_batch(ts.fresh, resets, ts.env_state)
        obs = jnp.where(ts.fresh[:, None, None], jax.vmap(env.observe)(env_state), ts.obs)
        fresh_f = ts.fresh.astype(jnp.float32)
        stats0 = {"ret_env": jnp.zeros((self.B, 2)), "eps_env": jnp.zeros((self.B,)),
                  "starts": jnp.sum(fresh_f), "from_buffer": jnp.sum(fresh_f * used),
                  "info": {k: jnp.zeros(()) for k in info_spec if not k.startswith("ep/")},
                  "ep_info": {k: jnp.zeros(()) for k in info_spec if k.startswith("ep/")}}
        carry0 = (env_state, obs, ts.ep_return, stats0)
        (env_state, obs, ep_ret, stats), traj = jax.lax.scan(
            step, carry0, (jax.random.split(key, self.T), jnp.arange(self.T)))
        stats["info"] = jax.tree.map(lambda x: x / self.T, stats["info"])
        fresh = traj.terminated[-1] | traj.truncated[-1]
        return (env_state, obs, ep_ret, fresh), traj, stats

    # ---- learning -------------------------------------------------------------------------
    def entropy_coef(self, iteration):
        """The entropy coefficient at ``iteration``: constant, or annealed linearly from
        ``entropy_coef`` to ``entropy_final`` over ``entropy_anneal_iters`` iterations."""
        cfg = self.cfg
        if cfg.entropy_anneal_iters <= 0:
            return jnp.float32(cfg.entropy_coef)
        frac = jnp.minimum(iteration.astype(jnp.float32) / cfg.entropy_anneal_iters, 1.0)
        return cfg.entropy_coef + frac * (cfg.entropy_final - cfg.entropy_coef)

    def _actor_loss(self, i, params, obs, actions, old_logp, adv, ent_coef):
        cfg = self.cfg
        logp, ent = logp_heads(self.actors[i].logits(params, obs), actions, self.dims)
        ratio = jnp.exp(logp - old_logp)
        adv = adv[:, None]
        surr = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv)
        entropy = ent.mean()
        loss = -surr.mean() - ent_coef * entropy
        aux = {"policy_loss": -surr.mean(), "entropy": entropy,
               "approx_kl": jnp.mean(old_logp - logp)}
        return loss, aux

    def _critic_loss(self, params, glob, target, old_v):
        """One member's clipped Huber loss in normalised value space."""
        cfg = self.cfg
        v = self.critic.apply_one(params, glob)
        v_clip = old_v + jnp.clip(v - old_v, -cfg.value_clip_eps, cfg.value_clip_eps)
        h = optax.huber_loss(v, target, delta=cfg.huber_delta)
        h_clip = optax.huber_loss(v_clip, target, delta=cfg.huber_delta)
        return cfg.value_coef * jnp.maximum(h, h_clip).mean()

    def _team_values(self, critic_params, vnorm, glob):
        """De-normalised ensemble values (m, ...) of one team."""
        return vnorm.denormalize(self.critic.values(critic_params, glob))

    def _loss(self, params, batch):
        """Sum of every learning network's loss on its own minibatch; networks share no
        parameters, so one gradient of the sum is each network's own gradient."""
        actor_params, critic_params = params
        total, aux = 0.0, {}
        for k, i in enumerate(self.learning):
            name = self.env.team_names[i]
            la, a_aux = self._actor_loss(i, actor_params[k], batch["obs"][k],
                                         batch["actions"][k], batch["logp"][k], batch["adv"][k],
                                         batch["ent_coef"])
            # Members unrolled: m plain matmuls run faster on CPU than one batched matmul.
            lc = jnp.stack([
                self._critic_loss(jax.tree.map(lambda x, j=j: x[j], critic_params[k]),
                                  batch["glob"][k][j], batch["target"][j, :, k],
                                  batch["old_v"][j, :, k])
                for j in range(self.m)])
            total = total + la + jnp.sum(lc)
            aux.update({f"{name}/{key}": v for key, v in a_aux.items()})
            aux[f"{name}/value_loss"] = jnp.mean(lc)
        return total, aux

    def _apply(self, params, opt_states, grads):
        """Adam step per network: actors one by one, critic members vmapped, each with its
        own gradient clipping and optimiser state."""
        (ap, cp), (ao, co), (ga, gc) = params, opt_states, grads
        new_ap, new_ao, new_cp, new_co = [], [], [], []
        for k in range(len(self.learning)):
            u, o = self.tx.update(ga[k], ao[k], ap[k])
            new_ap.append(optax.apply_updates(ap[k], u))
            new_ao.append(o)
            u, o = jax.vmap(self.tx.update)(gc[k], co[k], cp[k])
            new_cp.append(optax.apply_updates(cp[k], u))
            new_co.append(o)
        return (tuple(new_ap), tuple(new_cp)), (tuple(new_ao), tuple(new_co))

    def _raw_score(self, i, ts: TrainState, traj: Transition):
        """|TD| or |GAE| of team ``i``'s first critic on every visited state (T, B)."""
        cfg = self.cfg
        cp, vn = ts.critic_params[i], ts.vnorm[i]
        v0 = vn.denormalize(self.critic.values(cp, traj.glob))[0]
        nv0 = self._team_values(cp, vn, traj.final_glob)[0]
        r = traj.reward[..., i]
        if cfg.score == "td":
            return cscores.abs_td(td_errors(r, v0, nv0, traj.terminated, cfg.gamma))
        return cscores.abs_gae(gae(r, v0, nv0, traj.terminated, traj.truncated, cfg.gamma,
                                   cfg.gae_lambda)[0])

    def update(self, ts: TrainState, traj: Transition, key):
        cfg, env = self.cfg, self.env
        n, m = self.n_team, self.m
        flat = lambda x: x.reshape((n,) + x.shape[2:])  # noqa: E731
        data = {"obs": [], "actions": [], "logp": [], "adv": [], "target": [], "old_v": [],
                "glob": []}
        vnorms, raw_scores, metrics = list(ts.vnorm), [], {}
        if cfg.curriculum and cfg.score != "variance":
            raw_scores = [self._raw_score(i, ts, traj) for i in range(2)]
        for i in self.learning:
            sl, blk = env.team_slices[i], self.lat[i]
            cp, vn = ts.critic_params[i], ts.vnorm[i]
            glob, final_glob = traj.glob[:, blk], traj.final_glob[:, blk]
            v_out = self.critic.values(cp, glob)  # (m, T, b), normalised
            v = vn.denormalize(v_out).mean(0)
            nv = self._team_values(cp, vn, final_glob).mean(0)
            term, trunc = traj.terminated[:, blk], traj.truncated[:, blk]
            adv, ret = gae(traj.reward[:, blk, i], v, nv, term, trunc, cfg.gamma,
                           cfg.gae_lambda)
            if cfg.ensemble_targets == "own" and m > 1:
                # Each member bootstraps on its own value (SACL's code): (m, T, b) returns.
                v_all = vn.denormalize(v_out)
                nv_all = self._team_values(cp, vn, final_glob)
                r = traj.reward[:, blk, i]
                ret = jax.vmap(lambda vj, nvj, r=r, term=term, trunc=trunc: gae(
                    r, vj, nvj, term, trunc, cfg.gamma, cfg.gae_lambda)[1])(v_all, nv_all)
            vn = vn.update(ret)
            vnorms[i] = vn
            data["obs"].append(flat(traj.obs[:, blk, sl]))
            data["actions"].append(flat(traj.actions[:, blk, sl]))
            data["logp"].append(flat(traj.logp[:, blk, sl]))
            if cfg.adv_norm:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            data["adv"].append(flat(adv))
            tgt = vn.normalize(ret)
            data["target"].append(tgt.reshape(m, n) if tgt.ndim == 3
                                  else jnp.broadcast_to(flat(tgt), (m, n)))
            data["old_v"].append(v_out.reshape(m, n))
            data["glob"].append(flat(glob))
            metrics[f"{env.team_names[i]}/value_mean"] = v.mean()
        target = jnp.stack(data.pop("target"), axis=-1)  # (m, n, L)
        old_v = jnp.stack(data.pop("old_v"), axis=-1)  # (m, n, L)
        globs = data.pop("glob")
        ent_coef = self.entropy_coef(ts.iteration)
        metrics["entropy_coef"] = ent_coef
        n_mb, mb = cfg.minibatches, self.mb_size

        def epoch(carry, k):
            # Permutation 0 feeds the actors, permutation 1 + j critic member j (all teams).
            perms = jax.vmap(lambda kk: jax.random.permutation(kk, n)[: n_mb * mb])(
                jax.random.split(k, m + 1)).reshape(m + 1, n_mb, mb).transpose(1, 0, 2)

            def mb_step(carry, idx):
                params, opt_states = carry
                ia, ic = idx[0], idx[1:]
                batch = {key: [x[ia] for x in v] for key, v in data.items()}
                batch["glob"] = [g[ic] for g in globs]  # per team (m, mb, global_dim)
                batch["target"] = jax.vmap(lambda o, j: o[j])(target, ic)  # (m, mb, L)
                batch["old_v"] = jax.vmap(lambda o, j: o[j])(old_v, ic)  # (m, mb, L)
                batch["ent_coef"] = ent_coef
                grads, aux = jax.grad(self._loss, has_aux=True)(params, batch)
                params, opt_states = self._apply(params, opt_states, grads)
                return (params, opt_states), aux

            return jax.lax.scan(mb_step, carry, perms)

        pick = lambda t: tuple(t[i] for i in self.learning)  # noqa: E731
        carry = ((pick(ts.actor_params), pick(ts.critic_params)),
                 (pick(ts.actor_opt), pick(ts.critic_opt)))
        ((ap, cp), (ao, co)), aux = jax.lax.scan(epoch, carry,
                                                jax.random.split(key, cfg.epochs))
        metrics.update(jax.tree.map(jnp.mean, aux))

        def put(full, new):
            out = list(full)
            for k, i in enumerate(self.learning):
                out[i] = new[k]
            return tuple(out)

        ts = ts.replace(actor_params=put(ts.actor_params, ap),
                        critic_params=put(ts.critic_params, cp),
                        actor_opt=put(ts.actor_opt, ao), critic_opt=put(ts.critic_opt, co),
                        vnorm=tuple(vnorms))
        return ts, metrics, raw_scores

    # ---- curriculum -----------------------------------------------------------------------
    def seed_buffer(self, buffer, key):
        """The easy-task prior (VACL): put ``prior_states`` draws of the env's
        ``easy_initial_state`` into the empty buffer, each with score 1, so early episodes
        start from easy configurations. The prior is a seed set, not a stream of candidates:
        it skips the distance test (only exact duplicates are dropped). Easy states are
        near-duplicates by construction; at Ramp-Use's delta 2.0 only 19-23 of 200 passed
        the test (docs/hide_and_seek.md), which left the prior nearly empty."""
        env, cfg = self.env, self.cfg
        easy = getattr(env, "easy_initial_state", None)
        if easy is None:
            raise ConfigError("--set prior_states", f"{env.name} has no easy_initial_state")
        n = cfg.prior_states
        k_draw, k_ins = jax.random.split(key)
        states = jax.vmap(easy)(jax.random.split(k_draw, n))
        vecs = jax.vmap(env.state_vector)(states)
        buffer, _ = cbuf.insert(buffer, k_ins, states, vecs, jnp.ones((n,), jnp.float32),
                                0.0, n)
        return buffer

    def variance_scores(self, ts: TrainState, glob):
        """ZACL's score of states with global inputs ``glob`` (..., global_dim)."""
        per_team = []
        for i in range(2):
            values = self._team_values(ts.critic_params[i], ts.vnorm[i], glob)
            if self.cfg.score_norm == "relative":
                per_team.append(cscores.relative_variance(values, ts.vnorm[i].stats()[1]))
            else:
                per_team.append(cscores.ensemble_variance(values))
        return cscores.combine_teams(jnp.stack(per_team), self.cfg.score_team)

    def _mean_values(self, ts: TrainState, glob):
        """Per team the de-normalised ensemble-mean value of ``glob`` (2, ...)."""
        return jnp.stack([self._team_values(ts.critic_params[i], ts.vnorm[i], glob).mean(0)
                          for i in range(2)])

    def score_signal(self, ts_old: TrainState, ts: TrainState, states):
        """How well the score before an update predicts where the update moves the value:
        the rank correlation, over the stored states, of w(s) under the old critics with
        |V_new(s) - V_old(s)| (ensemble means, combined over teams like the score)."""
        glob = jax.vmap(self.env.global_state)(states)
        w = self.variance_scores(ts_old, glob)
        dv = cscores.combine_teams(jnp.abs(self._mean_values(ts, glob)
                                           - self._mean_values(ts_old, glob)),
                                   self.cfg.score_team)
        return cscores.rank_correlation(w, dv, ts.buffer.valid)

    def update_buffer(self, ts: TrainState, traj: Transition, raw_scores, key, ts_old=None):
        cfg, env = self.cfg, self.env
        buf = ts.buffer
        signal = None
        if ts_old is not None and cfg.score == "variance" and self.m > 1:
            signal = self.score_signal(ts_old, ts, buf.states)
        n = self.T * self.B
        cand_states = jax.tree.map(lambda x: x.reshape((n,) + x.shape[2:]), traj.state)
        cand_states = jax.vmap(env.episode_start)(cand_states)
        cand_vecs = jax.vmap(env.state_vector)(cand_states)
        vglob = jax.vmap(env.global_state)
        k_ins, k_def = jax.random.split(key)
        if cfg.score == "variance":
            buf = cbuf.rescore(buf, self.variance_scores(ts, vglob(buf.states)), cfg.rescore)
            cand_scores = lambda states: self.variance_scores(ts, vglob(states))  # noqa: E731
        else:  # TD / GAE scores are properties of a trajectory: stored scores stay stale
            cand_scores = cscores.combine_teams(jnp.stack(raw_scores), cfg.score_team).reshape(n)
        size0 = buf.size
        buf, inserted = cbuf.insert(buf, k_ins, cand_states, cand_vecs, cand_scores, cfg.delta,
                                    cfg.max_insert, now=ts.iteration)
        size = jnp.sum(buf.valid.astype(jnp.float32))
        mean_score = jnp.sum(jnp.where(buf.valid, buf.scores, 0.0)) / jnp.maximum(size, 1.0)
        metrics = {"buffer/size": size, "buffer/mean_score": mean_score,
                   "buffer/inserted": inserted.astype(jnp.float32),
                   "buffer/evicted": (size0 + inserted - buf.size).astype(jnp.float32)}
        # Default starts: two independent draws, to score them and to measure how far the
        # stored states lie from rho_0's (buffer/rho0_dist).
        k_a, k_b = jax.random.split(k_def)
        fresh = jax.vmap(env.sample_initial_state)(jax.random.split(k_a, self.B))
        fresh2 = jax.vmap(env.sample_initial_state)(jax.random.split(k_b, self.B))
        diag = cbuf.diagnostics(buf, ts.iteration, cfg.score_floor,
                                jax.vmap(env.state_vector)(fresh),
                                jax.vmap(env.state_vector)(fresh2))
        metrics.update({f"buffer/{k}": v for k, v in diag.items()})
        if signal is not None:
            metrics["buffer/score_dv_corr"] = signal
        if cfg.score == "variance":
            # The same score on fresh draws from rho_0, for comparison with the buffer's.
            default = jnp.mean(self.variance_scores(ts, vglob(fresh)))
            metrics["buffer/default_mean_score"] = default
            metrics["buffer/score_ratio"] = mean_score / jnp.maximum(default, 1e-12)
        return ts.replace(buffer=buf), metrics

    # ---- zero-sum schemes -----------------------------------------------------------------
    def win_rate(self, team: int, returns):
        """PFSP's win rate of ``team`` from its mean episodic return: the return's position in
        the team's possible range, ``horizon * reward_bounds`` (0 = worst, 1 = best)."""
        lo, hi = self.env.reward_bounds
        span = max((hi - lo) * self.env.horizon, 1e-12)
        r0 = returns if team == 0 else -returns  # as team 0's return
        x0 = (r0 - lo * self.env.horizon) / span
        return jnp.clip(x0 if team == 0 else 1.0 - x0, 0.0, 1.0)

    def scheme_step(self, ts: TrainState, opp_idx, stats):
        """End of an iteration: PFSP win rates, FSP/PFSP snapshots, R-NaD's schedule."""
        cfg, metrics = self.cfg, {}
        pools = list(ts.pools)
        for i in range(2):
            if pools[i] is None or self.frozen is not None:
                continue
            j, g, blk = 1 - i, self.ngroups[i], self.opp[i]
            if self.scheme == "pfsp":
                ret = stats["ret_env"][blk, j].reshape(g, -1).sum(1)
                eps = stats["eps_env"][blk].reshape(g, -1).sum(1)
                x = self.win_rate(j, ret / jnp.maximum(eps, 1.0))
                pools[i] = zpool.update_winrate(pools[i], opp_idx[i], x, cfg.winrate_rate,
                                                mask=eps > 0)
            if self.scheme in ("fsp", "pfsp"):
                do = (ts.iteration + 1) % cfg.snapshot_every == 0
                key = (None if cfg.pool_kind == "ring" else
                       jax.random.fold_in(jax.random.fold_in(ts.key, 7), i))
                pools[i] = zpool.add(pools[i], ts.actor_params[i], do, key)
            metrics[f"pool/{self.env.team_names[i]}_size"] = pools[i].size.astype(jnp.float32)
        ts = ts.replace(pools=tuple(pools))
        if self.rnad:
            ts = ts.replace(rnad=zrnad.schedule(ts.rnad, ts.actor_params, ts.iteration,
                                                cfg.rnad_reg_every))
        return ts, metrics

    # ---- one iteration --------------------------------------------------------------------
    def iterate(self, ts: TrainState):
        key, k_roll, k_upd, k_buf, k_opp = jax.random.split(ts.key, 5)
        opp_idx = self.sample_opponents(ts, k_opp)
        (env_state, obs, ep_ret, fresh), traj, stats = self.rollout(ts, k_roll, opp_idx)
        ts = ts.replace(env_state=env_state, obs=obs, ep_return=ep_ret, fresh=fresh, key=key)
        ts_old = ts
        ts, metrics, raw_scores = self.update(ts, traj, k_upd)
        if self.cfg.curriculum:
            ts, bmetrics = self.update_buffer(ts, traj, raw_scores, k_buf, ts_old)
            metrics.update(bmetrics)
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
        ts, smetrics = self.scheme_step(ts, opp_idx, stats)
        metrics.update(smetrics)
        return ts.replace(iteration=ts.iteration + 1), metrics

    def iterate_many(self, ts: TrainState, n: int):
        """``n`` iterations in one ``lax.scan``; metrics stacked on a leading axis."""
        return jax.lax.scan(lambda s, _: self.iterate(s), ts, None, n)


def make_trainer(env: TeamEnv, cfg: TrainConfig) -> Trainer:
    return Trainer(env, cfg)
