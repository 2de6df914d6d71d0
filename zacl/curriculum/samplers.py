"""Curricula over initial states, as one small protocol: where episodes start.

A curriculum is pure functions over its state (a pytree, kept in ``TrainState.buffer``):

- ``init(key)``: the state before training (None if it keeps none);
- ``starts(state, key) -> (states, used)``: one candidate episode start per env (B, ...)
  and whether it came from the curriculum (B,) bool; the learner resets every finished
  episode to its env's candidate;
- ``update(state, key, iteration, visited, critique) -> (state, metrics)``: after the
  iteration's update, from the rollout's states ``visited`` (T, B, ...) and what the
  critics now say (:class:`zacl.learner.mappo.Critique`);
- ``errors``: ``"td"`` / ``"gae"`` when ``update`` needs the critics' per-state errors on
  the rollout from before the update, else None.

Implementations (``--curriculum``):

- ``none`` (:class:`NoCurriculum`): every episode from the env's rho_0;
- ``zacl`` (:class:`BufferCurriculum`): paper Alg. 2, a diversified buffer of visited
  states scored by value disagreement (or |TD| / |GAE|), sampled in proportion to score;
- ``uniform`` (:class:`UniformCurriculum`): uniform over the env's valid state space
  (``env.sample_uniform_state``), the paper's Fig. 7 baseline;
- ``gmm`` (:class:`GMMCurriculum`): ALP-GMM-style, a Gaussian mixture refitted every
  iteration to a window of scored visited states, starts drawn from score-weighted
  components and mapped to valid states by ``env.state_from_vector``;
- ``goalgan`` (:class:`GoalGANCurriculum`): a GoalGAN generator trained on the window's
  states labelled by whether their score lies in an intermediate band.

With every curriculum an episode starts from it with probability ``p_exp`` and from rho_0
otherwise, so the samplers differ only in where their starts come from.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from zacl.config import ConfigError, TrainConfig
from zacl.curriculum import buffer as cbuf
from zacl.curriculum import gmm as cgmm
from zacl.curriculum import goalgan as cgan
from zacl.curriculum import scores as cscores
from zacl.envs.base import TeamEnv, where_batch

SAMPLERS = ("buffer", "uniform", "gmm", "goalgan")


def _flat(tree):
    """(T, B, ...) leaves -> (T * B, ...)."""
    return jax.tree.map(lambda x: x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:]), tree)


# ---- scores from the critics ---------------------------------------------------------------
#: the most stored states the score signal (``buffer/score_dv_corr``, a diagnostic) is
#: measured on: a larger buffer is subsampled, every k-th slot
SIGNAL_STATES = 2048


def team_values(critique, glob):
    """Per team the de-normalised ensemble values (m, ...) of global states ``glob``."""
    return [critique.values(i, glob) for i in range(2)]


def scores_from_values(cfg: TrainConfig, critique, values):
    """ZACL's score from :func:`team_values`: the ensemble's value variance per team (or
    relative to the return scale), combined over teams."""
    per_team = []
    for i in range(2):
        if cfg.score_norm == "relative":
            per_team.append(cscores.relative_variance(values[i], critique.return_var(i)))
        else:
            per_team.append(cscores.ensemble_variance(values[i]))
    return cscores.combine_teams(jnp.stack(per_team), cfg.score_team)


def variance_scores(cfg: TrainConfig, critique, glob):
    """ZACL's score of states with global inputs ``glob`` (..., global_dim): the ensemble's
    value variance per team (or relative to the return scale), combined over teams."""
    return scores_from_values(cfg, critique, team_values(critique, glob))


def signal_slots(capacity: int):
    """The buffer slots :func:`score_signal` is measured on: all of them up to
    :data:`SIGNAL_STATES`, else every k-th (slots are kept in order of score, so that is a
    sample spread over the scores)."""
    return jnp.arange(0, capacity, -(-capacity // SIGNAL_STATES))


def score_signal(cfg: TrainConfig, critique, glob, valid, values=None):
    """How well the score before an update predicts where the update moves the value: the
    rank correlation, over the ``valid`` states, of w(s) under the critics before the update
    (``critique.before``) with |V_new(s) - V_old(s)| (ensemble means, combined over teams
    like the score). ``values``: the new critics' :func:`team_values` of ``glob``, where
    the caller has them already."""
    old = critique.before
    values = team_values(critique, glob) if values is None else values
    old_values = team_values(old, glob)
    w = scores_from_values(cfg, old, old_values)
    dv = cscores.combine_teams(jnp.abs(jnp.stack([v.mean(0) for v in values])
                                       - jnp.stack([v.mean(0) for v in old_values])),
                               cfg.score_team)
    return cscores.rank_correlation(w, dv, valid)


# ---- the protocol ---------------------------------------------------------------------------
class Curriculum:
    """Shared by every curriculum: the env, the resolved config, mixing with rho_0."""

    name = "none"
    errors = None

    def __init__(self, env: TeamEnv, cfg: TrainConfig):
        self.env, self.cfg, self.B = env, cfg, cfg.num_envs

    def init(self, key):
        return None

    def default_starts(self, key):
        return jax.vmap(self.env.sample_initial_state)(jax.random.split(key, self.B))

    def starts(self, state, key):
        k_def, _, _ = jax.random.split(key, 3)
        return self.default_starts(k_def), jnp.zeros((self.B,), bool)

    def update(self, state, key, iteration, visited, critique):
        return state, {}

    def _mix(self, key, proposals, available=True):
        """rho_0 starts, replaced by ``proposals(key)`` w.p. ``p_exp`` where ``available``."""
        k_def, k_prop, k_use = jax.random.split(key, 3)
        default = self.default_starts(k_def)
        use = (jax.random.uniform(k_use, (self.B,)) < self.cfg.p_exp) & available
        return where_batch(use, proposals(k_prop), default), use


class NoCurriculum(Curriculum):
    """Every episode starts from the env's rho_0."""


