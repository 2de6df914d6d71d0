"""Play trained or random teams against each other from the default initial distribution."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _memo(trainer, key, build):
    """``build()`` once per ``trainer`` and ``key`` (:meth:`zacl.trainer.Trainer.memo`), so
    runs that share a Trainer trace its games once."""
    memo = getattr(trainer, "memo", None)
    return build() if memo is None else memo(key, build)


def make_play(trainer, episodes: int):
    """A jitted ``play(key, actor_params, use_policy) -> per-episode team returns (E, 2)``.

    ``actor_params`` is a tuple of the two teams' actor parameters (``trainer``'s networks);
    ``use_policy`` (2,) bool says per team whether it acts with its policy (sampled) or
    uniformly at random. Episodes start from the env's default distribution and run to the
    end of the horizon (or termination).
    """
    from zacl.networks.heads import sample_heads

    env = trainer.env

    def act(key, actor_params, use_policy, obs, hidden, start):
        out, new = [], []
        for i, sl in enumerate(env.team_slices):
            k1, k2 = jax.random.split(jax.random.fold_in(key, i))
            h, logits = trainer.actors[i].step(actor_params[i], hidden[i], obs[:, sl], start)
            pol = sample_heads(k1, logits, trainer.dims)
            rnd = jax.vmap(env.random_actions)(jax.random.split(k2, obs.shape[0]))[:, sl]
            out.append(jnp.where(use_policy[i], pol, rnd))
            new.append(h)
        return jnp.concatenate(out, axis=1), tuple(new)

    def play(key, actor_params, use_policy):
        k0, key = jax.random.split(key)
        state = jax.vmap(env.sample_initial_state)(jax.random.split(k0, episodes))
        obs = jax.vmap(env.observe)(state)

        def step(carry, k):
            state, obs, ret, alive, hidden, start = carry
            ka, ke = jax.random.split(k)
            a, hidden = act(ka, actor_params, use_policy, obs, hidden, start)
            nxt, r, term, trunc, _ = jax.vmap(env.step_env)(
                jax.random.split(ke, episodes), state, a)
            ret = ret + r * alive[:, None]
            alive = alive * (1.0 - (term | trunc).astype(jnp.float32))
            return (nxt, jax.vmap(env.observe)(nxt), ret, alive, hidden, start & False), None

        init = (state, obs, jnp.zeros((episodes, 2)), jnp.ones((episodes,)),
                _zero_hidden(trainer, (episodes,)), jnp.ones((episodes,), bool))
        (_, _, ret, _, _, _), _ = jax.lax.scan(step, init, jax.random.split(key, env.horizon))
        return ret

    return _memo(trainer, ("play", episodes), lambda: jax.jit(play))


def _zero_hidden(trainer, batch):
    """Per team its actor's zero carry for episodes of shape ``batch`` (``()`` if it is
    feed-forward)."""
    return tuple(a.initial_carry(tuple(batch) + (n,))
                 for a, n in zip(trainer.actors, trainer.env.team_sizes, strict=True))


def versus_random(trainer, actor_params, key, episodes: int = 1000, play=None) -> dict:
    """Team-0 returns for trained-vs-random, random-vs-random and random-vs-trained play.

    Pass ``play = make_play(trainer, episodes)`` to reuse one compiled player.
    """
    play = play or make_play(trainer, episodes)
    out = {}
    for name, use in (("trained_vs_random", (True, False)), ("random_vs_random", (False, False)),
                      ("random_vs_trained", (False, True))):
        ret = np.asarray(play(key, actor_params, jnp.array(use)))
        out[name] = {"team0_return_mean": float(ret[:, 0].mean()),
                     "team0_return_std": float(ret[:, 0].std()), "episodes": episodes}
    return out


def _episode_fn(trainer, with_stats: bool = False):
    """``one(key, p0, p1)``: one episode from the default initial distribution with sampled
    actions of the two teams' actor parameters, to the end of the horizon or termination.
    Returns the team returns (2,), and with ``with_stats`` also the env's ``ep/...``
    statistics at the episode's last step (a dict of scalars)."""
    from zacl.networks.heads import sample_heads

    env = trainer.env
    names = []
    if with_stats:
        spec = jax.eval_shape(lambda s, a: env.step_env(jax.random.PRNGKey(0), s, a)[4],
                              env.state_spec(), env.random_actions(jax.random.PRNGKey(0)))
        names = [k for k in spec if k.startswith("ep/")]

    def one(key, p0, p1):
        k0, key = jax.random.split(key)
        state = env.sample_initial_state(k0)

        def step(carry, k):
            state, ret, alive, last, hidden, start = carry
            ka, ke = jax.random.split(k)
            obs = env.observe(state)
            acts, new = [], []
            for i, (p, sl) in enumerate(zip((p0, p1), env.team_slices, strict=True)):
                h, logits = trainer.actors[i].step(p, hidden[i], obs[sl], start)
                acts.append(sample_heads(jax.random.fold_in(ka, i), logits, trainer.dims))
                new.append(h)
            nxt, r, term, trunc, info = env.step_env(ke, state, jnp.concatenate(acts, axis=0))
            ret = ret + r * alive
            ending = alive * (term | trunc).astype(jnp.float32)
            last = {n: last[n] + ending * info[n].astype(jnp.float32) for n in names}
            return (nxt, ret, alive - ending, last, tuple(new), start & False), None

        init = (state, jnp.zeros((2,)), jnp.ones(()), {n: jnp.zeros(()) for n in names},
                _zero_hidden(trainer, ()), jnp.ones((), bool))
        (_, ret, _, last, _, _), _ = jax.lax.scan(step, init,
                                                  jax.random.split(key, env.horizon))
        return (ret, last) if with_stats else ret

    return one


