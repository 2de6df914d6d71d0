"""Runs that cannot be corrupted: the run-directory lock, NaN detection, signals for the
whole run, config fingerprints, one-line errors, memory estimate, exact resume after kill -9.

Real processes where it matters (locks, signals, kill -9), each with a time limit."""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from test_train import FAST, fast_cfg

from zacl import checkpoint, cli
from zacl.train import Interrupted, Run, load_run, train

SPI = 8 * 16  # env steps per iteration of FAST
# a hang fails the test instead of stalling CI (pytest-timeout; subprocesses have their own)
pytestmark = pytest.mark.timeout(900)


def sets(extra=()):
    return [x for s in [*FAST, *extra] for x in ("--set", s)]


def leaves(out):
    run = load_run(str(out))
    ts, meta = checkpoint.load(run.path("checkpoint.npz"), run.state_shapes())
    return [np.asarray(x) for x in jax.tree.leaves(ts)], meta


def records(out):
    """metrics.jsonl, strictly (a bare NaN is an error), without the timing fields."""
    def no_nan(c):
        raise ValueError(f"not JSON: {c}")

    rows = [json.loads(x, parse_constant=no_nan)
            for x in (out / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k not in ("wall_s", "sps")} for r in rows]


def one_line_error(capsys, code, rc, *needles):
    err = capsys.readouterr().err.strip()
    assert rc == code, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


@pytest.fixture(scope="module")
def done_run(tmp_path_factory):
    """A finished 4-iteration run (1 seed) with its summary."""
    out = tmp_path_factory.mktemp("rel") / "done"
    train(Run(fast_cfg(), 1, 4 * SPI, str(out)), progress=False, evaluate=True)
    return out


def copy_run(src, dst):
    shutil.copytree(src, dst)
    return dst


# ---- config fingerprints and edited files --------------------------------------------------
def test_checkpoint_of_another_config_with_the_same_shapes_is_refused(done_run, tmp_path,
                                                                      capsys):
    for key, value, name in (("env_kwargs", {"horizon": 12, "catch_reward": "count"},
                              "env.catch_reward"), ("lr", 1e-3, "lr")):
        d = copy_run(done_run, tmp_path / name)
        rec = json.loads((d / "config.json").read_text())
        rec["config"][key] = value
        if key == "env_kwargs":  # edited consistently, as a newer config.json would read
            rec["env_params"]["catch_reward"] = "count"
        (d / "config.json").write_text(json.dumps(rec))
        rc = cli.main(["train", "--resume", str(d), "--steps", str(6 * SPI), "--no-progress"])
        one_line_error(capsys, 2, rc, "another config", name)


@pytest.mark.parametrize("edit", [("config", "hidden", [8]), ("run", "seeds", 0),
                                  ("run", "seeds", 2), ("config", "lr", "abc"),
                                  ("config", "num_obstacles", None), ("run", "seeds", "x")])
def test_edited_config_json_is_one_line(done_run, tmp_path, capsys, edit):
    where, key, value = edit
    d = copy_run(done_run, tmp_path / "d")
    rec = json.loads((d / "config.json").read_text())
    if key == "num_obstacles":  # another env shape
        rec["config"]["env_kwargs"] = {"horizon": 12, "num_obstacles": 1}
        rec["env_params"]["num_obstacles"] = 1
    elif where == "config":
        rec["config"][key] = value
    else:
        rec[key] = value
    (d / "config.json").write_text(json.dumps(rec))
    rc = cli.main(["train", "--resume", str(d), "--steps", str(6 * SPI), "--no-progress"])
    one_line_error(capsys, 2, rc)


def test_damaged_checkpoint_is_one_line(done_run, tmp_path, capsys):
    d = copy_run(done_run, tmp_path / "d")
    path = d / "checkpoint.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    rc = cli.main(["train", "--resume", str(d), "--steps", str(6 * SPI), "--no-progress"])
    err = one_line_error(capsys, 2, rc, "checkpoint.npz")
    assert "pickle" not in err
    path.write_bytes(os.urandom(4000))
    rc = cli.main(["train", "--resume", str(d), "--steps", str(6 * SPI), "--no-progress"])
    assert "pickle" not in one_line_error(capsys, 2, rc, "checkpoint.npz")


# ---- unwritable places, full disks ---------------------------------------------------------
def test_unwritable_out_is_one_line(tmp_path, capsys):
    afile = tmp_path / "a-file"
    afile.write_text("x")
    for out in ("/proc/zacl-run", str(afile / "run")):
        rc = cli.main(["train", "predator-prey", "--out", out, "--steps", str(2 * SPI),
                       "--no-progress", "--no-eval", *sets()])
        one_line_error(capsys, 2, rc, out)