class BufferCurriculum(Curriculum):
    """ZACL (paper Alg. 2): a buffer of visited states, re-scored by the latest critics every
    iteration, offered the rollout's visited states (distance test, lowest score evicted),
    sampled in proportion to score."""

    name = "zacl"

    def __init__(self, env, cfg):
        super().__init__(env, cfg)
        self.errors = None if cfg.score == "variance" else cfg.score
        if cfg.drop_solved and getattr(env, "is_solved", None) is None:
            raise ConfigError("--set drop_solved", f"{env.name} has no is_solved")

    def init(self, key):
        """An empty buffer, seeded with ``prior_states`` easy states where asked (``key``)."""
        env, cfg = self.env, self.cfg
        example = env.sample_initial_state(jax.random.PRNGKey(0))  # shapes only
        buffer = cbuf.init_buffer(example, env.state_vector_dim, cfg.capacity)
        if cfg.prior_states:
            buffer = self.seed_buffer(buffer, key)
        return buffer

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

    def starts(self, buffer, key):
        """Buffer w.p. p_exp (states in proportion to score), else rho_0."""
        k_def, k_idx, k_use = jax.random.split(key, 3)
        default = self.default_starts(k_def)
        idx = cbuf.sample_indices(buffer, k_idx, self.B, self.cfg.score_floor)
        from_buf = jax.tree.map(lambda x: x[idx], buffer.states)
        use = (jax.random.uniform(k_use, (self.B,)) < self.cfg.p_exp) & (buffer.size > 0)
        return where_batch(use, from_buf, default), use

    def update(self, buf, key, iteration, visited, critique):
        cfg, env = self.cfg, self.env
        vglob = jax.vmap(env.global_state)
        signal = None
        if cfg.score == "variance":
            # the new critics' values of the stored states, for rescoring and the signal
            stored = vglob(buf.states)
            values = team_values(critique, stored)
            if critique.before is not None and cfg.ensemble > 1:
                sl = signal_slots(buf.capacity)
                signal = score_signal(cfg, critique, stored[sl], buf.valid[sl],
                                      [v[:, sl] for v in values])
        cand_states = jax.vmap(env.episode_start)(_flat(visited))
        n = jax.tree.leaves(cand_states)[0].shape[0]  # T * B (all devices' envs)
        cand_vecs = jax.vmap(env.state_vector)(cand_states)
        k_ins, k_def = jax.random.split(key)
        if cfg.score == "variance":
            buf = cbuf.rescore(buf, scores_from_values(cfg, critique, values), cfg.rescore)
            cand_scores = lambda states: variance_scores(cfg, critique, vglob(states))  # noqa: E731
        else:  # TD / GAE scores are properties of a trajectory: stored scores stay stale
            cand_scores = cscores.combine_teams(jnp.stack(critique.errors),
                                                cfg.score_team).reshape(n)
        mask = None
        if cfg.drop_solved:  # VACL-style: a start that is already solved teaches nothing
            mask = ~jax.vmap(env.is_solved)(cand_states)
        size0 = buf.size
        buf, inserted = cbuf.insert(buf, k_ins, cand_states, cand_vecs, cand_scores, cfg.delta,
                                    cfg.max_insert, mask=mask, now=iteration)
        size = jnp.sum(buf.valid.astype(jnp.float32))
        mean_score = jnp.sum(jnp.where(buf.valid, buf.scores, 0.0)) / jnp.maximum(size, 1.0)
        metrics = {"buffer/size": size, "buffer/mean_score": mean_score,
                   "buffer/inserted": inserted.astype(jnp.float32),
                   "buffer/evicted": (size0 + inserted - buf.size).astype(jnp.float32)}
        # Default starts: two independent draws, to score them and to measure how far the
        # stored states lie from rho_0's (buffer/rho0_dist).
        k_a, k_b = jax.random.split(k_def)
        fresh = self.default_starts(k_a)
        fresh2 = self.default_starts(k_b)
        diag = cbuf.diagnostics(buf, iteration, cfg.score_floor,
                                jax.vmap(env.state_vector)(fresh),
                                jax.vmap(env.state_vector)(fresh2))
        metrics.update({f"buffer/{k}": v for k, v in diag.items()})
        if signal is not None:
            metrics["buffer/score_dv_corr"] = signal
        if mask is not None:
            metrics["buffer/solved_candidates"] = 1.0 - jnp.mean(mask.astype(jnp.float32))
        if cfg.score == "variance":
            # The same score on fresh draws from rho_0, for comparison with the buffer's.
            default = jnp.mean(variance_scores(cfg, critique, vglob(fresh)))
            metrics["buffer/default_mean_score"] = default
            metrics["buffer/score_ratio"] = mean_score / jnp.maximum(default, 1e-12)
        return buf, metrics