def make_matchup(trainer, episodes: int):
    """A jitted ``f(key, params0, params1) -> (episodes, 2)`` of per-episode team returns.

    ``params0`` and ``params1`` are the two teams' actor parameters with a leading axis of
    length ``episodes``: episode ``e`` is played by the policies ``params*[e]`` (sampled
    actions, the trainer's networks and action heads), from the env's default initial
    distribution to the end of its horizon or termination. Stack the same parameters to play
    one policy pair; gather slots of a pool to play a mixture or a whole payoff matrix.
    """
    one = _episode_fn(trainer)

    def play(key, params0, params1):
        return jax.vmap(one)(jax.random.split(key, episodes), params0, params1)

    return _memo(trainer, ("matchup", episodes), lambda: jax.jit(play))


def play_episode(trainer, actor_params, key, greedy: bool = False, init_state=None):
    """One episode of ``trainer``'s two actors from the default initial distribution, or
    from ``init_state`` (one env state, e.g. a curriculum buffer's) where given.

    Returns ``(states, rewards, infos)``: the states with a leading axis of horizon + 1
    (the start, then the state after every step; held once the episode has ended), team
    rewards (horizon, 2) (zero after the end) and the per-step info dicts (horizon,).
    ``greedy`` takes each head's most likely action instead of sampling.
    """
    from zacl.networks.heads import sample_heads

    env = trainer.env

    def act(k, obs, hidden, start):
        acts, new = [], []
        for i, sl in enumerate(env.team_slices):
            h, logits = trainer.actors[i].step(actor_params[i], hidden[i], obs[sl], start)
            new.append(h)
            if greedy:
                parts = ([logits] if len(trainer.dims) == 1 else
                         jnp.split(logits, np.cumsum(trainer.dims)[:-1], axis=-1))
                a = [jnp.argmax(p, axis=-1) for p in parts]
                acts.append(a[0] if len(a) == 1 else jnp.stack(a, axis=-1))
            else:
                acts.append(sample_heads(jax.random.fold_in(k, i), logits, trainer.dims))
        return jnp.concatenate(acts, axis=0), tuple(new)

    def step(carry, k):
        state, alive, hidden, start = carry
        ka, ke = jax.random.split(k)
        a, hidden = act(ka, env.observe(state), hidden, start)
        nxt, r, term, trunc, info = env.step_env(ke, state, a)
        nxt = jax.tree.map(lambda a, b: jnp.where(alive, a, b), nxt, state)
        r = r * alive
        alive = alive & ~(term | trunc)
        return (nxt, alive, hidden, start & False), (nxt, r, info)

    @jax.jit
    def run(key, init):
        k0, key = jax.random.split(key)
        s0 = env.sample_initial_state(k0) if init is None else init
        init_carry = (s0, jnp.ones((), bool), _zero_hidden(trainer, ()), jnp.ones((), bool))
        _, (states, rewards, infos) = jax.lax.scan(step, init_carry,
                                                   jax.random.split(key, env.horizon))
        states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), s0, states)
        return states, rewards, infos

    return run(key, init_state)


def make_episode_stats(trainer, episodes: int):
    """A jitted ``stats(keys, actor_params) -> dict`` over ``episodes`` episodes per seed
    from the env's default initial distribution, both teams playing their (sampled) policies.

    ``actor_params`` are batched over seeds (leading axis, as in ``TrainState``) and ``keys``
    is one key per seed. Returns per seed the mean over the episodes of each ``ep/...``
    statistic at the episode's last step and ``<team>_return``, the teams' returns. Used to
    detect hide-and-seek phases on the default distribution whatever the training
    curriculum plays (evaluation only: these steps are not training samples).
    """
    one = jax.vmap(_episode_fn(trainer, with_stats=True), in_axes=(0, None, None))

    def one_seed(key, actor_params):
        ret, last = one(jax.random.split(key, episodes), actor_params[0], actor_params[1])
        out = {n: v.mean() for n, v in last.items()}
        for i, name in enumerate(trainer.env.team_names):
            out[f"{name}_return"] = ret[:, i].mean()
        return out

    return _memo(trainer, ("episode stats", episodes), lambda: jax.jit(jax.vmap(one_seed)))
