"""``zacl bench``: environment and training throughput on this machine.

- Raw env steps/s: ``jit(scan(vmap(env.step)))`` over 200 steps with uniformly random
  actions (``env.random_actions``: one uniform per agent and head), at the env's
  ``bench_batches`` (default 64, 1024 and 4096; hide-and-seek 256, 1024, 4096). Automatic
  resets go to a supplied pool of initial states (drawn once, as a curriculum would supply
  them); a second figure at the largest batch also draws a fresh rho_0 state per env and
  step.
- Training env steps/s for ``mappo`` and ``zacl`` with the env's default settings
  (``TrainConfig.for_env``: for predator-prey the paper's Table 2, 100 envs, horizon 80,
  4 epochs, 2 minibatches, m = 3 for ZACL), one seed, compilation timed apart: the same
  compiled chunk that ``zacl train``'s host loop runs, the env's ``bench_train_iters``
  iterations per timed call (default 10, as ``iters_per_call``; hide-and-seek 1, since an
  iteration of its attention networks takes tens of seconds on a 2-core CPU). The env's
  share of training time is estimated as training steps/s over raw env steps/s at the
  smallest benchmarked batch.
- With several local devices (``zacl bench`` exposes the CPU cores as host devices through
  ``XLA_FLAGS=--xla_force_host_platform_device_count=N``, ``--devices N``, default the
  core count), raw env steps/s at the largest batch split over them:
  one JAX process gets about one core's worth of speed on small per-step work, so this is
  how a benchmark (or a run with ``--set devices``) uses a laptop's cores.
- Training env steps/s of ``zacl`` with the recurrent counterpart of the env's network
  (``mlp_lstm`` / ``attention_lstm``, PPO on chunks of ``chunk_len`` steps), beside the
  feed-forward figure (skipped, with a note, where ``chunk_len`` does not divide the
  rollout).
- Peak resident memory of the process.

These are measurements, not tests: nothing here asserts a speed.
"""

from __future__ import annotations

import json
import os
import resource
import time

import jax

from zacl.config import TrainConfig
from zacl.envs import make


