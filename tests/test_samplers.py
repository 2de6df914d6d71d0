"""The curriculum protocol (zacl.curriculum.samplers) and its four samplers: ZACL's buffer,
uniform, GMM and GoalGAN, on predator-prey; the env hook that maps sampled vectors to valid
states."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl import cli
from zacl.config import ConfigError, TrainConfig, apply_overrides, validate
from zacl.curriculum.samplers import (
    BufferCurriculum,
    GMMCurriculum,
    GoalGANCurriculum,
    NoCurriculum,
    UniformCurriculum,
    make_curriculum,
)
from zacl.envs import make
from zacl.trainer import Trainer

SMALL = ["num_envs=8", "rollout_len=16", "epochs=1", "minibatches=2", "hidden=16",
         "capacity=64", "max_insert=16", "env.horizon=12", "delta=0.3"]
KINDS = {"buffer": BufferCurriculum, "uniform": UniformCurriculum, "gmm": GMMCurriculum,
         "goalgan": GoalGANCurriculum}


def cfg_for(sampler, extra=()):
    return apply_overrides(TrainConfig(algo="zacl"), SMALL + [f"sampler={sampler}", *extra])


@pytest.fixture(scope="module")
def env():
    return make("predator-prey", horizon=12)


@pytest.fixture(scope="module", params=list(KINDS))
def trained(request, env):
    """Five iterations of each sampler: (sampler, trainer, final state, metrics)."""
    tr = Trainer(env, cfg_for(request.param, ["p_exp=1.0"]))
    ts, m = jax.jit(lambda s: tr.iterate_many(s, 5))(tr.init(jax.random.PRNGKey(0)))
    return request.param, tr, ts, jax.tree.map(np.asarray, m)


def test_make_curriculum_picks_the_sampler(env):
    for name, kind in KINDS.items():
        assert type(make_curriculum(env, cfg_for(name).resolved())) is kind
    off = apply_overrides(TrainConfig(algo="mappo"), SMALL).resolved()
    assert type(make_curriculum(env, off)) is NoCurriculum


def test_every_sampler_starts_episodes_after_its_first_update(trained):
    """The mechanism is active at once: with p_exp = 1 every start after the first
    iteration comes from the curriculum (the buffer and models are empty before it)."""
    name, tr, ts, m = trained
    assert np.all(m["starts"][1:] > 0)
    np.testing.assert_array_equal(m["from_buffer"][1:], m["starts"][1:])
    for k, v in m.items():
        assert np.all(np.isfinite(v)), (name, k)
    if name in ("gmm", "goalgan"):
        # the window fills by max_insert per iteration, then rolls over
        np.testing.assert_array_equal(m["buffer/size"], [16, 32, 48, 64, 64])
        np.testing.assert_array_equal(m["buffer/evicted"], [0, 0, 0, 0, 16])


def test_starts_are_valid_states(trained, env):
    name, tr, ts, _ = trained
    starts, used = jax.jit(tr.sample_resets)(jax.random.PRNGKey(3), ts.buffer)
    assert starts.pos.shape == (tr.B, env.num_entities, 2)
    assert bool(np.all(used))
    np.testing.assert_array_equal(np.asarray(starts.t), 0)
    if name == "buffer":  # visited states (an agent may touch another), all from the buffer
        stored = np.asarray(ts.buffer.states.pos)[np.asarray(ts.buffer.valid)]
        for p in np.asarray(starts.pos):
            assert np.any(np.all(np.isclose(stored, p[None]), axis=(1, 2)))
    else:  # generated states are valid spawns
        assert bool(np.all(jax.vmap(env.start_is_clear)(starts)))


def test_p_exp_mixes_with_rho0(env):
    """Each sampler replaces rho_0 starts with probability p_exp."""
    cfg = cfg_for("uniform", ["p_exp=0.3", "num_envs=4000"]).resolved()
    cur = UniformCurriculum(env, cfg)
    _, used = jax.jit(cur.starts)(None, jax.random.PRNGKey(0))
    assert abs(float(np.mean(used)) - 0.3) < 0.03


def test_uniform_starts_cover_what_rho0_never_produces():
    """On the SACL layout rho_0 keeps the predators in the lower-left quarter square and
    starts everyone at rest; uniform starts put them anywhere, moving."""
    env = make("predator-prey-sacl")
    cfg = apply_overrides(TrainConfig(algo="zacl", env="predator-prey-sacl"),
                          ["num_envs=512", "sampler=uniform", "p_exp=1.0"]).resolved()
    starts, _ = jax.jit(UniformCurriculum(env, cfg).starts)(None, jax.random.PRNGKey(0))
    pred = np.asarray(starts.pos[:, :env.cfg.num_predators])
    assert np.mean(np.all(pred > 0, axis=-1)) > 0.15  # upper-right quarter: never in rho_0
    assert np.mean(np.abs(np.asarray(starts.vel[:, :env.num_agents])) > 0) > 0.9


def test_state_from_vector_keeps_valid_vectors_and_repairs_the_rest(env):
    key = jax.random.PRNGKey(0)
    states = jax.vmap(env.sample_uniform_state)(jax.random.split(key, 64))
    vecs = jax.vmap(env.state_vector)(states)
    back = jax.vmap(env.state_from_vector)(jax.random.split(key, 64), vecs)
    np.testing.assert_allclose(np.asarray(jax.vmap(env.state_vector)(back)), np.asarray(vecs),
                               atol=1e-6)
    assert bool(np.all(jax.vmap(env.vector_is_valid)(vecs)))
    # every agent on one spot, far outside the arena, moving too fast
    bad = np.asarray(vecs).copy()
    na, ne = env.num_agents, env.num_entities
    bad[:, : 2 * na] = 5.0
    bad[:, 2 * ne:] = 10.0
    fixed = jax.vmap(env.state_from_vector)(jax.random.split(key, 64), jnp.asarray(bad))
    assert not bool(np.any(jax.vmap(env.vector_is_valid)(jnp.asarray(bad))))
    assert bool(np.all(jax.vmap(env.start_is_clear)(fixed)))
    half = env.cfg.arena_size / 2
    assert float(np.max(np.abs(np.asarray(fixed.pos)))) <= half
    speed = np.linalg.norm(np.asarray(fixed.vel[:, :na]), axis=-1)
    assert np.all(speed <= np.asarray(env._max_speed)[None, :na] + 1e-6)


def _prey_x_critique(env, where):
    """A stand-in for the critics: the ensemble disagrees on states whose prey has x >
    ``where`` and nearly agrees elsewhere (a steep sigmoid: continuous scores, no ties)."""
    from zacl.learner.mappo import Critique

    s = env.sample_initial_state(jax.random.PRNGKey(0))
    moved = s.replace(pos=s.pos.at[env.cfg.num_predators, 0].add(0.1))
    dim = int(np.argmax(np.abs(np.asarray(env.global_state(moved) - env.global_state(s)))))

    def values(i, glob):
        hot = jax.nn.sigmoid(20.0 * (glob[..., dim] - where))
        return jnp.stack([hot, -hot, 0.0 * hot])  # (m = 3, ...): variance 2/3 hot^2

    return Critique(values=values, return_var=lambda i: jnp.float32(1.0))


@pytest.mark.parametrize("sampler", [
    "gmm", pytest.param("goalgan", marks=pytest.mark.slow)])  # goalgan: out of CI for time
def test_model_samplers_propose_where_the_scores_are(env, sampler):
    """Fed uniform states scored high only where the prey has x > 0.2, the GMM and the GAN
    propose such states far more often than the uniform states that trained them."""
    cfg = cfg_for(sampler, ["num_envs=64", "capacity=512", "max_insert=256", "gan_steps=50",
                            "hidden=32"]).resolved()
    cur = make_curriculum(env, cfg)
    crit = _prey_x_critique(env, 0.2)
    prey = env.cfg.num_predators

    @jax.jit
    def step(state, key, it):
        k_v, k_u = jax.random.split(key)
        visited = jax.vmap(env.sample_uniform_state)(jax.random.split(k_v, 4 * 64))
        visited = jax.tree.map(lambda x: x.reshape((4, 64) + x.shape[1:]), visited)
        return cur.update(state, k_u, it, visited, crit)[0]

    state = cur.init(jax.random.PRNGKey(0))
    for it in range(12):
        state = step(state, jax.random.PRNGKey(it + 1), jnp.int32(it))
    vecs = cur.proposals(state["model"], jax.random.PRNGKey(99))
    starts = jax.vmap(env.state_from_vector)(jax.random.split(jax.random.PRNGKey(7), 64), vecs)
    hot = float(np.mean(np.asarray(starts.pos[:, prey, 0]) > 0.2))
    win = state["window"]
    base = float(np.mean(np.asarray(win.states.pos[:, prey, 0])[np.asarray(win.valid)] > 0.2))
    assert base < 0.45  # uniform over the arena: about (0.5 - 0.2) / 1.0 of the states
    assert hot > base + 0.2, (hot, base)


@pytest.mark.parametrize("sets, needle", [
    (["sampler=plr"], "--set sampler"),
    (["sampler=gmm", "prior_states=10"], "--set prior_states"),
    (["gmm_components=0"], "--set gmm_components"),
    (["gan_band_lo=0.9", "gan_band_hi=0.5"], "--set gan_band_lo"),
])
def test_bad_sampler_options_name_the_option(sets, needle):
    with pytest.raises(ConfigError, match=needle.replace("-", r"\-")):
        validate(apply_overrides(TrainConfig(), sets))


def test_an_env_without_state_from_vector_is_refused_for_gmm():
    env = make("grid-pursuit")
    cfg = TrainConfig.for_env("grid-pursuit", "zacl")
    for sampler in ("gmm", "goalgan"):
        with pytest.raises(ConfigError, match="state_from_vector"):
            make_curriculum(env, apply_overrides(cfg, [f"sampler={sampler}"]).resolved())


def test_cli_curriculum_choice_reaches_the_config(tmp_path, capsys, monkeypatch):
    """``zacl train --curriculum uniform`` hands the host loop a run with that sampler (the
    samplers' training is tested above; the host loop here stops before it starts)."""
    import zacl.train

    seen = []

    def stop(run, **kw):
        seen.append(run.cfg)
        raise KeyboardInterrupt

    monkeypatch.setattr(zacl.train, "train", stop)
    rc = cli.main(["train", "predator-prey", "--curriculum", "uniform", "--out",
                   str(tmp_path / "run"), "--steps", "128", "--no-progress", "--no-eval",
                   *[x for s in SMALL for x in ("--set", s)]])
    assert rc == 130 and len(seen) == 1, capsys.readouterr().err
    assert seen[0].curriculum is True and seen[0].sampler == "uniform"


@pytest.mark.slow  # compiles Ramp-Use's vision and a buffer update: ~40 s
def test_drop_solved_keeps_solved_starts_out_of_the_buffer():
    """Ramp-Use with ``drop_solved``: of uniform visited states (some with the seeker inside
    the room), only unsolved ones enter the buffer; without the option solved ones do too
    (so the check can fail). The easy prior's states are not solved."""
    from zacl.learner.mappo import Critique

    env = make("hide-and-seek-ramp-use")
    solved = jax.jit(jax.vmap(env.is_solved))
    easy = jax.vmap(env.easy_initial_state)(jax.random.split(jax.random.PRNGKey(1), 64))
    assert not np.any(np.asarray(solved(easy)))
    visited = jax.vmap(env.sample_uniform_state)(jax.random.split(jax.random.PRNGKey(2), 512))
    share = float(np.mean(np.asarray(solved(visited))))
    assert 0.05 < share < 0.95, share
    visited = jax.tree.map(lambda x: x.reshape((8, 64) + x.shape[1:]), visited)
    crit = Critique(values=lambda i, g: jnp.stack([g[..., 0], -g[..., 0], 0.0 * g[..., 0]]),
                    return_var=lambda i: jnp.float32(1.0))
    stored_solved = {}
    for drop in (True, False):
        cfg = apply_overrides(TrainConfig.for_env(env.name, "zacl"),
                              ["num_envs=64", "capacity=256", "max_insert=256", "delta=0.5",
                               f"drop_solved={str(drop).lower()}"]).resolved()
        cur = make_curriculum(env, cfg)
        update = jax.jit(lambda b, v, c=cur: c.update(b, jax.random.PRNGKey(3), 0, v, crit))
        buf, m = update(cur.init(jax.random.PRNGKey(0)), visited)
        valid = np.asarray(buf.valid)
        assert valid.sum() > 20
        stored_solved[drop] = int(np.asarray(solved(buf.states))[valid].sum())
        if drop:
            assert abs(float(m["buffer/solved_candidates"]) - share) < 1e-6
    assert stored_solved[True] == 0 and stored_solved[False] > 0, stored_solved


def test_drop_solved_needs_the_env_hook_and_the_buffer():
    with pytest.raises(ConfigError, match="is_solved"):
        make_curriculum(make("predator-prey"), apply_overrides(
            TrainConfig(algo="zacl"), ["drop_solved=true"]).resolved())
    with pytest.raises(ConfigError, match="drop_solved"):
        validate(apply_overrides(TrainConfig(algo="zacl"), ["drop_solved=true", "sampler=gmm"]))


def test_the_score_signal_reads_every_slot_of_a_small_buffer_and_a_spread_of_a_large_one():
    from zacl.curriculum.samplers import SIGNAL_STATES, signal_slots

    # predator-prey's buffer (2000) whole: its logged signal is the one over every state
    np.testing.assert_array_equal(np.asarray(signal_slots(2000)), np.arange(2000))
    # hide-and-seek's (10000): every 5th slot, from the highest-scored to the lowest
    big = np.asarray(signal_slots(10000))
    assert len(big) <= SIGNAL_STATES and big[0] == 0 and big[-1] >= 10000 - 5
    np.testing.assert_array_equal(np.diff(big), 5)
