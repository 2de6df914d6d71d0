"""MAPPO with a critic ensemble per team: the learner, which knows no curriculum and no
zero-sum scheme.

A :class:`Learner` is pure functions for one configuration:

- :meth:`Learner.init` builds the actors, the critic ensembles, their optimiser states and
  value normalisers;
- :meth:`Learner.rollout` rolls out ``num_envs`` environments for ``rollout_len`` steps with
  the episode starts (``starts``), pool opponents (``opp_params``) and reward transform
  (``reward_fn``) it is handed; every episode start, automatic resets included, is drawn
  from ``starts``;
- :meth:`Learner.update`: per team, GAE on the ensemble-mean value (bootstrapping on time
  limits), then clipped PPO for the team's shared actor and clipped Huber regression for
  each of the ``m`` critics, each with its own optimiser state and minibatch permutation;
- :meth:`Learner.critique`: what the critics say about states (:class:`Critique`), which a
  curriculum turns into scores.

Where each team's latest policy plays and where its opponents' pool plays is the
``layout`` (static env blocks) the scheme hands the learner (:mod:`zacl.zerosum.schemes`);
a team learns only from the environments in which its latest policy plays. The iteration
that composes learner, curriculum and scheme is :meth:`zacl.trainer.Trainer.iterate`.
Team-level critics: one value per team per global state. With ``m = 1`` and no curriculum
this is plain MAPPO.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from zacl.config import ConfigError, TrainConfig
from zacl.envs.base import TeamEnv, where_batch
from zacl.learner.gae import gae, td_errors
from zacl.learner.shuffle import permutation
from zacl.learner.value_norm import ValueNorm
from zacl.networks import Actor, CriticEnsemble
from zacl.networks.heads import logp_heads, sample_heads

__all__ = ["Critique", "Layout", "Learner", "TrainState", "Transition", "logp_heads",
           "make_actor", "make_critic", "sample_heads"]


@struct.dataclass
class TrainState:
    """The whole training state. The learner owns the networks, optimisers, normalisers and
    the envs' rollout state; ``buffer`` is the curriculum's state (ZACL's state buffer, a
    GMM, a GAN; None without a curriculum) and ``pools``, ``rnad`` and ``payoff`` are the
    zero-sum scheme's (:class:`zacl.zerosum.schemes.Scheme`)."""

    actor_params: tuple
    critic_params: tuple  # per team, leaves stacked (m, ...)
    actor_opt: tuple
    critic_opt: tuple  # per team, leaves stacked (m, ...)
    vnorm: tuple  # per team ValueNorm
    env_state: Any  # batched (num_envs, ...)
    obs: jax.Array  # (num_envs, num_agents, obs_dim)
    ep_return: jax.Array  # (num_envs, 2) running episode returns
    fresh: jax.Array  # (num_envs,) bool: the env's state is an episode start not yet played
    buffer: Any  # the curriculum's state, or None
    key: jax.Array
    iteration: jax.Array
    pools: tuple = (None, None)  # per team OpponentPool, or None where the team has none
    rnad: Any = None  # R-NaD regularisation policies, or None
    extra_steps: Any = None  # () int32: samples spent outside rollouts (PSRO payoffs)
    payoff: Any = None  # PSRO: (P, P) team-0 returns of pool slot pairs, or None
    # recurrent policies' memory: {"actors": per team the carry of all num_envs envs (latest
    # and pool blocks), "reward": the reward transform's (R-NaD's policies')}; () for
    # feed-forward networks, so it adds no leaf to their checkpoints
    hidden: Any = None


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
    start: Any = None  # (B,) bool: the step's obs is the first of an episode
    hidden: Any = None  # per team the actor's carry before the step (() if feed-forward)


class Layout(NamedTuple):
    """Static env blocks (from the scheme): per team the slice its latest policy plays
    (``lat``, None if it never learns) and the slice its pool plays (``opp``, or None) in
    ``ngroups`` groups; ``learning``: the teams that learn."""

    lat: list
    opp: list
    ngroups: list
    learning: tuple


