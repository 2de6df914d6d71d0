"""Where one training iteration spends its time, phase by phase (issue 14, item 2).

    python benchmarks/iteration_profile.py [--env predator-prey] [--algo zacl] [--rounds 5]
                                           [--set key=value ...]

Builds one seed of ``algo`` with the env's defaults, trains it for ``--warmup`` iterations
(so ZACL's buffer is full and evicting, as in a long run), then times, each as its own
jitted function on that state (best of ``--rounds`` calls of ``--reps`` back-to-back
executions each):

- ``iteration``: the whole of :meth:`Trainer.iterate`;
- ``rollout``: the rollout with the curriculum's starts; ``rollout, fixed starts``: the same
  with one fixed batch of starts (the difference is what drawing starts at every step costs);
- ``update``: the PPO update (GAE, value normalisers, epochs of actor and critic steps);
- ``curriculum``: the curriculum's update from the rollout's states and the new critics
  (rescoring, the distance test and insertion, diagnostics);
- ``scheme``: the zero-sum scheme's bookkeeping (pools, win rates).

It prints milliseconds and each phase's share of the iteration; the shares need not sum to
100% (the phases are compiled apart, so XLA cannot fuse across them, and the iteration
splits keys and copies state). Run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import time


def _best(fn, args, rounds: int, reps: int, clock=time.perf_counter) -> float:
    """Seconds per call of ``fn(*args)``: the best of ``rounds`` runs of ``reps`` calls, by
    ``clock`` (wall time, or e.g. ``time.process_time`` for the process's CPU time)."""
    import jax

    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(rounds):
        t = clock()
        for _ in range(reps):
            out = fn(*args)
        jax.block_until_ready(out)
        best = min(best, (clock() - t) / reps)
    return best


def phases(env_name: str, algo: str, overrides: list[str], warmup: int, rounds: int,
           reps: int, log=print) -> dict:
    """Milliseconds per phase of one iteration (see the module docstring)."""
    import jax

    from zacl.config import TrainConfig, apply_overrides, validate
    from zacl.train import Run

    cfg = apply_overrides(TrainConfig.for_env(env_name, algo), overrides)
    validate(cfg)
    tr = Run(cfg, 1, 10**12, out="").trainer
    ts = tr.init(jax.random.PRNGKey(0))
    t = time.perf_counter()
    ts = jax.block_until_ready(jax.jit(lambda s: tr.iterate_many(s, warmup))(ts)[0])
    log(f"{env_name} {algo}: {warmup} warm-up iterations in {time.perf_counter() - t:.0f} s "
        f"(compile included)")
    key = jax.random.PRNGKey(1)
    opp = tr.league.sample_opponents(ts, key)
    (_, _, _, _, _), traj, stats = jax.jit(lambda s, k: tr.rollout(s, k, opp))(ts, key)
    fixed, _ = tr.curriculum.starts(ts.buffer, key)
    fixed_used = jax.numpy.zeros((tr.B,), bool)
    new_ts, _, errors = jax.jit(lambda s, tj, k: tr.learner.update(s, tj, k,
                                                                   tr.curriculum.errors))(
        ts, traj, key)

    def curriculum(s_new, s_old, tj, errs, k):
        crit = tr.learner.critique(s_new, errs, s_old)
        return tr.curriculum.update(s_new.buffer, k, s_new.iteration, tj.state, crit)

    fns = {
        "iteration": (jax.jit(tr.iterate), (ts,)),
        "rollout": (jax.jit(lambda s, k: tr.rollout(s, k, opp)), (ts, key)),
        "rollout, fixed starts": (jax.jit(lambda s, k: tr.learner.rollout(
            s, k, lambda _k: (fixed, fixed_used), tr.league.opponent_params(s, opp),
            tr.league.reward_fn(s))), (ts, key)),
        "update": (jax.jit(lambda s, tj, k: tr.learner.update(s, tj, k,
                                                              tr.curriculum.errors)),
                   (ts, traj, key)),
        "curriculum": (jax.jit(curriculum), (new_ts, ts, traj, errors, key)),
        "scheme": (jax.jit(lambda s: tr.league.step(s, opp, stats)), (new_ts,)),
    }
    ms = {}
    for name, (fn, args) in fns.items():
        ms[name] = 1e3 * _best(fn, args, rounds, reps)
        log(f"  {name:<22} {ms[name]:8.1f} ms")
    return {"env": env_name, "algo": algo, "overrides": overrides, "ms": ms,
            "steps_per_iteration": tr.steps_per_iteration, "jax": jax.__version__}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="predator-prey")
    ap.add_argument("--algo", default="zacl")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--warmup", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    r = phases(a.env, a.algo, a.set, a.warmup, a.rounds, a.reps)
    it = r["ms"]["iteration"]
    print(f"\n{a.env} {a.algo}{' ' + ' '.join(a.set) if a.set else ''}, one seed, jax "
          f"{r['jax']}: {it:.1f} ms per iteration = "
          f"{r['steps_per_iteration'] / it * 1e3:,.0f} env steps/s")
    print("| phase | ms | share of the iteration |\n|---|---|---|")
    for name, v in r["ms"].items():
        print(f"| {name} | {v:.1f} | {100 * v / it:.0f}% |")


if __name__ == "__main__":
    main()
