"""zacl's MAPPO and ZACL against JaxMARL's IPPO on simple_tag, side by side, interleaved.

    python benchmarks/vs_jaxmarl.py --jaxmarl-src PATH [--rounds 3] [--venv DIR]

PATH is a checkout of https://github.com/FLAIROx/JaxMARL (or its file
``baselines/IPPO/ippo_ff_mpe.py``); nothing of it is copied into zacl. The script makes its
own venv (default ``~/.cache/zacl-vs-jaxmarl/venv``) with ``jaxmarl[algs]==0.2.0`` and the
jax that zacl runs on, so JaxMARL's older pins never touch zacl's environment.

Matched settings (issue 14): 100 envs x 80 steps per iteration, 4 epochs, 2 minibatches,
64-64 tanh MLPs, lr 5e-4, one seed, 10 iterations per compiled call, the best of 3 calls
after a warm-up call (compile time apart). JaxMARL's script is run as shipped but for two
things it cannot run without: simple_tag's agents see observations of two sizes (16 and
14), which its ``batchify`` cannot stack, so they are zero-padded to 16; and its per-update
``io_callback`` to wandb is dropped (it deadlocks inside vmap/jit on the CPU, and logs
nothing we time). Each figure comes from a fresh process; the methods take turns, round
after round, so a change in the machine's load falls on all of them. Run it on a quiet
machine. Not part of CI.

``--servers [--ways zacl2,mappo2] --rounds 8 [--pairs 2]`` (``--rounds`` defaults to 3, the
fresh-process mode's; pass more): fresh processes, one figure
each, spread widely on the 2-core VM (29k-41k for the same ZACL way, process after
process), so this mode keeps one server process per side, compiled once, and times one call
of each in turn, A B B A (``benchmarks/python_ab.py``'s method, JaxMARL's IPPO as A and one
of zacl's ways as B, ``--rounds`` pairs of calls per pair of servers). It prints each way's
speed over IPPO's, the mean of the pairs' ratios with its 95% bootstrap interval, and the
target as met (the interval above it), not met (below) or tied.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

JAXMARL = "jaxmarl[algs]==0.2.0"
ENVS, STEPS, ITERS, REPEATS = 100, 80, 10, 3
IPPO_CONFIG = {  # ippo_ff_mpe.yaml's keys, at the matched settings
    "ENV_NAME": "MPE_simple_tag_v3", "ENV_KWARGS": {}, "NUM_ENVS": ENVS, "NUM_STEPS": STEPS,
    "TOTAL_TIMESTEPS": ENVS * STEPS * ITERS, "UPDATE_EPOCHS": 4, "NUM_MINIBATCHES": 2,
    "LR": 5e-4, "GAMMA": 0.99, "GAE_LAMBDA": 0.95, "CLIP_EPS": 0.2, "ENT_COEF": 0.01,
    "VF_COEF": 0.5, "MAX_GRAD_NORM": 0.5, "ACTIVATION": "tanh", "ANNEAL_LR": False,
    "SEED": 0, "NUM_SEEDS": 1,
}
ZACL_WAYS = {  # label: (algo, --set overrides)
    "zacl MAPPO": ("mappo", {}),
    "zacl ZACL": ("zacl", {}),
    "zacl MAPPO, envs over 2 devices": ("mappo", {"devices": 2, "shard": "envs"}),
    "zacl ZACL, envs over 2 devices": ("zacl", {"devices": 2, "shard": "envs"}),
}  # "envs over 2 devices" is what plain `zacl train` does with one seed on 2 cores


def _best(fn, state, repeats: int):
    """The fastest of ``repeats`` calls of ``fn`` (each blocked on), in seconds."""
    import jax

    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(state))
        best = min(best, time.perf_counter() - t)
    return best


def worker_ippo(src: Path) -> dict:
    """JaxMARL's IPPO-FF (its ``make_train``) at the matched settings, in JaxMARL's venv."""
    import jax

    compiled, key, compile_s = _ippo(src)
    jax.block_until_ready(compiled(key))  # warm-up, as zacl's
    dt = _best(compiled, key, REPEATS)
    return {"sps": ENVS * STEPS * ITERS / dt, "compile_s": compile_s, "jax": jax.__version__}


def serve_ippo(src: Path) -> None:
    """``--servers``' JaxMARL side: IPPO-FF compiled once at the matched settings, then one
    timed call (a whole ``ITERS``-iteration training from the same key) per request
    (``python_ab.serve_calls``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from python_ab import serve_calls

    train, key, compile_s = _ippo(src)
    serve_calls(lambda k: (k, train(k)), key, {"compile_s": compile_s,
                                               "steps_per_call": ENVS * STEPS * ITERS})


def _ippo(src: Path):
    """``(compiled train, key, compile seconds)``: JaxMARL's IPPO-FF at the matched settings,
    with simple_tag's observations padded and the logging callback dropped."""
    import importlib.util

    os.environ.setdefault("WANDB_MODE", "disabled")
    import jax
    import jax.experimental
    import jax.numpy as jnp

    jax.experimental.io_callback = lambda *a, **k: None  # the dropped logging callback
    spec = importlib.util.spec_from_file_location("jaxmarl_ippo_ff_mpe", src)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)

    def batchify_padded(x: dict, agent_list, num_actors):
        width = max(x[a].shape[-1] for a in agent_list)
        rows = [jnp.pad(x[a], [(0, 0)] * (x[a].ndim - 1) + [(0, width - x[a].shape[-1])])
                for a in agent_list]
        return jnp.stack(rows).reshape((num_actors, -1))

    mod.batchify = batchify_padded
    train = jax.jit(mod.make_train(dict(IPPO_CONFIG)))
    key = jax.random.PRNGKey(0)
    t = time.perf_counter()
    compiled = train.lower(key).compile()
    return compiled, key, time.perf_counter() - t