class Critique(NamedTuple):
    """What the critics say about states, handed to the curriculum after an update.

    ``values(i, glob)``: team ``i``'s de-normalised ensemble values (m, ...) of global
    states ``glob`` (..., global_dim); ``return_var(i)``: the variance of team ``i``'s
    returns (its value normaliser's); ``errors``: per team the |TD error| or |GAE| (T, B)
    of the first critic on the rollout's states, before the update (None unless asked
    for); ``before``: the same critics before this iteration's update (a Critique without
    ``before``), or None."""

    values: Callable
    return_var: Callable
    errors: Any = None
    before: Any = None


def make_actor(env: TeamEnv, n_agents: int, cfg: TrainConfig, network: str | None = None):
    """The actor network of one team of ``n_agents`` for ``env`` and ``cfg`` (``network``:
    this one instead of ``cfg.network``)."""
    network = network or cfg.network
    dims = tuple(env.action_dims)
    out = dims[0] if len(dims) == 1 else dims
    layout = None
    if network.startswith("attention"):
        layout = getattr(env, "entity_layout", None)
        if layout is None:
            raise ConfigError("--set network", f"{env.name} declares no entity_layout for the "
                              f"attention network (use network=mlp"
                              f"{'_lstm' if network.endswith('_lstm') else ''})")
    if network.endswith("_lstm"):
        from zacl.networks.recurrent import RecurrentActor

        return RecurrentActor(env.obs_dim, n_agents, out, cfg.hidden,
                              cfg.lstm_size or cfg.hidden[-1], trunk=network[:-5],
                              layout=layout, embed=cfg.embed, heads=cfg.heads,
                              blocks=cfg.attn_blocks)
    if network == "attention":
        from zacl.networks import EntityActor

        return EntityActor(env.obs_dim, n_agents, out, cfg.hidden, layout, embed=cfg.embed,
                           heads=cfg.heads, blocks=cfg.attn_blocks)
    return Actor(env.obs_dim, n_agents, out, cfg.hidden)


def make_critic(env: TeamEnv, cfg: TrainConfig):
    """The critic ensemble (``cfg.ensemble`` members) on ``env``'s global state. With the
    attention network it reads the env's ``global_layout`` (an MLP if there is none)."""
    m = cfg.resolved().ensemble
    layout = getattr(env, "global_layout", None)
    if cfg.network.startswith("attention") and layout is not None:
        from zacl.networks import EntityCriticEnsemble

        return EntityCriticEnsemble(env.global_dim, m, cfg.hidden, layout, embed=cfg.embed,
                                    heads=cfg.heads, blocks=cfg.attn_blocks)
    return CriticEnsemble(env.global_dim, m, cfg.hidden)


