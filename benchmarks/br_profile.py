"""Where a best response's iteration spends its time (best responses are most of Table 1's
cost): CPU time of the whole iteration, its rollout and its PPO update, and of the update
with one part replaced, each variant in a fresh process.

    python benchmarks/br_profile.py [--rounds 3]

Variants of the update: ``sgd`` (plain SGD in place of Adam: Adam's share), ``nocritic``
(the critic's loss replaced by zero: the critic's share), ``noppo`` (a plain sum of the
logits in place of the PPO loss: the loss's elementwise share). CPU time (the process's,
``time.process_time``) is steadier than wall time when other work shares the machine; run
it pinned as the lanes run (``ZACL_DEVICES=1 XLA_FLAGS=--xla_cpu_multi_thread_eigen=false
taskset -c 0``) to see what a lane sees. Not part of CI.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

VARIANTS = ("base", "sgd", "nocritic", "noppo")


def _patch(variant: str) -> None:
    import jax
    import jax.numpy as jnp

    from zacl.learner import mappo

    L = mappo.Learner
    if variant == "sgd":
        L._apply = lambda self, params, opt, grads: (
            jax.tree.map(lambda p, g: p - 1e-4 * g, params, grads), opt)
    elif variant == "nocritic":
        L._critic_loss = lambda self, params, glob, target, old_v: 0.0 * jnp.sum(
            params["params"]["Dense_0"]["bias"])
    elif variant == "noppo":
        def loss(self, i, params, obs, actions, old_logp, adv, ent_coef, seq=None):
            logits = self.actors[i].logits(params, obs)
            return jnp.sum(logits * adv[..., None, None]), {
                "policy_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0}
        L._actor_loss = loss


def one(variant: str, rounds: int) -> None:
    """Time ``variant`` in this process and print one line per round."""
    import jax
    from iteration_profile import _best

    from zacl.config import TrainConfig, validate
    from zacl.evaluation.exploit import br_config
    from zacl.train import Run

    _patch(variant)
    cfg = br_config(TrainConfig.for_env("predator-prey", "zacl"), 1)
    validate(cfg)
    tr = Run(cfg, 1, 10**12, out="", frozen=(1, 1)).trainer
    ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
    ts = jax.block_until_ready(jax.jit(lambda s: tr.iterate_many(s, 2)[0])(ts))
    key = jax.random.PRNGKey(1)
    opp = tr.league.sample_opponents(ts, key)
    _, traj, _ = jax.jit(lambda s, k: tr.rollout(s, k, opp))(ts, key)
    fns = {"update": (jax.jit(lambda s, tj, k: tr.learner.update(s, tj, k, None)),
                      (ts, traj, key))}
    if variant == "base":
        fns = {"iteration": (jax.jit(tr.iterate), (ts,)),
               "rollout": (jax.jit(lambda s, k: tr.rollout(s, k, opp)), (ts, key)), **fns}
    for r in range(rounds):
        print(f"{variant} round {r + 1}: " + ", ".join(
            f"{name} {1e3 * _best(f, a, 3, 3, time.process_time):.1f} ms"
            for name, (f, a) in fns.items()), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--variant", choices=VARIANTS, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.variant:
        one(a.variant, a.rounds)
        return 0
    for v in VARIANTS:
        subprocess.run([sys.executable, __file__, "--variant", v, "--rounds", str(a.rounds)],
                       check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