class UniformCurriculum(Curriculum):
    """Starts uniform over the env's valid state space (``env.sample_uniform_state``), not
    rho_0; keeps no state."""

    name = "uniform"

    def __init__(self, env, cfg):
        super().__init__(env, cfg)
        if getattr(env, "sample_uniform_state", None) is None:
            raise ConfigError("--curriculum uniform", f"{env.name} has no sample_uniform_state")

    def starts(self, state, key):
        return self._mix(key, lambda k: jax.vmap(self.env.sample_uniform_state)(
            jax.random.split(k, self.B)))


class _WindowCurriculum(Curriculum):
    """A model of where to start (GMM, GAN) fitted to a window of scored visited states.

    The window is a :class:`zacl.curriculum.buffer.StateBuffer` of ``capacity`` slots used
    as a FIFO ring: every iteration ``max_insert`` states drawn uniformly from the rollout
    overwrite the oldest, and every stored score is recomputed with the latest critics
    (``score = variance``; TD / GAE keep the score of the rollout they came from). Proposals
    are state vectors, mapped to valid env states by ``env.state_from_vector``.
    """

    def __init__(self, env, cfg):
        super().__init__(env, cfg)
        if getattr(env, "state_from_vector", None) is None:
            raise ConfigError(f"--curriculum {self.name}", f"{env.name} has no "
                              "state_from_vector to map sampled vectors to valid states")
        self.errors = None if cfg.score == "variance" else cfg.score

    def init_window(self):
        example = self.env.sample_initial_state(jax.random.PRNGKey(0))  # shapes only
        return cbuf.init_buffer(example, self.env.state_vector_dim, self.cfg.capacity)

    def update_window(self, win, key, iteration, visited, critique):
        """Rescore the window, then overwrite its oldest ``max_insert`` slots with states
        drawn from the rollout."""
        cfg, env = self.cfg, self.env
        vglob = jax.vmap(env.global_state)
        states = jax.vmap(env.episode_start)(_flat(visited))
        n = jax.tree.leaves(states)[0].shape[0]
        c = min(cfg.max_insert, n, win.capacity)
        pick = jax.random.choice(key, n, (c,), replace=False)
        cand = jax.tree.map(lambda x: x[pick], states)
        if cfg.score == "variance":
            win = win.replace(scores=jnp.where(
                win.valid, variance_scores(cfg, critique, vglob(win.states)), -jnp.inf))
            cand_scores = variance_scores(cfg, critique, vglob(cand))
        else:
            cand_scores = cscores.combine_teams(jnp.stack(critique.errors),
                                                cfg.score_team).reshape(n)[pick]
        slots = (iteration * c + jnp.arange(c)) % win.capacity
        evicted = jnp.sum(win.valid[slots].astype(jnp.float32))  # overwritten stored states
        win = win.replace(
            states=jax.tree.map(lambda s, x: s.at[slots].set(x), win.states, cand),
            vecs=win.vecs.at[slots].set(jax.vmap(env.state_vector)(cand)),
            scores=win.scores.at[slots].set(cand_scores),
            valid=win.valid.at[slots].set(True),
            born=win.born.at[slots].set(iteration))
        size = jnp.sum(win.valid.astype(jnp.float32))
        mean = jnp.sum(jnp.where(win.valid, win.scores, 0.0)) / jnp.maximum(size, 1.0)
        return win, {"buffer/size": size, "buffer/mean_score": mean,
                     "buffer/inserted": jnp.float32(c), "buffer/evicted": evicted}

    def proposals(self, model, key):  # pragma: no cover - abstract
        raise NotImplementedError

    def starts(self, state, key):
        def propose(k):
            k_vec, k_map = jax.random.split(k)
            vecs = self.proposals(state["model"], k_vec)
            return jax.vmap(self.env.state_from_vector)(jax.random.split(k_map, self.B), vecs)

        return self._mix(key, propose, state["fitted"])

    def valid_share(self, key, model):
        """Share of proposals whose projection needed no repair (``env.vector_is_valid``)."""
        ok = getattr(self.env, "vector_is_valid", None)
        if ok is None:
            return {}
        vecs = self.proposals(model, key)
        return {"buffer/proposal_valid": jnp.mean(jax.vmap(ok)(vecs).astype(jnp.float32))}


