"""zacl from Python: train a run, load it back, play it against frozen opponents, read its log.

    python examples/api.py [OUT_DIR]      # ZACL_EXAMPLE_STEPS (default 2e5) env steps
"""

from __future__ import annotations

import json
import os
import sys
import tempfile

import jax
import jax.numpy as jnp

from zacl.config import TrainConfig, apply_overrides
from zacl.evaluation.exploit import exploit
from zacl.evaluation.play import make_matchup
from zacl.train import Run, load_run, load_state, train


def tile(params, n: int):
    """``n`` copies of ``params`` along a new leading axis."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), params)


def main(out=None, steps=None, overrides=("num_envs=50", "hidden=32,32"), episodes=500):
    out = out or tempfile.mkdtemp(prefix="zacl-api-")
    steps = steps or int(float(os.environ.get("ZACL_EXAMPLE_STEPS", "2e5")))
    # 1. Train ZACL on predator-prey: the env's defaults, then `--set key=value` overrides.
    cfg = apply_overrides(TrainConfig.for_env("predator-prey", "zacl"), list(overrides))
    train(Run(cfg, seeds=1, total_steps=steps, out=f"{out}/zacl"), progress=False,
          evaluate=False)
    # 2. Load the run directory back: its config, env, trainer and checkpointed state.
    run = load_run(f"{out}/zacl")
    ts, _ = load_state(run)
    predators, prey = jax.tree.map(lambda x: x[0], ts.actor_params)  # seed 0, both teams
    # 3. The trained predators against the frozen trained prey and an untrained prey.
    play = make_matchup(run.trainer, episodes)  # takes per-episode params: tile them
    untrained = run.trainer.actors[1].init(jax.random.PRNGKey(1))
    for name, opponent in (("trained", prey), ("untrained", untrained)):
        ret = play(jax.random.PRNGKey(0), tile(predators, episodes), tile(opponent, episodes))
        print(f"trained predators vs {name} prey: {float(ret[:, 0].mean()):.1f} per episode")
    # 4. Exploitability, as `zacl exploit`: a fresh best response to the frozen prey.
    res = exploit(f"{out}/zacl", "prey", steps, f"{out}/exploit", overrides=list(overrides),
                  progress=False)
    print(f"best-response predators vs the frozen prey: {res['br_return_mean']:.1f}")
    # 5. The learning curve: metrics.jsonl holds one JSON object per log point.
    with open(f"{out}/zacl/metrics.jsonl") as f:
        rows = [json.loads(line) for line in f if line.strip()]
    cols = ["env_steps", "predator_return", "prey_return", "buffer_size"]
    try:
        import pandas as pd

        curve = pd.DataFrame(rows)[cols]
    except ImportError:  # no pandas: a list of dicts
        curve = [{k: r[k] for k in cols} for r in rows]
    print(curve)
    return {"out": out, "exploit": res, "curve": curve}


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
