"""One seed over several devices (``--set devices=N --set shard=envs``): each device rolls out
its share of the envs and the update averages gradients and batch statistics over them.

Checked in a subprocess with two host devices (XLA's device count is fixed when JAX starts):

- the data-parallel PPO update on a rollout split over two devices equals the one-device
  update on the whole rollout (full-batch minibatches, so only float summation order can
  differ): the gradients, value normaliser and advantage normalisation are those of the
  whole batch;
- the critics' values that the curriculum asks for (stored states, candidates) are shared
  out over the devices and gathered, and equal the one-device values;
- after training iterations every leaf that should be the same on all devices (networks,
  optimisers, normalisers, the curriculum's buffer, the iteration) is bit-identical on
  both, while the envs' states differ between the devices' shares;
- a best response (one team frozen, played from a pool) runs the same way;
- the host loop trains, checkpoints and resumes exactly with it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from zacl.config import ConfigError, TrainConfig, apply_overrides
from zacl.trainer import Trainer

FAST = ["num_envs=8", "rollout_len=16", "epochs=1", "minibatches=1", "hidden=16",
        "capacity=64", "max_insert=16", "delta=0.3", "iters_per_call=3", "checkpoint_every=1",
        "env.horizon=12"]

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    from jax.sharding import Mesh, PartitionSpec as P
    from zacl.config import TrainConfig, apply_overrides
    from zacl.envs import make
    from zacl.train import Run, train, load_run, load_state
    from zacl.trainer import Trainer
    assert len(jax.devices()) == 2, jax.devices()
    fast, out_dir = json.loads(sys.argv[1]), sys.argv[2]
    res = {}

    # 1. the sharded update equals the one-device update on the whole rollout
    one_cfg = apply_overrides(TrainConfig(algo="zacl"), fast)
    two_cfg = apply_overrides(TrainConfig(algo="zacl"), fast + ["devices=2", "shard=envs"])
    env = make(one_cfg.env, **one_cfg.env_kwargs)
    one, two = Trainer(env, one_cfg), Trainer(env, two_cfg)
    assert two.learner.B == 4 and two.B == 8
    ts = one.init(jax.random.PRNGKey(3))
    for _ in range(2):  # moved networks and normalisers, a non-trivial rollout
        ts, _ = jax.jit(one.iterate)(ts)
    _, traj, _ = jax.jit(one.rollout)(ts, jax.random.PRNGKey(5))
    key = jax.random.PRNGKey(7)
    ref, ref_m, _ = jax.jit(one.learner.update)(ts, traj, key)
    mesh = Mesh(np.array(jax.devices()), ("envs",))
    env_fields = ("env_state", "obs", "ep_return", "fresh")
    ts_spec = ts.replace(**{f: jax.tree.map(lambda _: P("envs"), getattr(ts, f))
                            for f in env_fields})
    ts_spec = jax.tree.map(lambda x: x if isinstance(x, P) else P(), ts_spec,
                           is_leaf=lambda x: isinstance(x, P))
    traj_spec = jax.tree.map(lambda _: P(None, "envs"), traj)
    upd = jax.shard_map(lambda s, t, k: two.learner.update(s, t, k)[:2], mesh=mesh,
                        in_specs=(ts_spec, traj_spec, P()), out_specs=(ts_spec, P()),
                        check_vma=False)
    got, got_m = jax.jit(upd)(ts, traj, key)
    learned = lambda s: (s.actor_params, s.critic_params, s.actor_opt, s.critic_opt, s.vnorm)
    diffs = [float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b))))
             for a, b in zip(jax.tree.leaves(learned(ref)), jax.tree.leaves(learned(got)))]
    moved = [float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b))))
             for a, b in zip(jax.tree.leaves(ts.actor_params), jax.tree.leaves(ref.actor_params))]
    res["update_max_diff"] = max(diffs)
    res["update_moved"] = max(moved)
    res["loss_diff"] = abs(float(ref_m["predator/value_loss"])
                           - float(got_m["predator/value_loss"]))

    # 1b. the critics' values for the curriculum, shared out over the devices, equal the
    # one-device values (every device gets all of them); a batch too small is done whole
    states = jax.vmap(env.sample_initial_state)(jax.random.split(key, 256))
    glob = jax.vmap(env.global_state)(states)
    ref_v = jax.jit(lambda s, g: one.learner.critique(s).values(0, g))(ts, glob)
    spread = jax.shard_map(lambda s, g: two.learner.critique(s).values(0, g), mesh=mesh,
                           in_specs=(P(), P()), out_specs=P(), check_vma=False)
    got_v = jax.jit(spread)(ts, glob)
    res["spread_shape_same"] = ref_v.shape == got_v.shape == (one.cfg.ensemble, 256)
    res["spread_values_diff"] = float(np.max(np.abs(np.asarray(ref_v) - np.asarray(got_v))))
    res["spread_gathers"] = "all_gather" in str(jax.make_jaxpr(spread)(ts, glob))
    res["small_whole"] = "all_gather" not in str(jax.make_jaxpr(spread)(ts, glob[:10]))

    # 2. after iterations of the sharded chunk, the shared leaves are the same on both devices
    run = Run(apply_overrides(TrainConfig(algo="zacl"), fast + ["devices=2", "shard=envs",
                                                               "minibatches=2"]), 2, 10**6, "/x")
    s = run.init_state()
    assert s.env_state.pos.sharding.spec == P(None, "envs"), s.env_state.pos.sharding
    f = run.chunk_fn()
    s, metrics, done = f(s, 3)
    assert int(done) == 3
    shared, split_differs = [], []
    for name in ("actor_params", "critic_params", "actor_opt", "critic_opt", "vnorm",
                 "buffer", "iteration", "key"):
        for x in jax.tree.leaves(getattr(s, name)):
            a, b = (np.asarray(sh.data) for sh in x.addressable_shards)
            shared.append(bool(np.array_equal(a, b)))
    a, b = (np.asarray(sh.data) for sh in s.env_state.pos.addressable_shards)
    res["shared_same"] = all(shared)
    res["n_shared"] = len(shared)
    res["env_halves_differ"] = not np.array_equal(a, b)
    res["buffer_size"] = float(np.asarray(metrics["buffer/size"])[0, -1])
    res["episodes"] = float(np.asarray(metrics["episodes"])[0].sum())

    # 2b. a best response (the prey frozen, played from a pool) splits its envs the same way
    run = Run(apply_overrides(TrainConfig(algo="mappo"), fast + ["devices=2", "shard=envs",
                                                                "groups=2"]),
              1, 10**6, "/x", frozen=(1, 1))
    s = run.init_state()
    s, metrics, done = run.chunk_fn()(s, 2)
    same = [bool(np.array_equal(*(np.asarray(sh.data) for sh in x.addressable_shards)))
            for x in jax.tree.leaves((s.actor_params, s.critic_params, s.pools))]
    res["frozen_shared_same"] = all(same) and int(done) == 2
    res["frozen_prey_unchanged"] = all(
        np.array_equal(np.asarray(a), np.asarray(b)) for a, b in
        zip(jax.tree.leaves(s.actor_params[1]), jax.tree.leaves(run.init_state().actor_params[1])))

    # 3. the host loop: 4 iterations, resumed to 8, equals 8 in one go
    spi = 8 * 16
    cfg = apply_overrides(TrainConfig(algo="zacl"), fast + ["devices=2", "shard=envs"])
    train(Run(cfg, 1, 4 * spi, out_dir + "/a"), progress=False, evaluate=False)
    train(load_run(out_dir + "/a", 8 * spi), resume=True, progress=False, evaluate=False)
    train(Run(cfg, 1, 8 * spi, out_dir + "/b"), progress=False, evaluate=False)
    ta, ma = load_state(load_run(out_dir + "/a"))
    tb, mb = load_state(load_run(out_dir + "/b"))
    assert ma["iteration"] == mb["iteration"] == 8
    res["resume_exact"] = all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in
                              zip(jax.tree.leaves(ta), jax.tree.leaves(tb)))
    print(json.dumps(res))
""")


