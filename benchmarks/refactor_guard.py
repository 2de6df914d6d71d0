"""Does a refactor change what training computes? Fixed-seed runs at two commits, compared
bit for bit.

    python benchmarks/refactor_guard.py [--ref REF] [--cases a,b]   # default REF: HEAD

Checks REF out into a temporary git worktree, runs every case there and in this working
tree (same interpreter, same jax), each in its own process, and compares a SHA-256 of every
leaf of the final training state (parameters, optimiser states, buffer, pools, keys) and of
the logged metrics (timings left out). Prints one line per case and exits 1 on any
difference. A case is a short run (a few iterations of a small config) through
``zacl.train.train``, so the host loop, checkpointing and resume path are covered too.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

FAST = ["num_envs=8", "rollout_len=16", "epochs=1", "minibatches=2", "hidden=16",
        "capacity=64", "max_insert=16", "delta=0.3", "iters_per_call=2", "checkpoint_every=2",
        "env.horizon=12", "buffer_snapshot_every=0"]

#: name -> (env, algo, extra overrides, iterations, frozen team or None)
CASES = {
    "mappo": ("predator-prey", "mappo", [], 4, None),
    "zacl": ("predator-prey", "zacl", [], 4, None),
    "zacl-td": ("predator-prey", "zacl", ["score=td"], 4, None),
    "zacl-gae-team0": ("predator-prey", "zacl", ["score=gae", "score_team=team0"], 4, None),
    "zacl-relative-avg": ("predator-prey", "zacl",
                          ["score_norm=relative", "rescore=running_average",
                           "ensemble_targets=own"], 4, None),
    "zacl-sacl": ("predator-prey-sacl", "zacl", ["entropy_anneal_iters=3"], 4, None),
    "fsp-zacl": ("predator-prey", "fsp", ["curriculum=true", "groups=2", "snapshot_every=1"],
                 4, None),
    "pfsp": ("predator-prey", "pfsp", ["groups=2", "snapshot_every=1"], 4, None),
    "psro": ("predator-prey", "psro", ["groups=2", "psro_population=2",
                                       "psro_eval_episodes=2"], 8, None),
    "rnad": ("predator-prey", "rnad", ["rnad_reg_every=2"], 4, None),
    "exploit": ("predator-prey", "mappo", ["groups=2"], 4, 1),
    "lstm-zacl": ("predator-prey", "zacl", ["network=mlp_lstm", "chunk_len=8"], 4, None),
    "hns-zacl": ("hide-and-seek", "zacl", [], 3, None),
    "gmm": ("predator-prey", "zacl", ["sampler=gmm"], 4, None),
    # rollout = horizon: every episode ends on a rollout's last step (Learner.aligned)
    "zacl-aligned": ("predator-prey", "zacl", ["rollout_len=12", "p_exp=0.5"], 4, None),
    "hns-aligned": ("hide-and-seek", "zacl", ["rollout_len=12"], 3, None),
}


def digest(name: str) -> dict:
    """Run case ``name`` here; the hashes of its final state and metrics."""
    import hashlib

    import jax
    import numpy as np

    from zacl import checkpoint
    from zacl.config import TrainConfig, apply_overrides
    from zacl.train import Run, load_run, train

    env, algo, extra, iters, frozen = CASES[name]
    cfg = apply_overrides(TrainConfig(algo=algo, env=env), FAST + extra)
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, name)
        steps = iters * cfg.num_envs * cfg.rollout_len
        train(Run(cfg, 1, steps, out, frozen=None if frozen is None else (frozen, 1)),
              progress=False, evaluate=False)
        run = load_run(out)
        ts, _ = checkpoint.load(run.path("checkpoint.npz"), run.state_shapes())
        h = hashlib.sha256()
        for x in jax.tree.leaves(ts):
            x = np.asarray(x)
            h.update(str((x.shape, x.dtype)).encode())
            h.update(np.ascontiguousarray(x).tobytes())
        m = hashlib.sha256()
        with open(os.path.join(out, "metrics.jsonl")) as f:
            for line in f:
                rec = {k: v for k, v in json.loads(line).items() if k not in ("wall_s", "sps")}
                m.update(json.dumps(rec, sort_keys=True).encode())
        return {"state": h.hexdigest()[:16], "metrics": m.hexdigest()[:16]}


def run_cases(src: str, cases: list[str]) -> dict:
    """Each case in its own process with ``src`` first on the import path."""
    out = {}
    for name in cases:
        code = (f"import sys, json; sys.path.insert(0, {src!r}); "
                f"sys.path.insert(1, {os.path.dirname(os.path.abspath(__file__))!r}); "
                f"import refactor_guard as g; print(json.dumps(g.digest({name!r})))")
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           cwd=src)
        if p.returncode:
            out[name] = {"error": (p.stderr.strip().splitlines() or ["?"])[-1]}
        else:
            out[name] = json.loads(p.stdout.strip().splitlines()[-1])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="HEAD", help="the commit to compare with (default HEAD)")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated case names")
    args = ap.parse_args()
    cases = args.cases.split(",")
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(CASES)}")
    root = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True,
                          text=True, check=True, cwd=os.path.dirname(__file__)).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        wt = os.path.join(tmp, "ref")
        subprocess.run(["git", "worktree", "add", "-q", "--detach", wt, args.ref], cwd=root,
                       check=True)
        try:
            old = run_cases(wt, cases)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", wt], cwd=root)
    new = run_cases(root, cases)
    bad = 0
    for c in cases:
        same = old[c] == new[c] and "error" not in new[c]
        bad += not same
        print(f"{c:20s} {'identical' if same else 'DIFFERS'}  {args.ref}: {old[c]}  "
              f"working tree: {new[c]}")
    print(f"{len(cases) - bad}/{len(cases)} cases bit-identical to {args.ref}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
