"""Zero-sum training schemes: who plays whom, in which environments, and what is learnt.

A :class:`Scheme` owns everything that differs between self-play, FSP, PFSP, PSRO, R-NaD
and an exploitability run, so the learner (:mod:`zacl.learner.mappo`) needs to know none
of them:

- the **layout**: the ``num_envs`` environments form static blocks. In self-play
  (``selfplay``, ``zacl``, ``mappo``, ``rnad``) both teams' latest policies play every
  environment and learn from all of it. With opponent pools (``fsp``, ``pfsp``, ``psro``)
  the first half of the environments trains team 0's latest policy against team 1's pool
  and the second half trains team 1 against team 0's pool; each half is split into
  ``groups`` groups that draw one opponent each per rollout. An exploitability run freezes
  one team: every environment trains the other team's latest policy against the frozen
  team's pool (a single policy or a mixture). A team learns only from the environments in
  which its latest policy plays (``lat[i]``); its pool plays ``opp[i]``.
- the **pools** (:mod:`zacl.zerosum.pool`), opponent sampling and their parameters;
- the **reward transform** (R-NaD, :mod:`zacl.zerosum.rnad`): logged returns are always
  the game's;
- the **end-of-iteration step**: PFSP win rates, FSP/PFSP snapshots, R-NaD's
  regularisation schedule. PSRO's generations end on the host (:mod:`zacl.zerosum.psro`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from zacl.config import SCHEMES, ConfigError, TrainConfig
from zacl.envs.base import TeamEnv
from zacl.zerosum import pool as zpool
from zacl.zerosum import rnad as zrnad


class Scheme:
    """The scheme of ``cfg.algo`` over ``B = cfg.num_envs`` environments; ``frozen = (team,
    capacity)`` makes an exploitability run. ``actors`` are the teams' actor networks (R-NaD
    evaluates its regularisation policies with them)."""

    def __init__(self, env: TeamEnv, cfg: TrainConfig, actors, dims,
                 frozen: tuple[int, int] | None = None):
        self.env, self.cfg, self.actors, self.dims = env, cfg, actors, dims
        self.name = SCHEMES[cfg.algo]
        self.frozen = frozen
        self.rnad = cfg.algo == "rnad"
        self._layout(cfg.num_envs)

    def _layout(self, B: int):
        """Static env blocks: per team the slice its latest policy plays (``lat``, or None)
        and the slice its pool plays (``opp``, or None) in ``ngroups`` groups."""
        cfg = self.cfg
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
        elif self.name in ("fsp", "pfsp", "psro"):
            if B % (2 * cfg.groups):
                raise ConfigError("--set groups", f"{cfg.algo} splits num_envs = {B} into 2 x "
                                  f"groups = {2 * cfg.groups} equal groups; it does not divide")
            h = B // 2
            self.lat = [slice(0, h), slice(h, B)]
            self.opp = [slice(h, B), slice(0, h)]
            self.ngroups = [cfg.groups, cfg.groups]
            mode = {"fsp": "uniform", "pfsp": "pfsp", "psro": "weights"}[self.name]
            cap = cfg.pool_size if self.name != "psro" else cfg.psro_population + 1
            self.pool_mode, self.pool_cap = [mode, mode], [cap, cap]
            if self.name == "pfsp" and self.env.reward_bounds is None:
                raise ConfigError("--algo pfsp", f"{self.env.name} declares no reward_bounds, "
                                  "which PFSP needs to map returns to win rates")
        else:
            self.lat = [slice(0, B), slice(0, B)]
        self.learning = tuple(i for i in range(2) if self.lat[i] is not None)
        n_team = {self.lat[i].stop - self.lat[i].start for i in self.learning}
        if len(n_team) != 1:  # pragma: no cover - every layout above is balanced
            raise ValueError("learning teams must see equally many environments")
        #: environments per learning team
        self.envs_per_team = n_team.pop()

    # ---- state ----------------------------------------------------------------------------
    def init(self, actor_params) -> dict:
        """The scheme's part of the training state: ``pools``, ``rnad`` and ``payoff``."""
        return {
            "pools": tuple(zpool.init_pool(actor_params[i], self.pool_cap[i])
                           if self.pool_mode[i] else None for i in range(2)),
            "rnad": zrnad.init(actor_params) if self.rnad else None,
            "payoff": (jnp.zeros((self.pool_cap[0],) * 2, jnp.float32)
                       if self.name == "psro" and self.frozen is None else None),
        }

    # ---- matchmaking ----------------------------------------------------------------------
    def sample_opponents(self, ts, key):
        """Per team with a pool: the slots (ngroups,) its pool block plays this rollout."""
        idx = []
        for i in range(2):
            if self.pool_mode[i] is None:
                idx.append(None)
                continue
            idx.append(zpool.sample(ts.pools[i], jax.random.fold_in(key, i), self.ngroups[i],
                                    self.pool_mode[i], self.cfg.pfsp_uniform))
        return idx

    def opponent_memory(self, ts, opp_idx):
        """``ts`` with the carries of recurrent pool policies zeroed in every group whose
        drawn slot differs from the last rollout's: a newly drawn opponent does not inherit
        another policy's memory. The last slots live in ``hidden["opp"]`` (recurrent
        pools only; nothing changes for feed-forward actors)."""
        teams = [i for i in range(2) if opp_idx[i] is not None and self.actors[i].recurrent]
        if not teams:
            return ts
        hidden = dict(ts.hidden)
        last = list(hidden.get("opp", (None, None)))
        actors = list(hidden["actors"])
        for i in teams:
            prev = last[i] if last[i] is not None else jnp.full_like(opp_idx[i], -1)
            changed = opp_idx[i] != prev  # (ngroups,)
            blk, g = self.opp[i], self.ngroups[i]
            mask = jnp.zeros((ts.fresh.shape[0],), bool).at[blk].set(
                jnp.repeat(changed, (blk.stop - blk.start) // g))
            actors[i] = jax.tree.map(
                lambda x, mask=mask: jnp.where(mask.reshape((-1,) + (1,) * (x.ndim - 1)),
                                               0.0, x), actors[i])
            last[i] = opp_idx[i]
        hidden["actors"], hidden["opp"] = tuple(actors), tuple(last)
        return ts.replace(hidden=hidden)

    def initial_opp_memory(self):
        """``hidden["opp"]``'s initial value: per team with a recurrent pool the slots of the
        "last" rollout, -1 (none yet)."""
        return tuple(jnp.full((self.ngroups[i],), -1, jnp.int32)
                     if self.pool_mode[i] is not None and self.actors[i].recurrent else None
                     for i in range(2))

    def opponent_params(self, ts, opp_idx):
        """Per team the stacked parameters (ngroups, ...) of the drawn pool slots, or None."""
        return tuple(None if opp_idx[i] is None else zpool.gather(ts.pools[i], opp_idx[i])
                     for i in range(2))

    def reward_fn(self, ts):
        """``f(obs, actions, logits, carry, start) -> ((B, 2), carry)`` added to the game's
        reward for learning (R-NaD's transform), or None. ``carry``: the memory of the
        regularisation policies when they are recurrent (:meth:`reward_carry`)."""
        if not self.rnad:
            return None
        return lambda obs, actions, logits, carry, start: zrnad.reward_terms(
            self, ts, obs, actions, logits, carry, start)

    def reward_carry(self, B: int):
        """The reward transform's initial carry for ``B`` envs: R-NaD's regularisation
        policies' (``()`` for feed-forward actors or without R-NaD)."""
        if not self.rnad:
            return ()
        return zrnad.initial_carry(self.actors, self.env.team_sizes, B)

    # ---- end of an iteration --------------------------------------------------------------
    def win_rate(self, team: int, returns):
        """PFSP's win rate of ``team`` from its mean episodic return: the return's position in
        the team's possible range, ``horizon * reward_bounds`` (0 = worst, 1 = best)."""
        lo, hi = self.env.reward_bounds
        span = max((hi - lo) * self.env.horizon, 1e-12)
        r0 = returns if team == 0 else -returns  # as team 0's return
        x0 = (r0 - lo * self.env.horizon) / span
        return jnp.clip(x0 if team == 0 else 1.0 - x0, 0.0, 1.0)

    def step(self, ts, opp_idx, stats):
        """End of an iteration: PFSP win rates, FSP/PFSP snapshots, R-NaD's schedule."""
        cfg, metrics = self.cfg, {}
        pools = list(ts.pools)
        for i in range(2):
            if pools[i] is None or self.frozen is not None:
                continue
            j, g, blk = 1 - i, self.ngroups[i], self.opp[i]
            if self.name == "pfsp":
                ret = stats["ret_env"][blk, j].reshape(g, -1).sum(1)
                eps = stats["eps_env"][blk].reshape(g, -1).sum(1)
                x = self.win_rate(j, ret / jnp.maximum(eps, 1.0))
                pools[i] = zpool.update_winrate(pools[i], opp_idx[i], x, cfg.winrate_rate,
                                                mask=eps > 0)
            if self.name in ("fsp", "pfsp"):
                do = (ts.iteration + 1) % cfg.snapshot_every == 0
                key = (None if cfg.pool_kind == "ring" else
                       jax.random.fold_in(jax.random.fold_in(ts.key, 7), i))
                pools[i] = zpool.add(pools[i], ts.actor_params[i], do, key)
            metrics[f"pool/{self.env.team_names[i]}_size"] = pools[i].size.astype(jnp.float32)
        ts = ts.replace(pools=tuple(pools))
        if self.rnad:
            hidden = dict(ts.hidden, reward=zrnad.schedule_carry(
                ts.hidden["reward"], ts.hidden["actors"], ts.iteration, cfg.rnad_reg_every))
            ts = ts.replace(rnad=zrnad.schedule(ts.rnad, ts.actor_params, ts.iteration,
                                                cfg.rnad_reg_every), hidden=hidden)
        return ts, metrics