def test_one_seed_over_two_devices(tmp_path):
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    r = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(FAST), str(tmp_path)],
                       env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["update_moved"] > 1e-4, res  # the update did something to compare
    assert res["update_max_diff"] < 1e-5, res
    assert res["loss_diff"] < 1e-5, res
    assert res["spread_shape_same"] and res["spread_gathers"] and res["small_whole"], res
    assert res["spread_values_diff"] < 1e-6, res
    assert res["shared_same"] and res["n_shared"] > 20, res
    assert res["env_halves_differ"], res
    assert res["buffer_size"] > 0 and res["episodes"] > 0, res
    assert res["resume_exact"], res
    assert res["frozen_shared_same"] and res["frozen_prey_unchanged"], res


HANG = textwrap.dedent("""
    import jax
    from zacl.config import TrainConfig
    from zacl.train import Run
    cfg = TrainConfig.for_env("predator-prey", "zacl", devices=2, shard="envs")
    jax.block_until_ready(Run(cfg, 1, 10**6, "").init_state())
    print("initialised")
""")


def test_two_device_initialisation_with_paper_networks_returns():
    """The paper's 64-64 networks with 3 critics per team, initialised on two devices at
    once: with the critic members' orthogonal initialisers vmapped (batched QR on the
    shared intra-op thread pool) this never returned on the 2-core VM (two processes, each
    stuck in its first initialisation; after the fix 8 of 8 returned in 11-17 s). In a
    subprocess with a time limit, so a hang fails the test instead of stalling the
    suite."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    try:
        r = subprocess.run([sys.executable, "-c", HANG], env=env, capture_output=True,
                           text=True, timeout=300)
    except subprocess.TimeoutExpired:
        pytest.fail("two-device initialisation did not return in 300 s (init deadlock)")
    assert r.returncode == 0 and "initialised" in r.stdout, r.stderr[-3000:]


@pytest.mark.parametrize("algo", ["fsp", "pfsp", "psro"])
def test_shard_envs_refuses_pool_schemes(algo):
    from zacl.envs import make

    cfg = apply_overrides(TrainConfig(algo=algo), FAST + ["devices=2", "shard=envs"])
    with pytest.raises(ConfigError, match="shard"):
        Trainer(make(cfg.env, **cfg.env_kwargs), cfg)


def test_shard_envs_needs_envs_divisible_by_devices():
    from zacl.envs import make

    cfg = apply_overrides(TrainConfig(), FAST + ["num_envs=9", "devices=2", "shard=envs"])
    with pytest.raises(ConfigError, match="num_envs"):
        Trainer(make(cfg.env, **cfg.env_kwargs), cfg)


def test_shard_must_be_seeds_or_envs():
    from zacl.config import validate

    with pytest.raises(ConfigError, match="shard"):
        validate(apply_overrides(TrainConfig(), ["shard=batch"]))


OTHERS = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    from jax.sharding import Mesh, PartitionSpec as P
    from zacl.config import TrainConfig, apply_overrides
    from zacl.envs import make
    from zacl.train import Run
    from zacl.trainer import Trainer
    assert len(jax.devices()) == 2, jax.devices()
    fast, cases = json.loads(sys.argv[1]), json.loads(sys.argv[2])
    out = {}
    for name, (env_name, algo, extra) in cases.items():
        over = fast + extra
        one_cfg = apply_overrides(TrainConfig(algo=algo, env=env_name), over)
        two_cfg = apply_overrides(TrainConfig(algo=algo, env=env_name),
                                  over + ["devices=2", "shard=envs"])
        env = make(one_cfg.env, **one_cfg.env_kwargs)
        one, two = Trainer(env, one_cfg), Trainer(env, two_cfg)
        ts = one.init(jax.random.PRNGKey(3))
        for _ in range(2):
            ts, _ = jax.jit(one.iterate)(ts)
        _, traj, _ = jax.jit(one.rollout)(ts, jax.random.PRNGKey(5))
        key = jax.random.PRNGKey(7)
        ref = jax.jit(one.learner.update)(ts, traj, key)[0]
        mesh = Mesh(np.array(jax.devices()), ("envs",))
        env_fields = ("env_state", "obs", "ep_return", "fresh")
        spec = ts.replace(**{f: jax.tree.map(lambda _: P("envs"), getattr(ts, f))
                             for f in env_fields})
        spec = spec.replace(hidden={k: jax.tree.map(lambda _, k=k: P() if k == "opp"
                                                    else P("envs"), v)
                                    for k, v in ts.hidden.items()})
        spec = jax.tree.map(lambda x: x if isinstance(x, P) else P(), spec,
                            is_leaf=lambda x: isinstance(x, P))
        tspec = jax.tree.map(lambda _: P(None, "envs"), traj)
        upd = jax.shard_map(lambda s, t, k: two.learner.update(s, t, k)[0], mesh=mesh,
                            in_specs=(spec, tspec, P()), out_specs=spec, check_vma=False)
        got = jax.jit(upd)(ts, traj, key)
        learned = lambda s: (s.actor_params, s.critic_params, s.vnorm)
        diff = max(float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b))))
                   for a, b in zip(jax.tree.leaves(learned(ref)), jax.tree.leaves(learned(got))))
        moved = max(float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b))))
                    for a, b in zip(jax.tree.leaves(ts.actor_params),
                                    jax.tree.leaves(ref.actor_params)))
        # the host loop's chunk trains with it, the shared leaves the same on both devices
        run = Run(two_cfg, 1, 10**6, "/x")
        s, metrics, done = run.chunk_fn()(run.init_state(), 2)
        same = [bool(np.array_equal(*(np.asarray(sh.data) for sh in x.addressable_shards)))
                for x in jax.tree.leaves((s.actor_params, s.critic_params, s.vnorm,
                                          s.buffer, s.iteration))]
        finite = all(bool(np.all(np.isfinite(np.asarray(v)))) for v in metrics.values())
        out[name] = {"diff": diff, "moved": moved, "same": all(same), "n": len(same),
                     "done": int(done), "finite": finite}
    print(json.dumps(out))
""")

