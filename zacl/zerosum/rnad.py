"""R-NaD on the MAPPO learner: PPO on the regularised game's transformed reward.

Regularised Nash Dynamics (Perolat et al. 2022; OpenSpiel's ``algorithms/rnad/rnad.py`` was
the reference for the equations) replaces the game's reward of team ``i`` by

    r_i - eta * log(pi_i(a_i|s) / pi_reg_i(a_i|s)) + eta * log(pi_j(a_j|s) / pi_reg_j(a_j|s))

where ``j`` is the other team and a team's log-probability is the sum over its agents'.
The transformed game stays zero-sum. Learning on it converges to the regularised game's
fixed point; every ``rnad_reg_every`` iterations the regularisation policy is replaced by
the current policy, and the fixed points of that sequence approach a Nash equilibrium.

As in OpenSpiel, the switch is smoothed: over the first half of each interval the log-ratio
is taken against ``alpha * pi_reg + (1 - alpha) * pi_prev_reg`` in log space, with ``alpha``
rising linearly from 0 to 1. Differences from OpenSpiel: PPO with GAE instead of NeuRD with
v-trace (the learner is shared with every other scheme), and the regularisation policy is
the current policy rather than a moving-average target network.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from zacl.networks.heads import logp_heads


def init(actor_params):
    """Both regularisation policies start as the initial policy."""
    return {"reg": actor_params, "prev": actor_params}


def alpha(iteration, every: int):
    """The interpolation weight of the newest regularisation policy at ``iteration``."""
    step = jnp.mod(iteration, every).astype(jnp.float32)
    return jnp.minimum(1.0, 2.0 * step / every)


def initial_carry(actors, team_sizes, B: int):
    """The regularisation policies' memory for ``B`` envs: {"reg", "prev"} per team (empty
    for feed-forward actors)."""
    if not any(a.recurrent for a in actors):
        return ()
    c = tuple(a.initial_carry((B, n)) for a, n in zip(actors, team_sizes, strict=True))
    return {"reg": c, "prev": c}


def reward_terms(owner, ts, obs, actions, logits, carry=(), start=None):
    """The reward-transform terms (B, 2) for one step, given the acting ``logits`` per team,
    and the regularisation policies' new ``carry`` (:func:`initial_carry`; ``start`` (B,)
    marks episode starts, where it is reset). ``owner`` has the teams' actor networks
    (``actors``), action ``dims``, ``env`` and ``cfg`` (a
    :class:`zacl.zerosum.schemes.Scheme`, or the trainer that holds one).

    When the schedule replaces the regularisation policies, their carries move with them
    (:func:`schedule_carry`): the new "prev" continues from the old "reg"'s carry, the new
    "reg" from the acting policies' (the episode is not replayed)."""
    a = alpha(ts.iteration, owner.cfg.rnad_reg_every)
    eta, dims = owner.cfg.rnad_eta, owner.dims
    if start is None:
        start = jnp.zeros(obs.shape[:1], bool)
    log_ratio, new = [], {"reg": [], "prev": []}
    for i, sl in enumerate(owner.env.team_slices):
        act = actions[:, sl]
        cur, _ = logp_heads(logits[i], act, dims)
        lp = {}
        for name in ("reg", "prev"):
            c = carry[name][i] if carry else ()
            c, lo = owner.actors[i].step(ts.rnad[name][i], c, obs[:, sl], start)
            lp[name], _ = logp_heads(lo, act, dims)
            new[name].append(c)
        log_ratio.append(jnp.sum(cur - (a * lp["reg"] + (1.0 - a) * lp["prev"]), axis=-1))
    t0 = -eta * log_ratio[0] + eta * log_ratio[1]
    carry = {k: tuple(v) for k, v in new.items()} if carry else ()
    return jax.lax.stop_gradient(jnp.stack([t0, -t0], axis=-1)), carry


def schedule(state, actor_params, iteration, every: int):
    """After the last iteration of an interval: prev <- reg, reg <- the current policy."""
    do = (iteration + 1) % every == 0
    pick = lambda new, old: jax.tree.map(lambda x, y: jnp.where(do, x, y), new, old)  # noqa: E731
    return {"reg": pick(actor_params, state["reg"]), "prev": pick(state["reg"], state["prev"])}


def schedule_carry(carry, actors_carry, iteration, every: int):
    """The regularisation policies' memory follows :func:`schedule`'s swap: prev takes reg's
    carry (exact: the same network), reg the acting policies' (built by the parameters
    before this iteration's update). ``()`` (feed-forward) stays ``()``."""
    if not carry:
        return carry
    do = (iteration + 1) % every == 0
    pick = lambda new, old: jax.tree.map(lambda x, y: jnp.where(do, x, y), new, old)  # noqa: E731
    return {"reg": pick(actors_carry, carry["reg"]), "prev": pick(carry["reg"], carry["prev"])}
