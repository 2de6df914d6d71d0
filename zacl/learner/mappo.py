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
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from zacl.config import ConfigError, TrainConfig
from zacl.curriculum import buffer as cbuf
from zacl.curriculum import scores as cscores
from zacl.envs.base import TeamEnv
from zacl.learner.gae import gae, td_errors
from zacl.learner.value_norm import ValueNorm
from zacl.networks import Actor, CriticEnsemble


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


class Transition(NamedTuple):
    obs: jax.Array
    glob: jax.Array
    actions: jax.Array
    logp: jax.Array
    reward: jax.Array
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


class Trainer:
    """Pure functions for one configuration; holds no mutable state."""

    def __init__(self, env: TeamEnv, cfg: TrainConfig):
        cfg = cfg.resolved()
        self.env, self.cfg = env, cfg
        self.T = cfg.rollout_len or env.horizon
        self.B = cfg.num_envs
        self.m = cfg.ensemble
        self.actors = [
            Actor(env.obs_dim, n, env.num_actions, cfg.hidden) for n in env.team_sizes
        ]
        self.critic = CriticEnsemble(env.global_dim, self.m, cfg.hidden)
        self.tx = optax.chain(
            optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=cfg.adam_eps)
        )
        n = self.T * self.B
        if n < cfg.minibatches:
            raise ConfigError("--set minibatches", f"num_envs * rollout_len = {n} must be >= "
                              f"minibatches = {cfg.minibatches}")
        self.mb_size = n // cfg.minibatches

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
        )

    # ---- acting ---------------------------------------------------------------------------
    def act(self, actor_params, key, obs):
        """Sample actions for all agents: obs (B, num_agents, obs_dim) -> actions, logp."""
        acts, logps = [], []
        for i, sl in enumerate(self.env.team_slices):
            logits = self.actors[i].logits(actor_params[i], obs[:, sl])
            a = _categorical(jax.random.fold_in(key, i), logits)
            lp = jnp.take_along_axis(jax.nn.log_softmax(logits), a[..., None], -1)[..., 0]
            acts.append(a)
            logps.append(lp)
        return jnp.concatenate(acts, axis=1), jnp.concatenate(logps, axis=1)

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

    def rollout(self, ts: TrainState, key):
        env = self.env
        vstep = jax.vmap(env.step)
        vglob = jax.vmap(env.global_state)

        def step(carry, xs):
            env_state, obs, ep_ret, stats = carry
            k, t = xs
            k_act, k_reset, k_env = jax.random.split(k, 3)
            actions, logp = self.act(ts.actor_params, k_act, obs)
            resets, used = self.sample_resets(k_reset, ts.buffer)
            res = vstep(jax.random.split(k_env, self.B), env_state, actions, resets)
            done = res.terminated | res.truncated
            ep_ret = ep_ret + res.reward
            done_f = done.astype(jnp.float32)
            # A start drawn on the last step is drawn again, from the updated buffer, when
            # the next rollout begins (``fresh``); count starts where they are played.
            started = done_f * (t < self.T - 1)
            stats = {
                "ret_sum": stats["ret_sum"] + jnp.sum(ep_ret * done_f[:, None], axis=0),
                "episodes": stats["episodes"] + jnp.sum(done_f),
                "starts": stats["starts"] + jnp.sum(started),
                "from_buffer": stats["from_buffer"] + jnp.sum(started * used),
                "info": jax.tree.map(lambda s, x: s + jnp.mean(x.astype(jnp.float32)),
                                     stats["info"], res.info),
            }
            ep_ret = jnp.where(done[:, None], 0.0, ep_ret)
            tr = Transition(obs, vglob(env_state), actions, logp, res.reward, res.terminated,
                            res.truncated, res.final_global, env_state)
            return (res.state, res.obs, ep_ret, stats), tr

        info_spec = jax.eval_shape(
            lambda s, a: env.step_env(jax.random.PRNGKey(0), s, a)[4],
            jax.tree.map(lambda x: x[0], ts.env_state), jnp.zeros(env.num_agents, jnp.int32))
        # Episodes that start now draw their initial state from the buffer as it is after
        # the last update (Alg. 1: s_0 ~ Q, then roll out, train, update Q).
        k0, key = jax.random.split(key)
        resets, used = self.sample_resets(k0, ts.buffer)
        env_state = _where_batch(ts.fresh, resets, ts.env_state)
        obs = jnp.where(ts.fresh[:, None, None], jax.vmap(env.observe)(env_state), ts.obs)
        fresh_f = ts.fresh.astype(jnp.float32)
        stats0 = {"ret_sum": jnp.zeros(2), "episodes": jnp.zeros(()),
                  "starts": jnp.sum(fresh_f), "from_buffer": jnp.sum(fresh_f * used),
                  "info": jax.tree.map(lambda _: jnp.zeros(()), info_spec)}
        carry0 = (env_state, obs, ts.ep_return, stats0)
        (env_state, obs, ep_ret, stats), traj = jax.lax.scan(
            step, carry0, (jax.random.split(key, self.T), jnp.arange(self.T)))
        stats["info"] = jax.tree.map(lambda x: x / self.T, stats["info"])
        fresh = traj.terminated[-1] | traj.truncated[-1]
        return (env_state, obs, ep_ret, fresh), traj, stats

    # ---- learning -------------------------------------------------------------------------
    def _actor_loss(self, i, params, obs, actions, old_logp, adv):
        cfg = self.cfg
        logp_all = jax.nn.log_softmax(self.actors[i].logits(params, obs))
        logp = jnp.take_along_axis(logp_all, actions[..., None], -1)[..., 0]
        ratio = jnp.exp(logp - old_logp)
        adv = adv[:, None]
        surr = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv)
        entropy = -jnp.sum(jnp.exp(logp_all) * logp_all, axis=-1).mean()
        loss = -surr.mean() - cfg.entropy_coef * entropy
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
        """Sum of every network's loss on its own minibatch; networks share no parameters,
        so one gradient of the sum is each network's own gradient."""
        actor_params, critic_params = params
        total, aux = 0.0, {}
        for i, name in enumerate(self.env.team_names):
            la, a_aux = self._actor_loss(i, actor_params[i], batch["obs"][i],
                                         batch["actions"][i], batch["logp"][i], batch["adv"][i])
            # Members unrolled: m plain matmuls run faster on CPU than one batched matmul.
            lc = jnp.stack([
                self._critic_loss(jax.tree.map(lambda x, j=j: x[j], critic_params[i]),
                                  batch["glob"][j], batch["target"][j, :, i],
                                  batch["old_v"][j, :, i])
                for j in range(self.m)])
            total = total + la + jnp.sum(lc)
            aux.update({f"{name}/{k}": v for k, v in a_aux.items()})
            aux[f"{name}/value_loss"] = jnp.mean(lc)
        return total, aux

    def _apply(self, params, opt_states, grads):
        """Adam step per network: actors one by one, critic members vmapped, each with its
        own gradient clipping and optimiser state."""
        (ap, cp), (ao, co), (ga, gc) = params, opt_states, grads
        new_ap, new_ao, new_cp, new_co = [], [], [], []
        for i in range(2):
            u, o = self.tx.update(ga[i], ao[i], ap[i])
            new_ap.append(optax.apply_updates(ap[i], u))
            new_ao.append(o)
            u, o = jax.vmap(self.tx.update)(gc[i], co[i], cp[i])
            new_cp.append(optax.apply_updates(cp[i], u))
            new_co.append(o)
        return (tuple(new_ap), tuple(new_cp)), (tuple(new_ao), tuple(new_co))

    def update(self, ts: TrainState, traj: Transition, key):
        cfg, env = self.cfg, self.env
        n, m = self.T * self.B, self.m
        flat = lambda x: x.reshape((n,) + x.shape[2:])  # noqa: E731
        data = {"obs": [], "actions": [], "logp": [], "adv": [], "target": [], "old_v": []}
        vnorms, raw_scores, metrics = [], [], {}
        for i, sl in enumerate(env.team_slices):
            cp, vn = ts.critic_params[i], ts.vnorm[i]
            v_out = self.critic.values(cp, traj.glob)  # (m, T, B), normalised
            v_all = vn.denormalize(v_out)
            nv_all = self._team_values(cp, vn, traj.final_glob)
            v, nv = v_all.mean(0), nv_all.mean(0)
            r = traj.reward[..., i]
            adv, ret = gae(r, v, nv, traj.terminated, traj.truncated, cfg.gamma, cfg.gae_lambda)
            if cfg.score == "td":
                raw_scores.append(cscores.abs_td(
                    td_errors(r, v_all[0], nv_all[0], traj.terminated, cfg.gamma)))
            elif cfg.score == "gae":
                raw_scores.append(cscores.abs_gae(gae(
                    r, v_all[0], nv_all[0], traj.terminated, traj.truncated, cfg.gamma,
                    cfg.gae_lambda)[0]))
            vn = vn.update(ret)
            vnorms.append(vn)
            data["obs"].append(flat(traj.obs[:, :, sl]))
            data["actions"].append(flat(traj.actions[:, :, sl]))
            data["logp"].append(flat(traj.logp[:, :, sl]))
            data["adv"].append(flat((adv - adv.mean()) / (adv.std() + 1e-8)))
            data["target"].append(flat(vn.normalize(ret)))
            data["old_v"].append(v_out.reshape(m, n))
            metrics[f"{env.team_names[i]}/value_mean"] = v.mean()
        target = jnp.stack(data.pop("target"), axis=-1)  # (n, 2)
        old_v = jnp.stack(data.pop("old_v"), axis=-1)  # (m, n, 2)
        glob = flat(traj.glob)
        n_mb, mb = cfg.minibatches, self.mb_size

        def epoch(carry, k):
            # Permutation 0 feeds the actors, permutation 1 + j critic member j (both teams).
            perms = jax.vmap(lambda kk: jax.random.permutation(kk, n)[: n_mb * mb])(
                jax.random.split(k, m + 1)).reshape(m + 1, n_mb, mb).transpose(1, 0, 2)

            def mb_step(carry, idx):
                params, opt_states = carry
                ia, ic = idx[0], idx[1:]
                batch = {k: [x[ia] for x in v] for k, v in data.items()}
                batch["glob"] = glob[ic]  # (m, mb, global_dim)
                batch["target"] = target[ic]  # (m, mb, 2)
                batch["old_v"] = jax.vmap(lambda o, j: o[j])(old_v, ic)  # (m, mb, 2)
                grads, aux = jax.grad(self._loss, has_aux=True)(params, batch)
                params, opt_states = self._apply(params, opt_states, grads)
                return (params, opt_states), aux

            return jax.lax.scan(mb_step, carry, perms)

        carry = ((ts.actor_params, ts.critic_params), (ts.actor_opt, ts.critic_opt))
        ((ap, cp), (ao, co)), aux = jax.lax.scan(epoch, carry,
                                                jax.random.split(key, cfg.epochs))
        metrics.update(jax.tree.map(jnp.mean, aux))
        ts = ts.replace(actor_params=ap, critic_params=cp, actor_opt=ao, critic_opt=co,
                        vnorm=tuple(vnorms))
        return ts, metrics, raw_scores

    # ---- curriculum -----------------------------------------------------------------------
    def variance_scores(self, ts: TrainState, glob):
        """ZACL's score of states with global inputs ``glob`` (..., global_dim)."""
        per_team = jnp.stack([
            cscores.ensemble_variance(self._team_values(ts.critic_params[i], ts.vnorm[i], glob))
            for i in range(2)])
        return cscores.combine_teams(per_team, self.cfg.score_team)

    def update_buffer(self, ts: TrainState, traj: Transition, raw_scores, key):
        cfg, env = self.cfg, self.env
        buf = ts.buffer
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
        buf, inserted = cbuf.insert(buf, k_ins, cand_states, cand_vecs, cand_scores, cfg.delta,
                                    cfg.max_insert)
        size = jnp.sum(buf.valid.astype(jnp.float32))
        mean_score = jnp.sum(jnp.where(buf.valid, buf.scores, 0.0)) / jnp.maximum(size, 1.0)
        metrics = {"buffer/size": size, "buffer/mean_score": mean_score,
                   "buffer/inserted": inserted.astype(jnp.float32)}
        if cfg.score == "variance":
            # The same score on fresh draws from rho_0, for comparison with the buffer's.
            fresh = jax.vmap(env.sample_initial_state)(jax.random.split(k_def, self.B))
            metrics["buffer/default_mean_score"] = jnp.mean(self.variance_scores(ts,
                                                                                 vglob(fresh)))
        return ts.replace(buffer=buf), metrics

    # ---- one iteration --------------------------------------------------------------------
    def iterate(self, ts: TrainState):
        key, k_roll, k_upd, k_buf = jax.random.split(ts.key, 4)
        (env_state, obs, ep_ret, fresh), traj, stats = self.rollout(ts, k_roll)
        ts = ts.replace(env_state=env_state, obs=obs, ep_return=ep_ret, fresh=fresh, key=key)
        ts, metrics, raw_scores = self.update(ts, traj, k_upd)
        if self.cfg.curriculum:
            ts, bmetrics = self.update_buffer(ts, traj, raw_scores, k_buf)
            metrics.update(bmetrics)
        episodes = stats["episodes"]
        for i, name in enumerate(self.env.team_names):
            metrics[f"{name}/return_sum"] = stats["ret_sum"][i]
        metrics["episodes"] = episodes
        metrics["from_buffer"] = stats["from_buffer"]
        metrics["starts"] = stats["starts"]
        metrics.update({f"env/{k}": v for k, v in stats["info"].items()})
        return ts.replace(iteration=ts.iteration + 1), metrics

    def iterate_many(self, ts: TrainState, n: int):
        """``n`` iterations in one ``lax.scan``; metrics stacked on a leading axis."""
        return jax.lax.scan(lambda s, _: self.iterate(s), ts, None, n)


def make_trainer(env: TeamEnv, cfg: TrainConfig) -> Trainer:
    return Trainer(env, cfg)