#: name -> (env, algo, overrides) for the data-parallel path beyond feed-forward ZACL on
#: predator-prey: recurrent actors (chunks split by env), R-NaD (its reward carry is
#: per env), hide-and-seek (another state and the MLP encoders)
OTHER_CASES = {
    "lstm": ("predator-prey", "zacl", ["network=mlp_lstm", "chunk_len=8"]),
    "rnad": ("predator-prey", "rnad", ["rnad_reg_every=2"]),
    "hns": ("hide-and-seek", "zacl", []),
}


@pytest.mark.slow
def test_shard_envs_with_recurrent_rnad_and_hide_and_seek():
    """Slow (15 compilations, 10-15 min on the 2-core VM): run with ``-m slow``. Measured:
    the update differs from the one-device update by at most 3e-8 in every case."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    r = subprocess.run([sys.executable, "-c", OTHERS, json.dumps(FAST), json.dumps(OTHER_CASES)],
                       env=env, capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for name, got in res.items():
        assert got["moved"] > 1e-4, (name, got)
        assert got["diff"] < 1e-5, (name, got)
        assert got["same"] and got["n"] > 10, (name, got)
        assert got["done"] == 2 and got["finite"], (name, got)


# ---- the default split of `zacl train` over every core ----------------------------------

def test_auto_devices_splits_seeds_then_envs_then_stays_on_one():
    from zacl.train import auto_devices

    zacl = TrainConfig(algo="zacl", num_envs=100)
    cfg, why = auto_devices(zacl, seeds=2, available=2)  # whole seeds per device
    assert (cfg.devices, cfg.shard) == (2, "seeds") and "1 seed(s) each" in why
    cfg, why = auto_devices(zacl, seeds=3, available=2)  # 3 seeds do not split: the envs do
    assert (cfg.devices, cfg.shard) == (2, "envs") and "100 envs" in why
    cfg, _ = auto_devices(zacl, seeds=1, available=8)  # the most devices that divide 100
    assert (cfg.devices, cfg.shard) == (5, "envs")
    cfg, _ = auto_devices(zacl, seeds=4, available=8)
    assert (cfg.devices, cfg.shard) == (4, "seeds")
    for algo in ("fsp", "pfsp", "psro"):  # pool schemes: only whole seeds
        assert auto_devices(TrainConfig(algo=algo), seeds=1, available=2) == (
            TrainConfig(algo=algo), None)
        assert auto_devices(TrainConfig(algo=algo), seeds=2, available=2)[0].shard == "seeds"
    assert auto_devices(TrainConfig(algo="rnad", num_envs=100), 1, 2)[0].shard == "envs"
    assert auto_devices(zacl, seeds=1, available=1) == (zacl, None)  # one device
    assert auto_devices(TrainConfig(num_envs=7), seeds=1, available=2)[1] is None  # prime
    set_by_user = TrainConfig(devices=2, shard="envs")
    assert auto_devices(set_by_user, seeds=2, available=4) == (set_by_user, None)


def _cli(args, devices, tmp_path, timeout=900):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["ZACL_DEVICES"] = devices
    return subprocess.run([sys.executable, "-m", "zacl.cli", *args], env=env,
                          capture_output=True, text=True, timeout=timeout, cwd=tmp_path)


def test_zacl_train_spreads_one_seed_over_the_cores_by_default_and_resumes_on_them(tmp_path):
    """What a user on a 2-core machine gets from plain ``zacl train`` (ZACL_DEVICES=2
    stands for the core count, so the test does not depend on the machine): the cores
    exposed as host devices without XLA_FLAGS, one seed's envs split over them, a line
    that says so, and a resume (here with ZACL_DEVICES=1) that runs on the devices the
    run was made with."""
    out = tmp_path / "run"
    tiny = ["num_envs=8", "rollout_len=4", "epochs=1", "minibatches=1", "hidden=8",
            "iters_per_call=3", "capacity=16", "max_insert=4"]  # a matrix game: fast to compile
    sets = [a for kv in tiny for a in ("--set", kv)]
    r = _cli(["train", "rps", "--steps", str(8 * 4 * 3), "--out", str(out), "--no-progress",
              "--no-eval", *sets], "2", tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "zacl train: 2 devices, each seed's 8 envs split over them" in r.stdout
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert (cfg["devices"], cfg["shard"]) == (2, "envs")
    r = _cli(["train", "--resume", str(out), "--steps", str(8 * 4 * 6), "--no-progress",
              "--no-eval"], "1", tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["iterations"] == 6


def test_zacl_devices_must_be_a_count_or_auto(tmp_path):
    r = _cli(["train", "rps", "--steps", "100", "--out", str(tmp_path / "x")], "two", tmp_path,
             timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "zacl train: error: ZACL_DEVICES: must be a whole number >= 1 or auto, got 'two'"]
    assert not (tmp_path / "x").exists()


PSRO = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    from zacl.config import TrainConfig
    from zacl.train import Run, train, load_state, load_run
    assert len(jax.devices()) == 2, jax.devices()
    out = sys.argv[1]
    for d in (1, 2):
        cfg = TrainConfig(env="biased-rps", algo="psro", num_envs=20, groups=2,
                          psro_population=2, psro_eval_episodes=20, hidden=(16,),
                          epochs=1, minibatches=1, iters_per_call=2, devices=d)
        train(Run(cfg, 2, 20 * 50 * 4 + 2 * 4 * 20 * 50, f"{out}/{d}"), progress=False,
              evaluate=False, log=lambda *a: None)
    (a, _), (b, _) = (load_state(load_run(f"{out}/{d}")) for d in (1, 2))
    f = lambda x: np.asarray(x, dtype=np.float64)
    print(json.dumps({"max_diff": max(float(np.max(np.abs(f(x) - f(y)), initial=0.0))
                                      for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b))),
                      "generations": int(np.asarray(a.extra_steps).min() > 0)}))
""")


def test_psro_with_seeds_over_two_devices_matches_one_device(tmp_path):
    """PSRO's generation end (payoff matrix, meta-game solve) runs on the host between
    compiled calls; its state used to come back unsharded, so the next call refused it
    (``--set devices=2`` with PSRO crashed at the first generation)."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    r = subprocess.run([sys.executable, "-c", PSRO, str(tmp_path)], env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["generations"] and res["max_diff"] < 1e-5, res
