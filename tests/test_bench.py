"""``zacl bench`` on a cheap env: every figure is produced and printed (not a speed test)."""

from __future__ import annotations

import jax
import pytest

from zacl.bench import env_steps_per_second, format_bench, run_bench
from zacl.envs import make


def test_bench_reports_every_figure():
    seen = []
    r = run_bench("rps", quick=True, log=seen.append)
    assert set(r["env_sps"]) == {"64", "1024", "4096"} and all(
        v > 0 for v in r["env_sps"].values())
    for algo in ("mappo", "zacl"):
        t = r["train"][algo]
        assert t["sps"] > 0 and t["compile_s"] > 0 and 0 < t["env_share"]
    text = format_bench(r)
    assert "batch  4096" in text and "zacl / mappo" in text and "1000 envs" in text
    assert any("compiled" in m for m in seen)  # progress while it measures
    # a one-step game has no chunks of 10 steps: said, not silently left out
    assert "recurrent network not timed: mlp_lstm" in text


def test_bench_times_the_recurrent_network():
    from zacl.bench import train_steps_per_second

    r = train_steps_per_second("memory-cue", "mappo", iters=1, repeats=1, network="mlp_lstm",
                               epochs=1)
    assert r["sps"] > 0 and r["steps_per_call"] == 64 * 20


def test_bench_device_split_is_checked():
    env = make("rps")
    with pytest.raises(ValueError, match="cannot be split"):
        env_steps_per_second(env, 64, steps=2, repeats=1, devices=len(jax.devices()) + 1)


def test_bench_splits_the_batch_over_two_host_devices():
    import os
    import subprocess
    import sys

    code = ("import jax; from zacl.envs import make; from zacl.bench import "
            "env_steps_per_second as f; assert len(jax.devices()) == 2; "
            "print(f(make('rps'), 64, steps=4, repeats=1, devices=2))")
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert float(out.stdout.strip().splitlines()[-1]) > 0


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_zacl_bench_exposes_the_cores_and_splits_the_batch():
    import json
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-m", "zacl.cli", "bench", "--env", "rps", "--quick",
                          "--json", "--devices", "2"], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    assert r["env_sps_devices"]["devices"] == 2 and r["env_sps_devices"]["sps"] > 0
    assert len(r["devices"]) == 2


def test_zacl_bench_refuses_zero_devices(capsys):
    from zacl.cli import main

    assert main(["bench", "--env", "rps", "--devices", "0"]) == 2
    assert "--devices" in capsys.readouterr().err


def test_env_benchmark_consumes_every_observation():
    """The raw env benchmark's program depends on every observation of every step, so XLA
    cannot drop their construction: a NaN in one agent's observation reaches its result
    (it did not when only agent 0's first feature was summed)."""
    import jax.numpy as jnp

    from zacl.bench import _env_run

    env = make("predator-prey")

    class Marked(type(env)):
        def observe(self, state):
            return super().observe(state).at[1, 3].set(jnp.nan)

    marked = Marked("predator-prey")
    key = jax.random.PRNGKey(0)
    assert bool(jnp.isfinite(jax.jit(_env_run(env, 4, 2, False))(key)))
    assert bool(jnp.isnan(jax.jit(_env_run(marked, 4, 2, False))(key)))


def test_python_ab_pairs_each_call_with_its_neighbour_of_the_other_interpreter():
    """benchmarks/python_ab.py: the A B B A order, and B's speed over A's per neighbouring
    pair whichever of the two ran first (A's seconds over B's)."""
    import importlib.util
    import os

    path = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "python_ab.py")
    spec = importlib.util.spec_from_file_location("python_ab", path)
    ab = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ab)
    assert ab.order(3) == [0, 1, 1, 0, 0, 1]
    # A takes 2 s and B 1 s in the first round; in the second B 4 s, A 1 s
    seq = [1, 0, 0, 1]
    assert ab.pair_ratios(seq, [1.0, 2.0, 1.0, 4.0]) == [2.0, 0.25]
    assert ab.pair_ratios(ab.order(2), [2.0, 1.0, 1.0, 2.0]) == [2.0, 2.0]


def test_python_ab_take_turns_scales_by_each_sides_steps_and_closes_its_servers():
    """take_turns (python_ab, checkout_ab --servers, vs_jaxmarl --servers): B's speed over A's
    counts each side's own steps per call, the second pair of servers starts with B, and
    every server is closed, also when a call fails."""
    import importlib.util
    import os

    path = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "python_ab.py")
    spec = importlib.util.spec_from_file_location("python_ab", path)
    ab = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ab)
    started, closed = [], []

    class Fake:
        def __init__(self, p, fail=False):
            self.p, self.fail = p, fail
            # A: 100 steps in 1 s; B: 300 steps in 2 s, so B is 1.5x A's speed
            self.info = {"steps_per_call": (100, 300)[p], "jax": "x"}
            started.append(p)

        def time_call(self):
            if self.fail:
                raise RuntimeError("server ended")
            return (1.0, 2.0)[self.p]

        def close(self):
            closed.append(self.p)

    got = ab.take_turns(Fake, rounds=2, pairs=2, label="t")
    assert got["ratios_b_over_a"] == [1.5] * 4
    assert got["median_sps"] == [100.0, 150.0] and got["server_means"] == [1.5, 1.5]
    assert started == [0, 1, 1, 0] and sorted(closed) == [0, 0, 1, 1]
    assert len(got["seconds"][0]) == len(got["seconds"][1]) == 4
    started.clear(), closed.clear()
    with pytest.raises(RuntimeError):
        ab.take_turns(lambda p: Fake(p, fail=p == 1), rounds=1, pairs=1, label="t")
    assert sorted(closed) == [0, 1]
    closed.clear()

    def second_fails_to_start(p):
        if p == 1:
            raise SystemExit("a server ended")
        return Fake(p)

    with pytest.raises(SystemExit):
        ab.take_turns(second_fails_to_start, rounds=1, pairs=1, label="t")
    assert closed == [0]