class GMMCurriculum(_WindowCurriculum):
    """ALP-GMM-style (Portelas et al. 2020): a diagonal Gaussian mixture of
    ``gmm_components`` components fitted by EM (warm-started, ``gmm_iters`` iterations) to
    the window's state vectors, weighted by score; a start picks a component in proportion
    to its mean score (plus ``gmm_uniform`` spread over all components) and samples it."""

    name = "gmm"

    def init(self, key):
        d, k = self.env.state_vector_dim, self.cfg.gmm_components
        model = cgmm.GMM(log_weights=jnp.full((k,), -jnp.log(k), jnp.float32),
                         means=jnp.zeros((k, d), jnp.float32),
                         variances=jnp.ones((k, d), jnp.float32),
                         comp_scores=jnp.zeros((k,), jnp.float32))
        return {"window": self.init_window(), "model": model, "fitted": jnp.zeros((), bool)}

    def proposals(self, model, key):
        return cgmm.sample(key, model, self.B, self.cfg.gmm_uniform)

    def update(self, state, key, iteration, visited, critique):
        cfg = self.cfg
        k_win, k_fit, k_val = jax.random.split(key, 3)
        win, metrics = self.update_window(state["window"], k_win, iteration, visited, critique)
        w = jnp.where(win.valid, jnp.maximum(win.scores, 0.0) + cfg.score_floor, 0.0)
        model = jax.lax.cond(  # the first fit from scratch, later ones warm-started
            state["fitted"],
            lambda: cgmm.fit(k_fit, win.vecs, cfg.gmm_components, cfg.gmm_iters, w, win.valid,
                             init=state["model"]),
            lambda: cgmm.fit(k_fit, win.vecs, cfg.gmm_components, 4 * cfg.gmm_iters, w,
                             win.valid))
        model = cgmm.with_scores(model, win.vecs, win.scores, win.valid)
        probs = cgmm.component_probs(model, cfg.gmm_uniform)
        metrics["buffer/gmm_top_share"] = jnp.max(probs)
        metrics["buffer/gmm_loglik"] = cgmm.mean_log_prob(model, win.vecs, w, win.valid)
        metrics.update(self.valid_share(k_val, model))
        return {"window": win, "model": model, "fitted": jnp.ones((), bool)}, metrics