def test_disk_full_during_a_checkpoint_keeps_the_previous_one(tmp_path, capsys, monkeypatch):
    calls = {"n": 0}
    real = np.savez

    def savez(*a, **k):
        calls["n"] += 1
        if calls["n"] > 1:  # the iteration-0 checkpoint is written, the next is not
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(*a, **k)

    monkeypatch.setattr(checkpoint.np, "savez", savez)
    out = tmp_path / "full"
    rc = cli.main(["train", "predator-prey", "--out", str(out), "--steps", str(4 * SPI),
                   "--no-progress", "--no-eval", *sets()])
    one_line_error(capsys, 2, rc, "No space left on device", "previous checkpoint is kept")
    monkeypatch.setattr(checkpoint.np, "savez", real)
    assert leaves(out)[1]["iteration"] == 0
    assert not [n for n in os.listdir(out) if n.startswith(".ckpt-")]


# ---- NaN ----------------------------------------------------------------------------------
def test_nan_stops_the_run_keeping_a_good_checkpoint(tmp_path, capsys):
    out = tmp_path / "nan"
    rc = cli.main(["train", "predator-prey", "--out", str(out), "--steps", str(30 * SPI),
                   "--no-progress", *sets(["lr=1e9", "checkpoint_every=2"])])
    err = capsys.readouterr().err.strip()
    assert rc == 3, err
    assert "diverged at iteration" in err and "Traceback" not in err, err
    run = load_run(str(out))
    ts, meta = checkpoint.load(run.path("checkpoint.npz"), run.state_shapes())
    params = jax.tree.leaves((ts.actor_params, ts.critic_params, ts.actor_opt, ts.critic_opt))
    assert all(np.isfinite(np.asarray(a)).all() for a in params if a.dtype.kind == "f")
    rows = records(out)  # strict JSON
    assert rows[-1]["nonfinite"] and rows[-1]["iteration"] > meta["iteration"]
    assert not (out / "summary.json").exists()


def test_env_parameter_that_is_not_finite_is_refused(tmp_path, capsys):
    rc = cli.main(["train", "predator-prey", "--out", str(tmp_path / "x"), "--no-progress",
                   "--set", "env.arena_size=nan"])
    one_line_error(capsys, 2, rc, "env.arena_size")
    assert not (tmp_path / "x").exists()


# ---- stranded directories, temp files, the end of a run -----------------------------------
def test_directory_with_only_its_config_resumes_from_iteration_zero(done_run, tmp_path,
                                                                     capsys):
    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(done_run / "config.json", d / "config.json")
    (d / ".ckpt-leftover.npz").write_bytes(b"x")
    (d / "metrics.jsonl.tmp").write_text("x")
    rc = cli.main(["train", "--resume", str(d), "--no-progress", "--no-eval"])
    assert rc == 0, capsys.readouterr().err
    assert "starting from iteration 0" in capsys.readouterr().out
    a, meta = leaves(d)
    b, _ = leaves(done_run)
    assert meta["iteration"] == 4
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not (d / ".ckpt-leftover.npz").exists() and not (d / "metrics.jsonl.tmp").exists()