class Learner:
    """Pure functions for one configuration and env layout; holds no mutable state.
    ``actors``: the teams' actor networks (default: :func:`make_actor`'s). ``axis``: run
    data-parallel inside ``shard_map`` over this mesh axis, each device with ``num_envs``
    of the envs: gradients, the value normaliser's moments, advantage normalisation and
    the metrics are averaged over the axis, so the networks stay the same on every
    device."""

    def __init__(self, env: TeamEnv, cfg: TrainConfig, layout: Layout, actors=None,
                 axis: str | None = None):
        cfg = cfg.resolved()
        self.env, self.cfg, self.layout = env, cfg, layout
        # data-parallel: the mesh axis over which gradients and batch statistics are averaged
        # (each device holds cfg.num_envs of the envs); None on one device
        self.axis = axis
        self.T = cfg.rollout_len or env.horizon
        # every episode ends on a rollout's last step and on no other (TeamEnv's
        # fixed_episode_length): only that step's starts are drawn
        self.aligned = bool(env.fixed_episode_length) and self.T == env.horizon
        self.B = cfg.num_envs
        self.m = cfg.ensemble
        self.dims = tuple(env.action_dims)
        self.actors = actors or [make_actor(env, n, cfg) for n in env.team_sizes]
        self.critic = make_critic(env, cfg)
        self.tx = optax.chain(
            optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=cfg.adam_eps)
        )
        self.lat, self.opp, self.ngroups, self.learning = layout
        n_team = {self.lat[i].stop - self.lat[i].start for i in self.learning}
        if len(n_team) != 1:  # pragma: no cover - every scheme's layout is balanced
            raise ValueError("learning teams must see equally many environments")
        self.n_team = self.T * n_team.pop()
        if self.n_team < cfg.minibatches:
            raise ConfigError("--set minibatches", f"each team learns from {self.n_team} "
                              f"samples per iteration, fewer than minibatches = "
                              f"{cfg.minibatches}")
        self.mb_size = self.n_team // cfg.minibatches
        # Recurrent actors learn from chunks of chunk_len steps (their carry at the chunk's
        # first step, stored by the rollout); critics stay feed-forward on single states.
        self.recurrent = any(self.actors[i].recurrent for i in self.learning)
        if self.recurrent:
            if self.T % cfg.chunk_len:
                raise ConfigError("--set chunk_len", f"must divide the rollout length "
                                  f"{self.T} (rollout_len, or the env's horizon), got "
                                  f"{cfg.chunk_len}")
            self.n_chunks = self.n_team // cfg.chunk_len
            if self.n_chunks < cfg.minibatches:
                raise ConfigError("--set minibatches", f"each team learns from "
                                  f"{self.n_chunks} chunks of {cfg.chunk_len} steps per "
                                  f"iteration, fewer than minibatches = {cfg.minibatches}")
            self.chunk_mb = self.n_chunks // cfg.minibatches

    # ---- initialisation -----------------------------------------------------------------
    def init(self, key_actors, key_critics) -> dict:
        """The learner's part of the training state: parameters, optimiser states and value
        normalisers of both teams."""
        actor_params = tuple(a.init(k) for a, k in zip(self.actors,
                                                       jax.random.split(key_actors, 2),
                                                       strict=True))
        critic_params = tuple(self.critic.init(k) for k in jax.random.split(key_critics, 2))
        return {"actor_params": actor_params, "critic_params": critic_params,
                "actor_opt": tuple(self.tx.init(p) for p in actor_params),
                "critic_opt": tuple(jax.vmap(self.tx.init)(p) for p in critic_params),
                "vnorm": (ValueNorm.create(), ValueNorm.create())}

    # ---- acting ---------------------------------------------------------------------------
    def initial_hidden(self):
        """Per team the actors' zero carry for the ``B`` envs (``()`` if feed-forward)."""
        return tuple(a.initial_carry((self.B, n))
                     for a, n in zip(self.actors, self.env.team_sizes, strict=True))

    def team_step(self, i, params, opp_params, carry, obs, start):
        """Team ``i``'s step on ``obs`` (B, num_agents, obs_dim): its latest ``params`` on
        its latest block, the group-wise pool policies ``opp_params`` (leading axis
        ``ngroups[i]``) on its pool block; ``carry``: the team's carry of the B envs,
        ``start`` (B,): where an episode starts (the carry is reset there). Returns the new
        carry and the logits."""
        obs_t = obs[:, self.env.team_slices[i]]
        actor = self.actors[i]
        take = lambda c, s: jax.tree.map(lambda x: x[s], c)  # noqa: E731
        parts = []
        if self.lat[i] is not None:
            blk = self.lat[i]
            parts.append((blk.start,) + actor.step(params, take(carry, blk), obs_t[blk],
                                                   start[blk]))
        if self.opp[i] is not None:
            blk, g = self.opp[i], self.ngroups[i]
            grp = lambda x: x.reshape((g, x.shape[0] // g) + x.shape[1:])  # noqa: E731
            flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
            c, lo = jax.vmap(actor.step)(opp_params, jax.tree.map(grp, take(carry, blk)),
                                         grp(obs_t[blk]), grp(start[blk]))
            parts.append((blk.start, jax.tree.map(flat, c), flat(lo)))
        parts.sort(key=lambda p: p[0])
        if len(parts) == 1:
            return parts[0][1], parts[0][2]
        cat = lambda *xs: jnp.concatenate(xs)  # noqa: E731
        return (jax.tree.map(cat, *[p[1] for p in parts]),
                jnp.concatenate([p[2] for p in parts]))

    def act_step(self, actor_params, key, obs, opp_params, hidden, start):
        """Sample actions for all agents: obs (B, num_agents, obs_dim) -> actions, logp, per
        team the logits (for R-NaD's transform) and the teams' new carries."""
        acts, logps, logits_all, carries = [], [], [], []
        for i in range(2):
            c, logits = self.team_step(i, actor_params[i], opp_params[i], hidden[i], obs,
                                       start)
            a = sample_heads(jax.random.fold_in(key, i), logits, self.dims)
            lp, _ = logp_heads(logits, a, self.dims)
            acts.append(a)
            logps.append(lp)
            logits_all.append(logits)
            carries.append(c)
        return (jnp.concatenate(acts, axis=1), jnp.concatenate(logps, axis=1), logits_all,
                tuple(carries))

    def act(self, actor_params, key, obs, opp_params=(None, None)):
        """:meth:`act_step` for feed-forward actors: actions, logp and per team the logits."""
        start = jnp.zeros(obs.shape[:1], bool)
        return self.act_step(actor_params, key, obs, opp_params, self.initial_hidden(),
                             start)[:3]

    def rollout(self, ts: TrainState, key, starts, opp_params=(None, None), reward_fn=None):
        """``T`` steps of the ``B`` envs. ``starts(key) -> (states (B, ...), used (B,))``:
        one candidate episode start per env and whether it came from the curriculum;
        ``opp_params``: per team the pool policies its pool block plays (or None);
        ``reward_fn(obs, actions, logits, carry, start) -> ((B, 2), carry)``: added to the
        reward the learner sees (or None), its carry starting from ``ts.hidden["reward"]``.
        Returns ``(env_state, obs, ep_return, fresh, hidden)``, the trajectory and the
        rollout's statistics."""
        env = self.env
        vstep = jax.vmap(env.step)
        vglob = jax.vmap(env.global_state)

        def step(carry, xs):
            env_state, obs, ep_ret, stats, hidden, start = carry
            k, t, resets, used = xs
            if resets is None:  # aligned: no episode ends before the last step
                resets, used = last_resets, last_used
            k_act, _, k_env = jax.random.split(k, 3)
            actions, logp, logits, actors_h = self.act_step(ts.actor_params, k_act, obs,
                                                            opp_params, hidden["actors"], start)
            res = vstep(jax.random.split(k_env, self.B), env_state, actions, resets)
            done = res.terminated | res.truncated
            ep_ret = ep_ret + res.reward
            done_f = done.astype(jnp.float32)
            # A start drawn on the last step is drawn again, from the updated curriculum,
            # when the next rollout begins (``fresh``); count starts where they are played.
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
            reward, reward_h = res.reward, hidden["reward"]
            if reward_fn is not None:
                terms, reward_h = reward_fn(obs, actions, logits, reward_h, start)
                reward = reward + terms
            tr = Transition(obs, vglob(env_state), actions, logp, reward, res.terminated,
                            res.truncated, res.final_global, env_state, start,
                            hidden["actors"])
            hidden = {**hidden, "actors": actors_h, "reward": reward_h}
            return (res.state, res.obs, ep_ret, stats, hidden, done), tr

        info_spec = jax.eval_shape(
            lambda s, a: env.step_env(jax.random.PRNGKey(0), s, a)[4],
            jax.tree.map(lambda x: x[0], ts.env_state), env.random_actions(jax.random.PRNGKey(0)))
        # Episodes that start now draw their initial state from the curriculum as it is
        # after the last update (Alg. 1: s_0 ~ Q, then roll out, train, update Q).
        k0, key = jax.random.split(key)
        resets, used = starts(k0)
        env_state = where_batch(ts.fresh, resets, ts.env_state)
        obs = jnp.where(ts.fresh[:, None, None], jax.vmap(env.observe)(env_state), ts.obs)
        fresh_f = ts.fresh.astype(jnp.float32)
        stats0 = {"ret_env": jnp.zeros((self.B, 2)), "eps_env": jnp.zeros((self.B,)),
                  "starts": jnp.sum(fresh_f), "from_buffer": jnp.sum(fresh_f * used),
                  "info": {k: jnp.zeros(()) for k in info_spec if not k.startswith("ep/")},
                  "ep_info": {k: jnp.zeros(()) for k in info_spec if k.startswith("ep/")}}
        carry0 = (env_state, obs, ts.ep_return, stats0, ts.hidden, ts.fresh)
        # Every step's candidate starts, drawn before the loop in one batched call (T, B, ...):
        # the same draws as one call per step (each step's own key), at a fraction of the
        # cost (predator-prey's rho_0 is a rejection loop, which then runs once, not T times).
        # When every episode ends on the last step (``self.aligned``: predator-prey and
        # hide-and-seek at their defaults), only the last step's starts can be used, so only
        # they are drawn (from the same key): the rollout is bit-identical either way.
        keys = jax.random.split(key, self.T)
        draw_keys = jax.vmap(lambda k: jax.random.split(k, 3)[1])(keys)
        if self.aligned:
            last_resets, last_used = starts(draw_keys[-1])
            step_resets = step_used = None
        else:
            step_resets, step_used = jax.vmap(starts)(draw_keys)
        (env_state, obs, ep_ret, stats, hidden, _), traj = jax.lax.scan(
            step, carry0, (keys, jnp.arange(self.T), step_resets, step_used))
        stats["info"] = jax.tree.map(lambda x: x / self.T, stats["info"])
        fresh = traj.terminated[-1] | traj.truncated[-1]
        return (env_state, obs, ep_ret, fresh, hidden), traj, stats

    # ---- learning -------------------------------------------------------------------------
    def entropy_coef(self, iteration):
        """The entropy coefficient at ``iteration``: constant, or annealed linearly from
        ``entropy_coef`` to ``entropy_final`` over ``entropy_anneal_iters`` iterations."""
        cfg = self.cfg
        if cfg.entropy_anneal_iters <= 0:
            return jnp.float32(cfg.entropy_coef)
        frac = jnp.minimum(iteration.astype(jnp.float32) / cfg.entropy_anneal_iters, 1.0)
        return cfg.entropy_coef + frac * (cfg.entropy_final - cfg.entropy_coef)

    def _actor_loss(self, i, params, obs, actions, old_logp, adv, ent_coef, seq=None):
        """Clipped PPO on samples (obs (mb, n_agents, obs_dim)) or, for a recurrent actor,
        on chunks (obs (mb, L, n_agents, obs_dim); ``seq = (carry, start)``: each chunk's
        carry at its first step and its episode starts (mb, L))."""
        cfg = self.cfg
        if seq is None:
            logits = self.actors[i].logits(params, obs)
        else:
            sw = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731  (time first for the scan)
            logits = sw(self.actors[i].unroll(params, seq[0], sw(obs), sw(seq[1])))
        logp, ent = logp_heads(logits, actions, self.dims)
        ratio = jnp.exp(logp - old_logp)
        adv = adv[..., None]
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
            seq = (batch["h0"][k], batch["start"][k]) if self.recurrent else None
            la, a_aux = self._actor_loss(i, actor_params[k], batch["obs"][k],
                                         batch["actions"][k], batch["logp"][k], batch["adv"][k],
                                         batch["ent_coef"], seq)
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

    def _errors(self, i, ts: TrainState, traj: Transition, kind: str):
        """|TD error| or |GAE| of team ``i``'s first critic on every visited state (T, B)."""
        cfg = self.cfg
        cp, vn = ts.critic_params[i], ts.vnorm[i]
        v0 = vn.denormalize(self.critic.values(cp, traj.glob))[0]
        nv0 = self._team_values(cp, vn, traj.final_glob)[0]
        r = traj.reward[..., i]
        if kind == "td":
            return jnp.abs(td_errors(r, v0, nv0, traj.terminated, cfg.gamma))
        return jnp.abs(gae(r, v0, nv0, traj.terminated, traj.truncated, cfg.gamma,
                           cfg.gae_lambda)[0])

    def update(self, ts: TrainState, traj: Transition, key, errors: str | None = None):
        """One PPO update of every learning team's actor and critics on ``traj``. Returns the
        new state, the metrics and, with ``errors`` = ``"td"`` or ``"gae"``, per team the
        |TD error| or |GAE| (T, B) of its first critic on ``traj`` before the update (else
        an empty list)."""
        cfg, env = self.cfg, self.env
        n, m = self.n_team, self.m
        flat = lambda x: x.reshape((n,) + x.shape[2:])  # noqa: E731
        data = {"obs": [], "actions": [], "logp": [], "adv": [], "target": [], "old_v": [],
                "glob": []}
        # what the actors learn from: single samples, or chunks (C * b, L, ...) of L steps
        actor_view = flat
        if self.recurrent:
            L = cfg.chunk_len
            data.update(h0=[], start=[])

            def actor_view(x):  # (T, b, ...) -> (T // L * b, L, ...), chunk-major
                x = x.reshape((self.T // L, L) + x.shape[1:]).swapaxes(1, 2)
                return x.reshape((-1, L) + x.shape[3:])
        vnorms, raw_errors, metrics = list(ts.vnorm), [], {}
        if errors is not None:
            raw_errors = [self._errors(i, ts, traj, errors) for i in range(2)]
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
            vn = vn.update(ret, axis=self.axis)
            vnorms[i] = vn
            data["obs"].append(actor_view(traj.obs[:, blk, sl]))
            data["actions"].append(actor_view(traj.actions[:, blk, sl]))
            data["logp"].append(actor_view(traj.logp[:, blk, sl]))
            if cfg.adv_norm:
                if self.axis is None:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                else:  # the moments of all devices' advantages (equal counts per device)
                    mean = jax.lax.pmean(adv.mean(), self.axis)
                    var = jax.lax.pmean(jnp.mean((adv - mean) ** 2), self.axis)
                    adv = (adv - mean) / (jnp.sqrt(var) + 1e-8)
            data["adv"].append(actor_view(adv))
            if self.recurrent:
                data["start"].append(actor_view(traj.start[:, blk]))
                data["h0"].append(jax.tree.map(  # the carry at every chunk's first step
                    lambda x, blk=blk: x[::L, blk].reshape((-1,) + x.shape[2:]),
                    traj.hidden[i]))
            tgt = vn.normalize(ret)
            data["target"].append(tgt.reshape(m, n) if tgt.ndim == 3
                                  else jnp.broadcast_to(flat(tgt), (m, n)))
            data["old_v"].append(v_out.reshape(m, n))
            data["glob"].append(flat(glob))
            metrics[f"{env.team_names[i]}/value_mean"] = self._mean(v.mean())
        target = jnp.stack(data.pop("target"), axis=-1)  # (m, n, L)
        old_v = jnp.stack(data.pop("old_v"), axis=-1)  # (m, n, L)
        globs = data.pop("glob")
        ent_coef = self.entropy_coef(ts.iteration)
        metrics["entropy_coef"] = ent_coef
        n_mb, mb = cfg.minibatches, self.mb_size

        def epoch(carry, k):
            # Permutation 0 feeds the actors, permutation 1 + j critic member j (all teams).
            # Recurrent actors draw their own permutation, of chunks.
            if self.recurrent:
                k, k_chunks = jax.random.split(k)
                cmb = self.chunk_mb
                chunk_idx = permutation(cfg.shuffle, k_chunks, self.n_chunks)[: n_mb * cmb]
            perms = jax.vmap(lambda kk: permutation(cfg.shuffle, kk, n)[: n_mb * mb])(
                jax.random.split(k, m + 1)).reshape(m + 1, n_mb, mb).transpose(1, 0, 2)
            xs = (chunk_idx.reshape(n_mb, cmb), perms) if self.recurrent else perms

            def mb_step(carry, idx):
                params, opt_states = carry
                if self.recurrent:
                    ia, idx = idx
                else:
                    ia = idx[0]
                ic = idx[1:]
                batch = {key: [jax.tree.map(lambda y: y[ia], x) for x in v]
                         for key, v in data.items()}
                batch["glob"] = [g[ic] for g in globs]  # per team (m, mb, global_dim)
                batch["target"] = jax.vmap(lambda o, j: o[j])(target, ic)  # (m, mb, L)
                batch["old_v"] = jax.vmap(lambda o, j: o[j])(old_v, ic)  # (m, mb, L)
                batch["ent_coef"] = ent_coef
                grads, aux = jax.grad(self._loss, has_aux=True)(params, batch)
                grads = self._mean(grads)  # data-parallel: the gradient of all devices' batch
                params, opt_states = self._apply(params, opt_states, grads)
                return (params, opt_states), aux

            return jax.lax.scan(mb_step, carry, xs)

        pick = lambda t: tuple(t[i] for i in self.learning)  # noqa: E731
        carry = ((pick(ts.actor_params), pick(ts.critic_params)),
                 (pick(ts.actor_opt), pick(ts.critic_opt)))
        ((ap, cp), (ao, co)), aux = jax.lax.scan(epoch, carry,
                                                jax.random.split(key, cfg.epochs))
        metrics.update(self._mean(jax.tree.map(jnp.mean, aux)))

        def put(full, new):
            out = list(full)
            for k, i in enumerate(self.learning):
                out[i] = new[k]
            return tuple(out)

        ts = ts.replace(actor_params=put(ts.actor_params, ap),
                        critic_params=put(ts.critic_params, cp),
                        actor_opt=put(ts.actor_opt, ao), critic_opt=put(ts.critic_opt, co),
                        vnorm=tuple(vnorms))
        return ts, metrics, raw_errors

    def _mean(self, tree):
        """``tree`` averaged over the data-parallel axis (itself on one device)."""
        return tree if self.axis is None else jax.lax.pmean(tree, self.axis)

    def _spread(self, values):
        """``values(i, glob)`` with the states shared out over the data-parallel devices:
        each device evaluates its share of ``glob``'s leading axis and the shares are
        gathered, so every device gets all the values for a 1/D of the work. Only for states
        that are the same on every device (the curriculum's: its stored states and every
        device's gathered rollout); a leading axis that does not split evenly, or a batch
        too small to gain, is evaluated whole. The identity on one device."""
        if self.axis is None:
            return values
        d = jax.lax.axis_size(self.axis)

        def spread(i, glob):
            n = glob.shape[0] if glob.ndim == 2 else 0
            if n % d or n < 64 * d:
                return values(i, glob)
            share = n // d
            mine = jax.lax.dynamic_slice_in_dim(glob, jax.lax.axis_index(self.axis) * share,
                                                share)
            return jax.lax.all_gather(values(i, mine), self.axis, axis=1, tiled=True)

        return spread

    def critique(self, ts: TrainState, errors=None, before: TrainState | None = None):
        """The critics of ``ts`` as a :class:`Critique`, with the ``errors`` that
        :meth:`update` returned and, from ``before`` (the state before the update), the
        critics that the update started from."""
        return Critique(
            values=self._spread(
                lambda i, glob: self._team_values(ts.critic_params[i], ts.vnorm[i], glob)),
            return_var=lambda i: ts.vnorm[i].stats()[1],
            errors=errors or None,
            before=None if before is None else self.critique(before))


def __getattr__(name):
    # The composed trainer (learner + curriculum + scheme) lives in zacl.trainer.
    if name in ("Trainer", "make_trainer"):
        from zacl import trainer

        return getattr(trainer, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
