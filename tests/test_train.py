"""The host loop: run directory, metrics, checkpoints, exact resume, Ctrl-C, several devices."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest

from zacl import checkpoint
from zacl import train as zacl_train
from zacl.config import TrainConfig, apply_overrides
from zacl.train import Run, load_run, train

FAST = ["num_envs=8", "rollout_len=16", "epochs=1", "minibatches=2", "hidden=16",
        "capacity=64", "max_insert=16", "delta=0.3", "iters_per_call=3", "checkpoint_every=1",
        "env.horizon=12"]


def fast_cfg(algo="zacl", extra=()):
    return apply_overrides(TrainConfig(algo=algo), FAST + list(extra))


def params_of(out):
    run = load_run(str(out))
    ts, meta = checkpoint.load(run.path("checkpoint.npz"), run.init_state())
    return ts, meta


@pytest.fixture(scope="module")
def resumed_pair(tmp_path_factory):
    """Run A: 4 iterations, then resumed to 8. Run B: 8 iterations in one go."""
    base = tmp_path_factory.mktemp("resume")
    spi = 8 * 16
    a, b = base / "a", base / "b"
    compiles = []
    real = zacl_train._compile
    zacl_train._COMPILED.clear()
    zacl_train._compile = lambda *x: compiles.append(1) or real(*x)
    try:
        train(Run(fast_cfg(), 2, 4 * spi, str(a)), progress=False, evaluate=False)
        first_half = params_of(a)
        train(load_run(str(a), 8 * spi), resume=True, progress=False, evaluate=False)
        train(Run(fast_cfg(), 2, 8 * spi, str(b)), progress=False, evaluate=False)
    finally:
        zacl_train._compile = real
    return a, b, first_half, len(compiles)


def test_resume_is_exact(resumed_pair):
    a, b, (half, half_meta), _ = resumed_pair
    ts_a, meta_a = params_of(a)
    ts_b, meta_b = params_of(b)
    assert half_meta["iteration"] == 4
    assert meta_a["iteration"] == meta_b["iteration"] == 8
    for x, y in zip(jax.tree.leaves(ts_a), jax.tree.leaves(ts_b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # and training really changed the parameters between the halves
    moved = [not np.array_equal(x, y) for x, y in
             zip(jax.tree.leaves(half.actor_params), jax.tree.leaves(ts_a.actor_params),
                 strict=True)]
    assert any(moved)


def test_runs_of_one_program_compile_it_once_and_mappo_has_no_buffer(resumed_pair, tmp_path,
                                                                     monkeypatch):
    # run A, its resume and run B are one program: compiled once in this process, and the
    # resume above is still exact with the kept executable
    assert resumed_pair[3] == 1
    # another program (MAPPO) is compiled, not taken from the kept ones; its run has no
    # buffer and is evaluated against random play
    compiles = []
    real = zacl_train._compile
    monkeypatch.setattr(zacl_train, "_compile", lambda *x: compiles.append(1) or real(*x))
    s = train(Run(fast_cfg("mappo"), 1, 2 * 8 * 16, str(tmp_path / "m")), progress=False,
              evaluate=True)
    assert len(compiles) == 1
    assert s["algo"] == "mappo"
    assert set(s["eval"]) == {"trained_vs_random", "random_vs_random", "random_vs_trained"}
    rec = json.loads((tmp_path / "m" / "metrics.jsonl").read_text().splitlines()[-1])
    assert rec["buffer_size"] == 0 and rec["from_buffer_frac"] == 0


def test_runs_of_one_configuration_share_their_jitted_functions():
    """Runs that differ only in seed, budget or directory share one Trainer, so the jitted
    functions built from it are traced once per process; another setting gets its own, and
    every run keeps its own seed."""
    a = Run(fast_cfg(), 2, 128, "")
    b = Run(fast_cfg(extra=["seed=5"]), 1, 512, "")
    c = Run(fast_cfg(extra=["hidden=8"]), 2, 128, "")
    assert a.trainer is b.trainer and c.trainer is not a.trainer
    assert (a.cfg.seed, b.cfg.seed) == (0, 5)
    assert a.chunk_fn() is Run(fast_cfg(), 2, 999, "").chunk_fn()
    assert a.chunk_fn() is not b.chunk_fn()  # other shapes (1 seed)

    def first(ts):  # every actor parameter, per seed
        return np.concatenate([np.asarray(x).reshape(len(x), -1)
                               for x in jax.tree.leaves(ts.actor_params)], axis=1)

    pa, pb = first(a.init_state()), first(b.init_state())  # seeds 0, 1 and seed 5
    assert not np.array_equal(pa[0], pa[1]) and not np.array_equal(pa[0], pb[0])
    # the shared Trainer (made with seed 0) gives seed 5 what a Trainer of its own gives
    from zacl.envs import make
    from zacl.trainer import Trainer

    cfg = fast_cfg(extra=["seed=5"])
    own = Trainer(make(cfg.env, **cfg.env_kwargs), cfg)
    assert own is not b.trainer
    ts = jax.jit(own.init)(jax.random.PRNGKey(5))
    assert np.array_equal(first(jax.tree.map(lambda x: x[None], ts))[0], pb[0])


def test_run_directory_contents(resumed_pair):
    a, b, *_ = resumed_pair
    rec = json.loads((b / "config.json").read_text())
    assert rec["config"]["ensemble"] == 3 and rec["config"]["curriculum"] is True
    assert rec["config"]["env_kwargs"] == {"horizon": 12}
    assert rec["seeds"] == 2
    lines = [json.loads(x) for x in (b / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in lines] == [3, 6, 8]
    for r in lines:
        for key in ("env_steps", "sps", "predator_return", "prey_return", "buffer_size",
                    "buffer_mean_score"):
            assert np.isfinite(r[key]), key
        assert r["predator_return"] == pytest.approx(-r["prey_return"])
        assert len(r["per_seed"]["predator_return"]) == 2
        assert 0 < r["buffer_size"] <= 64
    assert lines[-1]["env_steps"] == 8 * 8 * 16
    summary = json.loads((b / "summary.json").read_text())
    assert summary["env_steps"] == 8 * 8 * 16 and summary["wall_s"] > 0
    # the resumed run's log continues where the first part stopped, without duplicates
    its = [json.loads(x)["iteration"] for x in (a / "metrics.jsonl").read_text().splitlines()]
    assert its == sorted(set(its)) and its[-1] == 8


def test_checkpoint_refuses_other_config(resumed_pair, tmp_path):
    a, *_ = resumed_pair
    other = Run(fast_cfg(extra=["hidden=8"]), 2, 100, str(tmp_path / "o"))
    with pytest.raises(ValueError, match="expected|structure"):
        checkpoint.load(os.path.join(a, "checkpoint.npz"), other.init_state())


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_v01_run_directory_loads_with_its_old_env(resumed_pair, tmp_path):
    """A run written by zacl 0.1 (no env_params in config.json, no buffer ages in the
    checkpoint) loads with the env of that time and resumes; a run whose recorded env
    parameters this version cannot rebuild is refused naming the parameter."""
    import shutil

    a, *_ = resumed_pair
    old = tmp_path / "old"
    legacy = ["env.arena_size=1.0", "env.valid_spawns=false", "env.state_velocities=false",
              "ensemble_targets=shared"]
    run01 = Run(fast_cfg(), 2, 2 * 8 * 16, str(old))
    train(run01, progress=False, evaluate=False)
    # what 0.1 wrote: the user's env_kwargs only (here none), no env_params
    rec = json.loads((old / "config.json").read_text())
    assert rec["env_params"]["arena_size"] == 2.0
    # ... and its checkpoint came from the 0.1 env: retrain it with those parameters
    shutil.rmtree(old)
    train(Run(fast_cfg(extra=legacy), 2, 2 * 8 * 16, str(old)), progress=False,
          evaluate=False)
    rec["total_steps"] = 2 * 8 * 16
    del rec["config"]["ensemble_targets"]  # a key 0.1 did not have
    del rec["env_params"]
    (old / "config.json").write_text(json.dumps(rec))
    # a 0.1 checkpoint: the same arrays without the buffer's insertion iterations
    with np.load(old / "checkpoint.npz", allow_pickle=False) as z:
        paths = list(z["__paths__"])
        leaves = {p: z[f"leaf{i:05d}"] for i, p in enumerate(paths)}
        meta = str(z["__meta__"])
    keep = [p for p in paths if not p.endswith(".born")]
    assert len(keep) == len(paths) - 1
    arrays = {f"leaf{i:05d}": leaves[p] for i, p in enumerate(keep)}
    np.savez(old / "checkpoint.npz", __paths__=np.array(keep), __meta__=np.array(meta),
             **arrays)
    run = load_run(str(old))
    assert run.env.cfg.arena_size == 1.0 and not run.env.cfg.valid_spawns
    assert run.env.state_vector_dim == 12
    assert run.cfg.ensemble_targets == "shared"  # what 0.1 did
    assert run.cfg.env_kwargs == {"horizon": 12, "arena_size": 1.0, "valid_spawns": False,
                                  "state_velocities": False}
    # its buffer vectors (12 wide) do not fit a 0.2 env: the rebuilt env is what loads them
    from zacl.train import load_state

    ts, _ = load_state(run)
    assert ts.buffer.vecs.shape[-1] == 12 and np.all(np.asarray(ts.buffer.born) == 0)
    # and it resumes
    train(load_run(str(old), 4 * 8 * 16), resume=True, progress=False, evaluate=False)
    assert json.loads((old / "summary.json").read_text())["env_steps"] == 4 * 8 * 16
    # recorded parameters that differ from what this version builds: one clear refusal
    rec = json.loads((a / "config.json").read_text())
    rec["env_params"]["contact_margin"] = 0.5
    bad = tmp_path / "bad"
    shutil.copytree(a, bad)
    (bad / "config.json").write_text(json.dumps(rec))
    from zacl.train import RunDirError

    with pytest.raises(RunDirError, match="contact_margin"):
        load_run(str(bad))


def test_checkpoint_is_not_pickle(resumed_pair):
    a, *_ = resumed_pair
    with np.load(os.path.join(a, "checkpoint.npz"), allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)


def _run_cli(args, env=None, **kw):
    return subprocess.Popen([sys.executable, "-m", "zacl.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_ctrl_c_writes_checkpoint_and_resumes(tmp_path):
    out = tmp_path / "run"
    sets = [x for s in FAST if not s.startswith("checkpoint_every") for x in ("--set", s)]
    p = _run_cli(["train", "predator-prey", "--steps", "1e6", "--out", str(out),
                  "--no-progress", "--set", "checkpoint_every=100000", *sets])
    metrics = out / "metrics.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and not (metrics.exists() and metrics.read_text().strip()):
        time.sleep(0.5)
    assert metrics.exists(), p.stderr.read() if p.poll() is not None else "no metrics"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "--resume" in err or "--resume" in _
    ts, meta = params_of(out)
    assert meta["iteration"] >= 3
    # the checkpoint resumes
    r = subprocess.run([sys.executable, "-m", "zacl.cli", "train", "--resume", str(out),
                        "--steps", str((meta["iteration"] + 3) * 8 * 16), "--no-progress",
                        "--no-eval"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert params_of(out)[1]["iteration"] == meta["iteration"] + 3


MULTI = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    from zacl.config import TrainConfig, apply_overrides
    from zacl.train import Run
    fast = json.loads(sys.argv[1])
    assert len(jax.devices()) == 2, jax.devices()
    from zacl import checkpoint
    from zacl.train import train
    out = {}
    # one device: the jitted chunk directly
    run = Run(apply_overrides(TrainConfig(), fast + ["devices=1"]), 2, 6 * 8 * 16, "/x")
    ts = run.init_state()
    f = run.chunk_fn()
    ts, _, _ = f(ts, 3)
    ts, _, _ = f(ts, 3)
    out[1] = [np.asarray(x) for x in jax.tree.leaves(ts)]
    # two devices: the whole host loop (several calls of the compiled, sharded chunk)
    run = Run(apply_overrides(TrainConfig(), fast + ["devices=2"]), 2, 6 * 8 * 16, sys.argv[2])
    assert len(run.init_state().actor_params[0]["params"]["Dense_0"]["kernel"]
               .sharding.device_set) == 2
    train(run, progress=False, evaluate=False)
    ts, meta = checkpoint.load(run.path("checkpoint.npz"), run.init_state())
    assert meta["iteration"] == 6, meta
    out[2] = [np.asarray(x) for x in jax.tree.leaves(ts)]
    err = max(float(np.max(np.abs(a.astype(np.float64) - b))) if a.size else 0.0
              for a, b in zip(out[1], out[2]))
    print(json.dumps({"max_abs_diff": err}))
""")


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_two_devices_agree_with_one(tmp_path):
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    r = subprocess.run([sys.executable, "-c", MULTI, json.dumps(FAST), str(tmp_path / "two")],
                       env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    diff = json.loads(r.stdout.strip().splitlines()[-1])["max_abs_diff"]
    assert diff < 1e-4, diff


def test_two_seed_initialisation_returns_for_hide_and_seek_with_three_critics():
    """With jax 0.10 the initial state vmapped over seeds never returned here (64-64 MLPs;
    XLA:CPU, all threads idle); seeds are now initialised one at a time. In a subprocess
    with a time limit, so a hang fails the test instead of stalling the suite."""
    import subprocess
    import sys

    code = ("from zacl.config import TrainConfig, apply_overrides; from zacl.train import Run; "
            "import jax; cfg = apply_overrides(TrainConfig.for_env('hide-and-seek', 'zacl'), "
            "['network=mlp', 'hidden=64,64', 'capacity=100']); "
            "ts = Run(cfg, 2, 10240, '/nonexistent').init_state(); "
            "jax.block_until_ready(ts); print(ts.iteration.shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("(2,)")


def test_cpu_ynnpack_false_compiles_the_training_program_off_ynnpack(tmp_path, monkeypatch,
                                                                     capsys):
    """cpu_ynnpack=false: on the CPU the training chunk is compiled with XLA's fusions kept
    off YNNPACK; true (the default) gives XLA's default program. A run saved before the key
    existed resumes with YNNPACK (LEGACY_DEFAULTS); a jaxlib without the option trains with
    XLA's defaults and says so."""
    import dataclasses

    import jax.numpy as jnp

    cfg = apply_overrides(TrainConfig.for_env("predator-prey", "zacl"), FAST)
    saved = dataclasses.asdict(cfg)
    saved.pop("cpu_ynnpack")
    assert cfg.cpu_ynnpack and TrainConfig.from_dict(saved) == cfg
    texts = {}
    for on in (False, True):
        run = Run(dataclasses.replace(cfg, cpu_ynnpack=on), 1, 8 * 16, str(tmp_path / str(on)))
        shapes = run.state_shapes()
        texts[on] = run.chunk_fn(shapes).lower(shapes, jnp.int32(1)).compile().as_text()
    assert '"__ynn_fusion"' in texts[True] and '"__ynn_fusion"' not in texts[False]
    monkeypatch.setattr(zacl_train, "YNN_OPTION", "xla_no_such_option_zacl")
    monkeypatch.setattr(zacl_train, "_YNN_OFF", [])
    assert zacl_train.ynnpack_off_options() == {}
    assert "does not take the XLA option xla_no_such_option_zacl" in capsys.readouterr().err
