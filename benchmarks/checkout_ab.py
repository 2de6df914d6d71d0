"""Training speed of two checkouts of zacl side by side: before and after, as a ratio.

    git worktree add --detach /tmp/zacl-old COMMIT
    python benchmarks/checkout_ab.py /tmp/zacl-old . [--env hide-and-seek] [--algos zacl,mappo]
        [--rounds 2] [--iters 5] [--set network=mlp --set hidden=64,64]

Each figure comes from a fresh process that imports the checkout's ``zacl`` (through
PYTHONPATH), builds the env's default config for the algo (with ``--set`` overrides), and
times plain ``iterate_many`` on one device (``--set devices=...`` is not supported): ``--iters``
iterations per compiled call, two warm-up calls, then the best of 3 calls. The warm-up does
not fill ZACL's buffer (at the default 5 iterations per call predator-prey's 2000 states
are about 60% full after it, hide-and-seek's 10,000 less), so this times a buffer still
filling, the same for both checkouts. The two checkouts take turns
in ABBA order (round 1 A then B, round 2 B then A, ...), since on this shared VM the first
of two back-to-back processes was often the faster; the ratio reported is the geometric
mean of the rounds' ratios. Plain ``iterate_many`` exists in every version, so this works
against old commits, which the host loop's chunk (``zacl bench``) would not. Run it on a
quiet machine. Not part of CI.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys


def _worker(env_name: str, algo: str, iters: int, sets: list[str]) -> None:
    import time

    import jax

    import zacl
    from zacl.config import TrainConfig, apply_overrides
    from zacl.envs import make

    env = make(env_name)
    cfg = apply_overrides(TrainConfig.for_env(env_name, algo), sets) if sets else \
        TrainConfig.for_env(env_name, algo)
    try:  # the composed trainer; older versions had it in the learner
        from zacl.trainer import make_trainer

        tr = make_trainer(env, cfg)
    except ImportError:
        from zacl.learner.mappo import Trainer

        tr = Trainer(env, cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    fn = jax.jit(lambda s: tr.iterate_many(s, iters)).lower(ts).compile()
    for _ in range(2):
        ts, _ = fn(ts)
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(fn(ts))
        best = min(best, time.perf_counter() - t)
    print(json.dumps({"zacl": os.path.dirname(zacl.__file__),
                      "sps": iters * tr.steps_per_iteration / best}))


def _run(checkout: str, args, algo: str) -> float:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(checkout), ZACL_DEVICES="1")
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", args.env, algo,
           str(args.iters), *[x for s in args.set for x in ("--set", s)]]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd="/")
    if out.returncode != 0:
        raise SystemExit(f"{checkout} ({algo}) failed:\n{out.stderr[-2000:]}")
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    want = os.path.join(os.path.abspath(checkout), "zacl")
    if os.path.realpath(rec["zacl"]) != os.path.realpath(want):
        raise SystemExit(f"imported {rec['zacl']}, not {want}: is zacl installed "
                         "non-editable somewhere that shadows PYTHONPATH?")
    return rec["sps"]


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        env_name, algo, iters = sys.argv[2], sys.argv[3], int(sys.argv[4])
        sets = [sys.argv[i + 1] for i in range(5, len(sys.argv), 2)]
        _worker(env_name, algo, iters, sets)
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", help="the 'before' checkout (a directory holding zacl/)")
    ap.add_argument("b", help="the 'after' checkout")
    ap.add_argument("--env", default="predator-prey")
    ap.add_argument("--algos", default="zacl,mappo")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--iters", type=int, default=5, help="iterations per compiled call")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for both (as zacl train's --set)")
    args = ap.parse_args()
    for c in (args.a, args.b):
        if not os.path.isfile(os.path.join(c, "zacl", "__init__.py")):
            ap.error(f"{c} holds no zacl/ package")
    for algo in args.algos.split(","):
        ratios = []
        for r in range(args.rounds):
            order = (args.a, args.b) if r % 2 == 0 else (args.b, args.a)
            sps = {c: _run(c, args, algo) for c in order}
            ratios.append(sps[args.b] / sps[args.a])
            print(f"round {r + 1}: {algo}: before {sps[args.a]:,.0f}, after {sps[args.b]:,.0f} "
                  f"env steps/s (x{ratios[-1]:.2f})", flush=True)
        g = math.exp(sum(map(math.log, ratios)) / len(ratios))
        print(f"{algo} on {args.env}{' ' + ' '.join(args.set) if args.set else ''}: after / "
              f"before x{g:.2f} (geometric mean of {len(ratios)} round(s))", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
