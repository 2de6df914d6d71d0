"""An XLA compiler option against none, on the training chunk ``zacl train`` runs, in one
process (issue 14): the same lowered program compiled twice, the two taking turns.

    python benchmarks/xla_option_ab.py [--env predator-prey] [--algo zacl] [--devices 2]
        [--rounds 10] [--iters 3] [--set KEY=VALUE ...] [OPTION=VALUE]

``--devices 2`` (with 2 cores exposed as host devices) is ``zacl train``'s default split of
one seed's environments over the cores (``shard=envs``); ``--devices 1`` one device. The
option defaults to ``xla_cpu_experimental_ynn_fusion_type=`` (YNNPACK off, what ``--set
cpu_ynnpack=false`` does); the baseline is XLA's default program (``cpu_ynnpack=true``,
the default, unless ``--set`` says otherwise). Each round runs
one chunk of ``--iters`` iterations per variant, the order alternating; it prints the
medians, the best, and every round's speed ratio with the mean's 95% bootstrap interval.
(``benchmarks/config_ab.py`` compares config variants, or options on one device, with
plain ``iterate_many``.) Run it on a quiet machine; not part of CI.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("option", nargs="?", default="xla_cpu_experimental_ynn_fusion_type=")
    ap.add_argument("--env", default="predator-prey")
    ap.add_argument("--algo", default="zacl")
    ap.add_argument("--devices", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    if "=" not in args.option:
        ap.error(f"OPTION=VALUE expected, got {args.option!r}")
    if args.devices > 1:
        from zacl.bench import expose_host_devices

        expose_host_devices(args.devices)
    import jax
    import numpy as np

    from zacl.config import TrainConfig, apply_overrides
    from zacl.experiments.stats import bootstrap_ci
    from zacl.train import Run, _poll_stop

    split = {"devices": args.devices, "shard": "envs"} if args.devices > 1 else {}
    # the baseline is XLA's default program, whatever --set says of cpu_ynnpack before
    cfg = apply_overrides(TrainConfig.for_env(args.env, args.algo, iters_per_call=args.iters,
                                              **split), ["cpu_ynnpack=true", *args.set])
    run = Run(cfg, 1, args.iters * 10**9, out="")
    fn = run.chunk_fn(None, _poll_stop if run.mesh is None else None)
    ts0, n = run.init_state(), jax.numpy.int32(args.iters)
    lowered = fn.lower(ts0, n)
    key, value = args.option.split("=", 1)
    variants = {"none": {}, args.option: {key: value}}
    compiled, state, times = {}, {}, {}
    for k, opts in variants.items():
        t = time.perf_counter()
        compiled[k] = lowered.compile(compiler_options=opts)
        print(f"{k or 'none'}: compiled in {time.perf_counter() - t:.1f} s", flush=True)
        state[k] = jax.block_until_ready(compiled[k](ts0, n)[0])  # warm-up
        times[k] = []
    for r in range(args.rounds):
        for k in list(variants) if r % 2 == 0 else list(variants)[::-1]:
            t = time.perf_counter()
            state[k] = jax.block_until_ready(compiled[k](state[k], n)[0])
            times[k].append(time.perf_counter() - t)
    steps = args.iters * run.trainer.steps_per_iteration
    for k, v in times.items():
        print(f"{k}: median {steps / np.median(v):,.0f}, best {steps / np.min(v):,.0f} env "
              "steps/s")
    ratios = [a / b for a, b in zip(times["none"], times[args.option], strict=True)]
    lo, hi = bootstrap_ci(ratios)
    med = np.median(times["none"]) / np.median(times[args.option])
    print(f"jax {jax.__version__}, {args.env} {args.algo}, devices={args.devices}: speed "
          f"with the option / without: medians x{med:.3f}; "
          f"per round {np.mean(ratios):.2f} [{lo:.2f}, {hi:.2f}] "
          f"({' '.join(f'{x:.2f}' for x in ratios)})")


if __name__ == "__main__":
    main()
