"""Raw hide-and-seek env throughput: jit(vmap(step_env)) scanned 100 steps per call.

Random actions come from ``env.random_actions``; compilation is excluded. Usage::

    python benchmarks/hns_env_speed.py [--batches 256 1024 4096] [--set n_substeps=2 ...]

Each ``--set`` adds a variant (comma-separated key=value env parameters) measured in the
same run, so ratios against the default are like for like.
"""

from __future__ import annotations

import argparse
import time

import jax

from zacl.envs import make


def _parse(spec: str) -> dict:
    out = {}
    for item in filter(None, spec.split(",")):
        k, v = item.split("=")
        if v in ("True", "False"):
            out[k] = v == "True"
        else:
            try:
                out[k] = int(v)
            except ValueError:
                out[k] = float(v)
    return out


def make_runner(env, batch: int, steps: int):
    def one(state, key):
        def body(s, k):
            ka, ks = jax.random.split(k)
            nxt, rew, *_ = env.step_env(ks, s, env.random_actions(ka))
            return nxt, rew[0]

        s, r = jax.lax.scan(body, state, jax.random.split(key, steps))
        return s, r.sum()

    return jax.jit(jax.vmap(one))


def measure(env, batch: int, steps: int = 100, reps: int = 3) -> float:
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    states = jax.jit(jax.vmap(env.sample_initial_state))(keys)
    run = make_runner(env, batch, steps)
    out = run(states, keys)
    jax.block_until_ready(out)  # compile + warm up
    best = float("inf")
    for r in range(reps):
        keys = jax.random.split(jax.random.PRNGKey(r + 1), batch)
        t0 = time.perf_counter()
        out = run(out[0], keys)
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - t0)
    return batch * steps / best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env", default="hide-and-seek")
    ap.add_argument("--batches", type=int, nargs="+", default=[256, 1024, 4096])
    ap.add_argument("--set", action="append", default=[], help="a variant: k=v,k=v")
    ap.add_argument("--steps", type=int, default=100)
    args = ap.parse_args()
    variants = [("default", {})] + [(s, _parse(s)) for s in args.set]
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; env {args.env}; "
          f"{args.steps} steps per call")
    base = {}
    for name, kw in variants:
        env = make(args.env, **kw)
        for b in args.batches:
            sps = measure(env, b, args.steps)
            ratio = "" if name == "default" else f"  ({sps / base[b]:.2f}x default)"
            if name == "default":
                base[b] = sps
            print(f"{name:>32s}  batch {b:5d}: {sps:12,.0f} env steps/s{ratio}", flush=True)


if __name__ == "__main__":
    main()