def worker_zacl(algo: str, overrides: dict) -> dict:
    """zacl's training chunk at the matched settings (``zacl bench``'s timing)."""
    if overrides.get("devices"):
        from zacl.bench import expose_host_devices

        expose_host_devices(int(overrides["devices"]))
    import jax

    from zacl.bench import train_steps_per_second

    r = train_steps_per_second("predator-prey", algo, ITERS, REPEATS, num_envs=ENVS,
                               rollout_len=STEPS, epochs=4, minibatches=2, hidden=(64, 64),
                               lr=5e-4, **overrides)
    return {"sps": r["sps"], "compile_s": r["compile_s"], "jax": jax.__version__}


def _venv(path: Path) -> Path:
    """JaxMARL's venv, made on first use with the jax version this process runs."""
    py = path / "bin" / "python"
    if py.exists():
        return py
    import jax

    print(f"making {path} with {JAXMARL} and jax=={jax.__version__} (once) ...", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    subprocess.run([str(py), "-m", "pip", "install", "-q", JAXMARL, f"jax=={jax.__version__}",
                    f"jaxlib=={jax.__version__}"], check=True)
    return py


def _measure(cmd: list[str]) -> dict:
    """One figure from a fresh process (its last stdout line is the JSON result)."""
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)  # each worker sets its own device count
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed (exit {p.returncode}):\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jaxmarl-src", type=Path,
                    help="JaxMARL checkout, or its baselines/IPPO/ippo_ff_mpe.py")
    ap.add_argument("--venv", type=Path,
                    default=Path.home() / ".cache" / "zacl-vs-jaxmarl" / "venv")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", type=Path, help="also write every figure here")
    ap.add_argument("--servers", action="store_true",
                    help="one server process per side, calls taking turns (see above)")
    ap.add_argument("--ways", default="zacl2,mappo2",
                    help="with --servers: zacl's ways against JaxMARL (python_ab's names: "
                    "zacl, mappo, zacl2, mappo2)")
    ap.add_argument("--pairs", type=int, default=2,
                    help="with --servers: pairs of servers per way, one after the other")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--serve", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.serve == "ippo":
        serve_ippo(a.jaxmarl_src)
        return
    if a.worker == "ippo":
        print(json.dumps(worker_ippo(a.jaxmarl_src)))
        return
    if a.worker:
        algo, over = ZACL_WAYS[a.worker]
        print(json.dumps(worker_zacl(algo, over)))
        return
    if a.rounds < 1 or a.pairs < 1:
        ap.error("--rounds and --pairs must be at least 1")
    if a.jaxmarl_src is None:
        ap.error("--jaxmarl-src is needed (git clone https://github.com/FLAIROx/JaxMARL)")
    src = a.jaxmarl_src
    if src.is_dir():
        src = src / "baselines" / "IPPO" / "ippo_ff_mpe.py"
    if not src.is_file():
        ap.error(f"{src} is not a file: pass a JaxMARL checkout or its ippo_ff_mpe.py")
    py = _venv(a.venv)
    me = str(Path(__file__).resolve())
    if a.servers:
        _servers(a, py, me, src)
        return
    ways = {"JaxMARL IPPO": [str(py), me, "--worker", "ippo", "--jaxmarl-src", str(src)]}
    ways |= {w: [sys.executable, me, "--worker", w] for w in ZACL_WAYS}
    figs: dict[str, list[dict]] = {w: [] for w in ways}
    for r in range(a.rounds):
        for w, cmd in ways.items():
            figs[w].append(_measure(cmd))
            f = figs[w][-1]
            print(f"round {r + 1}: {w:<32} {f['sps']:10,.0f} env steps/s "
                  f"(compiled in {f['compile_s']:.0f} s, jax {f['jax']})", flush=True)
    med = {w: statistics.median(f["sps"] for f in fs) for w, fs in figs.items()}
    base = med["JaxMARL IPPO"]
    print(f"\nsimple_tag / predator-prey, {ENVS} envs x {STEPS} steps, one seed, env steps/s "
          f"(median of {a.rounds} rounds, each the best of {REPEATS} calls):")
    for w, m in med.items():
        print(f"  {w:<32} {m:10,.0f}   x{m / base:.2f} of JaxMARL IPPO")
    targets = [("zacl ZACL >= 1.5x JaxMARL IPPO", med["zacl ZACL"] / base, 1.5),
               ("zacl ZACL (envs over 2 devices) >= 1.5x", med["zacl ZACL, envs over 2 devices"]
                / base, 1.5),
               ("zacl MAPPO >= 2x JaxMARL IPPO", med["zacl MAPPO"] / base, 2.0),
               ("zacl MAPPO (envs over 2 devices) >= 2x", med["zacl MAPPO, envs over 2 devices"]
                / base, 2.0),
               ("zacl ZACL / MAPPO >= 0.6", med["zacl ZACL"] / med["zacl MAPPO"], 0.6)]
    for name, x, goal in targets:
        print(f"  target {name}: x{x:.2f}, {'met' if x >= goal else 'not met'}")
    if a.json:
        a.json.write_text(json.dumps({"figures": figs, "median": med}, indent=1))