def test_missing_summary_is_completed_by_resume(done_run, tmp_path, capsys):
    d = copy_run(done_run, tmp_path / "d")
    (d / "summary.json").unlink()
    rc = cli.main(["train", "--resume", str(d), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((d / "summary.json").read_text())
    assert summary["iterations"] == 4 and "trained_vs_random" in summary["eval"]
    rc = cli.main(["train", "--resume", str(d), "--no-progress"])
    assert rc == 0 and "nothing to do" in capsys.readouterr().out


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_signal_during_the_final_evaluation(tmp_path, monkeypatch):
    """A signal in the evaluation stops it; the run is checkpointed at its end and
    --resume writes the evaluation and summary."""
    from zacl.evaluation import play

    real = play.versus_random

    def versus_random(*a, **k):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*a, **k)

    monkeypatch.setattr(play, "versus_random", versus_random)
    out = tmp_path / "sig"
    run = Run(fast_cfg(), 2, 2 * SPI, str(out))
    with pytest.raises(Interrupted) as e:
        train(run, progress=False, evaluate=True)
    assert e.value.exit_code == 143 and e.value.checkpointed
    assert not (out / "summary.json").exists() and leaves(out)[1]["iteration"] == 2
    monkeypatch.setattr(play, "versus_random", real)
    s = train(load_run(str(out)), resume=True, progress=False, evaluate=True)
    assert s["iterations"] == 2 and len(s["eval"]["trained_vs_random"]["per_seed"]) == 2


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_deleted_metrics_log_is_reported_on_resume(done_run, tmp_path, capsys):
    d = copy_run(done_run, tmp_path / "d")
    (d / "metrics.jsonl").unlink()
    rc = cli.main(["train", "--resume", str(d), "--steps", str(5 * SPI), "--no-progress",
                   "--no-eval"])
    assert rc == 0
    assert "metrics.jsonl is missing" in capsys.readouterr().out
    assert [r["iteration"] for r in records(d)] == [5]


# ---- memory ---------------------------------------------------------------------------------
def test_too_many_seeds_are_refused_up_front(tmp_path, capsys):
    t0 = time.perf_counter()
    rc = cli.main(["train", "predator-prey", "--out", str(tmp_path / "m"), "--seeds",
                   "1000000", "--no-progress"])
    one_line_error(capsys, 2, rc, "--seeds", "GiB")
    assert time.perf_counter() - t0 < 60  # before initialising or compiling anything
    assert not (tmp_path / "m" / "checkpoint.npz").exists()


def test_memory_estimate_uses_the_compiled_update(tmp_path, capsys, monkeypatch):
    """With room for the state but not for the update's buffers, the compiled check says
    so (the estimate is not a constant: halve the room and the run is refused)."""
    import zacl.train as t

    run = Run(fast_cfg(), 1, 2 * SPI, str(tmp_path / "probe"))
    state = t._state_bytes(run.state_shapes())
    monkeypatch.setattr(t, "available_memory", lambda: 3 * state + 1)
    rc = cli.main(["train", "predator-prey", "--out", str(tmp_path / "m"), "--steps",
                   str(2 * SPI), "--no-progress", "--no-eval", *sets()])
    one_line_error(capsys, 2, rc, "compiled update")


# ---- real processes: the lock, SIGTERM, a second Ctrl-C, kill -9 ------------------------------
def _start(args):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "zacl.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(pred, p, timeout=240, poll=0.2):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if pred():
            return
        if p.poll() is not None:
            raise AssertionError(f"exited {p.returncode}: {p.stderr.read()[-2000:]}")
        time.sleep(poll)
    p.kill()
    raise AssertionError("timed out")


def _lines(path):
    return len(path.read_text().splitlines()) if path.exists() else 0


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_lock_sigterm_and_a_second_signal(tmp_path):
    out = tmp_path / "run"
    p = _start(["train", "predator-prey", "--out", str(out), "--steps", "1e7", "--no-progress",
                *sets(["checkpoint_every=100000"])])
    metrics = out / "metrics.jsonl"
    _wait_for(lambda: _lines(metrics) >= 1, p)
    # a second process, new or resuming, is refused naming the holder
    for args in (["train", "predator-prey", "--out", str(out), "--no-progress", *sets()],
                 ["train", "--resume", str(out), "--no-progress"]):
        r = subprocess.run([sys.executable, "-m", "zacl.cli", *args], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert f"PID {p.pid}" in r.stderr and "Traceback" not in r.stderr, r.stderr
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143, err
    _, meta = leaves(out)
    assert meta["iteration"] >= 3
    # resume, then two SIGINTs: the second stops at once, the last checkpoint stays readable
    p = _start(["train", "--resume", str(out), "--no-progress"])
    n = _lines(metrics)
    _wait_for(lambda: _lines(metrics) > n, p)
    p.send_signal(signal.SIGINT)
    time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    assert leaves(out)[1]["iteration"] >= meta["iteration"]


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_kill_9_then_resume_is_bit_identical(tmp_path):
    """Checkpoints by wall time cut the jitted calls short; a kill -9 after some of them and a
    resume give the parameters and log records of an uninterrupted run."""
    iters = 200
    extra = ["iters_per_call=5", "checkpoint_every=100000", "checkpoint_minutes=0.0005"]
    ref = tmp_path / "ref"
    train(Run(fast_cfg(extra=extra[:2]), 2, iters * SPI, str(ref)), progress=False,
          evaluate=False)
    out = tmp_path / "killed"
    p = _start(["train", "predator-prey", "--out", str(out), "--seeds", "2", "--steps",
                str(iters * SPI), "--no-progress", "--no-eval", *sets(extra)])

    def mid_record_checkpoint():
        try:
            meta = checkpoint.read_meta(str(out / "checkpoint.npz"))
        except Exception:  # noqa: BLE001 - not written yet
            return False
        return meta["iteration"] >= 2 and meta.get("pending") is not None

    _wait_for(mid_record_checkpoint, p, poll=0.01)
    p.kill()
    p.wait(timeout=60)
    done = checkpoint.read_meta(str(out / "checkpoint.npz"))["iteration"]
    assert 0 < done < iters
    train(load_run(str(out)), resume=True, progress=False, evaluate=False)
    a, meta = leaves(out)
    b, _ = leaves(ref)
    assert meta["iteration"] == iters
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert records(out) == records(ref)
    assert [r["iteration"] for r in records(out)] == list(range(5, iters + 1, 5))
    assert math.isclose(meta["env_steps"], iters * SPI)


def test_debug_variable_shows_the_traceback(done_run, tmp_path, capsys, monkeypatch):
    d = copy_run(done_run, tmp_path / "d")
    (d / "checkpoint.npz").write_bytes(b"not a checkpoint")
    args = ["train", "--resume", str(d), "--steps", str(6 * SPI), "--no-progress"]
    assert cli.main(args) == 2
    assert "Traceback" not in capsys.readouterr().err
    monkeypatch.setenv("ZACL_DEBUG", "1")
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("zacl train: error:")