def _best_time(fn, args, repeats: int) -> float:
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def env_steps_per_second(env, batch: int, steps: int = 200, fresh_resets: bool = False,
                         repeats: int = 3, devices: int = 1) -> float:
    """Raw env steps/s at ``batch``; with ``devices > 1`` the batch is split evenly over that
    many local devices (``jax.sharding``; on a CPU, the cores exposed as devices with
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N``)."""
    if devices > 1:
        import numpy as np
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        if batch % devices or len(jax.devices()) < devices:
            raise ValueError(f"batch {batch} cannot be split over {devices} of "
                             f"{len(jax.devices())} devices")
        one = _env_run(env, batch // devices, steps, fresh_resets)
        shard = NamedSharding(Mesh(np.array(jax.devices()[:devices]), ("d",)),
                              PartitionSpec("d"))
        fn = jax.jit(jax.vmap(one), in_shardings=shard, out_shardings=shard)
        keys = jax.device_put(jax.random.split(jax.random.PRNGKey(0), devices), shard)
        return batch * steps / _best_time(fn, (keys,), repeats)
    run = _env_run(env, batch, steps, fresh_resets)
    dt = _best_time(jax.jit(run), (jax.random.PRNGKey(0),), repeats)
    return batch * steps / dt


def _env_run(env, batch: int, steps: int, fresh_resets: bool):
    vstep = jax.vmap(env.step)
    vsample = jax.vmap(env.sample_initial_state)

    def run(key):
        k0, k1, key = jax.random.split(key, 3)
        state = vsample(jax.random.split(k0, batch))
        pool = vsample(jax.random.split(k1, batch))

        def body(carry, k):
            state, acc = carry
            ka, kr, ke = jax.random.split(k, 3)
            actions = jax.vmap(env.random_actions)(jax.random.split(ka, batch))
            resets = vsample(jax.random.split(kr, batch)) if fresh_resets else pool
            res = vstep(jax.random.split(ke, batch), state, actions, resets)
            # every observation is consumed: with one element only (as before 2026-12-18)
            # XLA dropped most of the observations' construction (predator-prey: 10-15%)
            return (res.state, acc + res.reward[:, 0].sum() + res.obs.sum()), None

        (_, acc), _ = jax.lax.scan(body, (state, 0.0), jax.random.split(key, steps))
        return acc

    return run


def compiled_chunk(env_name: str, algo: str, iters: int = 10, plain: bool = False,
                   **overrides):
    """``(call, state, steps_per_call, compile_s)``: the compiled chunk that ``zacl
    train``'s host loop runs for one seed of ``algo`` with the env's defaults (and
    ``overrides``), ``iters`` iterations per call (vmapped over the seed, each skippable by
    ``lax.cond``, with the stop poll and the non-finite check), and its initial state.
    ``call(state)`` returns the chunk's outputs, the next state first. ``plain``: ``iters``
    bare scanned iterations instead."""
    from zacl.train import Run, _poll_stop

    cfg = TrainConfig.for_env(env_name, algo, iters_per_call=iters, **overrides)
    run = Run(cfg, 1, iters * 10**9, out="")  # nothing is written
    tr = run.trainer
    if plain:
        fn = jax.jit(lambda s: tr.iterate_many(s, iters),
                     compiler_options=run.compiler_options() or None)  # as zacl train's
        ts = tr.init(jax.random.PRNGKey(0))
        args = ()
    else:
        fn = run.chunk_fn(None, _poll_stop if run.mesh is None else None)  # as zacl train
        ts = run.init_state()
        args = (jax.numpy.int32(iters),)
    t = time.perf_counter()
    compiled = fn.lower(ts, *args).compile()
    compile_s = time.perf_counter() - t

    def call(state):
        return compiled(state, *args)

    return call, ts, iters * tr.steps_per_iteration, compile_s


def train_steps_per_second(env_name: str, algo: str, iters: int = 10, repeats: int = 2,
                           log=None, plain: bool = False, **overrides):
    """Training env steps/s of ``algo`` with the env's defaults (and ``overrides``), one
    seed: the compiled chunk that ``zacl train``'s host loop runs (:func:`compiled_chunk`),
    timed over whole calls. ``plain``: time ``iters`` bare scanned iterations instead (what
    the chunk adds shows as the ratio of the two)."""
    call, ts, steps, compile_s = compiled_chunk(env_name, algo, iters, plain, **overrides)
    if log:
        name = algo + (f" ({overrides['network']})" if "network" in overrides else "")
        log(f"  {name}: compiled in {compile_s:.1f} s; timing {iters} iteration(s) per call")
    # warm-up: fills the buffer, so ZACL's cost is the full-buffer cost
    ts = call(ts)[0]
    dt = _best_time(call, (ts,), repeats)
    return {"sps": steps / dt, "compile_s": compile_s, "steps_per_call": steps}


def run_bench(env_name: str = "predator-prey", quick: bool = False, log=None,
              devices: int | None = None) -> dict:
    """All figures as a dict; ``log`` (e.g. ``print``) also gets each one as it is measured,
    so a long benchmark (hide-and-seek's attention networks) shows progress. ``devices``:
    split the largest env batch over this many local devices (None: all; 1: no split)."""
    log = log or (lambda *a: None)
    env = make(env_name)
    rep = 1 if quick else 3
    out = {"env": env_name, "jax": jax.__version__, "devices": [str(d) for d in jax.devices()],
           "env_sps": {}, "train": {}}
    batches = tuple(getattr(env, "bench_batches", (64, 1024, 4096)))
    for b in batches:
        out["env_sps"][str(b)] = env_steps_per_second(env, b, repeats=rep)
        log(f"  env steps/s at batch {b}: {out['env_sps'][str(b)]:,.0f}")
    out["env_sps_fresh_resets_max"] = env_steps_per_second(env, max(batches),
                                                           fresh_resets=True, repeats=rep)
    out["fresh_resets_batch"] = max(batches)
    ndev = len(jax.devices()) if devices is None else min(devices, len(jax.devices()))
    if ndev > 1 and max(batches) % ndev == 0:
        out["env_sps_devices"] = {"devices": ndev, "batch": max(batches), "sps":
                                  env_steps_per_second(env, max(batches), repeats=rep,
                                                       devices=ndev)}
        log(f"  env steps/s at batch {max(batches)} over {ndev} devices: "
            f"{out['env_sps_devices']['sps']:,.0f}")
    iters = int(getattr(env, "bench_train_iters", 10))
    if quick:
        iters = min(iters, 3)
    smallest = out["env_sps"][str(min(batches))]
    c = TrainConfig.for_env(env_name, "zacl")
    out["train_settings"] = (f"{c.num_envs} envs x {c.rollout_len or env.horizon} steps, "
                             f"{c.epochs} epochs, {c.minibatches} minibatches, "
                             f"network {c.network}, zacl with m = {c.ensemble or 3}")
    for algo in ("mappo", "zacl"):
        out["train"][algo] = train_steps_per_second(
            env_name, algo, iters=iters, repeats=1 if quick or iters < 10 else 2, log=log)
        out["train"][algo]["env_share"] = out["train"][algo]["sps"] / smallest
        log(f"  {algo} training env steps/s: {out['train'][algo]['sps']:,.0f}")
    out["zacl_over_mappo"] = out["train"]["zacl"]["sps"] / out["train"]["mappo"]["sps"]
    # the recurrent counterpart of the env's network (mlp -> mlp_lstm, attention ->
    # attention_lstm), trained on chunks of chunk_len steps
    rnn = c.network if c.network.endswith("_lstm") else f"{c.network}_lstm"
    T = c.rollout_len or env.horizon
    if T % c.chunk_len == 0:
        r = train_steps_per_second(env_name, "zacl", iters=iters,
                                   repeats=1 if quick or iters < 10 else 2, log=log, network=rnn)
        r["env_share"] = r["sps"] / smallest
        out["train"][f"zacl+{rnn}"] = r
        out["recurrent_over_feedforward"] = r["sps"] / out["train"]["zacl"]["sps"]
        log(f"  zacl ({rnn}) training env steps/s: {r['sps']:,.0f}")
    else:
        out["recurrent_skipped"] = (f"{rnn}: chunk_len {c.chunk_len} does not divide the "
                                    f"rollout length {T}")
    out["peak_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    return out


def format_bench(r: dict) -> str:
    lines = [f"zacl bench: {r['env']}, jax {r['jax']}, devices {', '.join(r['devices'])}",
             "raw env steps/s (random actions, auto-reset to a supplied pool):"]
    for b, v in r["env_sps"].items():
        lines.append(f"  batch {b:>5}: {v / 1e6:7.2f} M")
    lines.append(f"  batch {r['fresh_resets_batch']:>5} with a fresh rho_0 draw per step: "
                 f"{r['env_sps_fresh_resets_max'] / 1e6:.2f} M")
    if "env_sps_devices" in r:
        d = r["env_sps_devices"]
        lines.append(f"  batch {d['batch']:>5} split over {d['devices']} devices: "
                     f"{d['sps'] / 1e6:.2f} M")
    lines.append(f"training env steps/s (the env's default settings: {r['train_settings']}; "
                 "compile apart):")
    for algo, t in r["train"].items():
        lines.append(f"  {algo:<6} {t['sps']:10,.0f}   (compile {t['compile_s']:.1f} s; env "
                     f"stepping ~{100 * t['env_share']:.1f}% of the time)")
    lines.append(f"  zacl / mappo throughput: {r['zacl_over_mappo']:.2f}")
    if "recurrent_over_feedforward" in r:
        lines.append(f"  recurrent / feed-forward zacl throughput: "
                     f"{r['recurrent_over_feedforward']:.2f}")
    elif "recurrent_skipped" in r:
        lines.append(f"  recurrent network not timed: {r['recurrent_skipped']}")
    lines.append(f"peak memory (RSS): {r['peak_rss_gb']:.2f} GB")
    return "\n".join(lines)


def expose_host_devices(n: int) -> None:
    """Ask XLA for ``n`` host (CPU) devices, unless XLA_FLAGS already says how many. Takes
    effect only if JAX has not created its CPU backend yet (then ``jax.devices()`` shows)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if n > 1 and "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def main(args) -> int:
    from zacl.envs import registered

    if args.devices < 1:
        import sys

        print(f"zacl bench: error: --devices: must be >= 1, got {args.devices}", file=sys.stderr)
        return 2
    if args.env not in registered():
        import sys

        print(f"zacl bench: error: --env: unknown env {args.env!r} (registered: "
              f"{', '.join(registered())})", file=sys.stderr)
        return 2
    expose_host_devices(args.devices)
    if not args.json:
        print(f"zacl bench: measuring {args.env} (figures as they come, summary at the end)",
              flush=True)
    r = run_bench(args.env, quick=args.quick,
                  log=None if args.json else (lambda m: print(m, flush=True)),
                  devices=args.devices)
    print(json.dumps(r, indent=2) if args.json else format_bench(r))
    return 0