def _servers(a, py: Path, me: str, src: Path) -> None:
    """``--servers``: JaxMARL's IPPO and each of zacl's ``--ways`` in server processes taking
    turns call by call (``python_ab.take_turns``); prints each way's speed over IPPO's with the
    95% bootstrap interval of the pairs' mean ratio, and the targets."""
    sys.path.insert(0, str(Path(me).parent))
    from python_ab import WAYS, Server, summary, take_turns

    ways = [w.strip() for w in a.ways.split(",") if w.strip()]
    bad = [w for w in ways if w not in WAYS]
    if bad or not ways:
        raise SystemExit(f"--ways: unknown {bad}; choose from {', '.join(WAYS)}")
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)  # each server sets its own device count
    cmds = {"ippo": [str(py), me, "--serve", "ippo", "--jaxmarl-src", str(src)]}
    cmds |= {w: [sys.executable, str(Path(me).parent / "python_ab.py"), "--serve", w]
             for w in ways}
    goals = {"zacl": 1.5, "zacl2": 1.5, "mappo": 2.0, "mappo2": 2.0}
    report = {}
    for w in ways:
        got = take_turns(lambda p, w=w: Server(cmds["ippo" if p == 0 else w], env=env),
                         a.rounds, a.pairs, f"JaxMARL IPPO vs {WAYS[w]}")
        (lo, hi), med = got["ci"], got["median_sps"]
        verdict = "met" if lo >= goals[w] else "not met" if hi < goals[w] else "tied with it"
        print(f"{WAYS[w]}: {med[1]:,.0f} against JaxMARL IPPO {med[0]:,.0f} env steps/s "
              f"(medians); zacl / IPPO {summary(got)}; target x{goals[w]}: {verdict}",
              flush=True)
        report[w] = got
    if a.json:
        a.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