class GoalGANCurriculum(_WindowCurriculum):
    """GoalGAN-style (Florensa et al. 2018): each iteration the LSGAN trains ``gan_steps``
    steps on the window's states, labelled positive where their score lies between the
    ``gan_band_lo`` and ``gan_band_hi`` quantiles of the window's scores; starts are the
    generator's samples."""

    name = "goalgan"

    def init(self, key):
        gan = cgan.init_gan(key, self.env.state_vector_dim, hidden=tuple(self.cfg.hidden))
        return {"window": self.init_window(), "model": gan, "fitted": jnp.zeros((), bool)}

    def proposals(self, model, key):
        return cgan.sample(model, key, self.B)

    def update(self, state, key, iteration, visited, critique):
        cfg = self.cfg
        k_win, k_gan, k_val = jax.random.split(key, 3)
        win, metrics = self.update_window(state["window"], k_win, iteration, visited, critique)
        lo, hi = cgan.band_from_quantiles(win.scores, win.valid, cfg.gan_band_lo,
                                           cfg.gan_band_hi)
        labels = cgan.label_intermediate(win.scores, lo, hi)
        gan = cgan.set_scale(state["model"], win.vecs, win.valid)
        gan, m = cgan.train(gan, k_gan, win.vecs, labels, win.valid, cfg.gan_steps,
                            min(256, cfg.capacity))
        metrics.update({f"buffer/gan_{k}": v[-1] for k, v in m.items()})
        metrics.update(self.valid_share(k_val, gan))
        return {"window": win, "model": gan, "fitted": jnp.ones((), bool)}, metrics


def make_curriculum(env: TeamEnv, cfg: TrainConfig) -> Curriculum:
    """The curriculum of a resolved ``cfg``: none, or its ``sampler``."""
    if not cfg.curriculum:
        return NoCurriculum(env, cfg)
    kinds = {"buffer": BufferCurriculum, "uniform": UniformCurriculum, "gmm": GMMCurriculum,
             "goalgan": GoalGANCurriculum}
    return kinds[cfg.sampler](env, cfg)
