"""One seed on one device against one seed's envs split over every host device
(``--set devices=N --set shard=envs``), interleaved in one process.

    python benchmarks/data_parallel_speed.py [--env predator-prey] [--devices 2] [--rounds 2]
        [--set network=mlp --set hidden=64,64 ...]

Times the host loop's compiled chunk (as ``zacl bench``) for ``mappo`` and ``zacl`` with the
env's defaults, one seed, each way, round after round, and prints env steps/s and the
ratio. Run it on a quiet machine: the split needs the cores the devices stand for.
"""

from __future__ import annotations

import argparse
import os
import statistics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="predator-prey")
    ap.add_argument("--devices", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--algos", default="mappo,zacl")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for every way (as zacl train's --set)")
    a = ap.parse_args()
    from zacl.bench import expose_host_devices

    expose_host_devices(a.devices)
    import jax

    from zacl.bench import train_steps_per_second
    from zacl.config import TrainConfig, apply_overrides

    base_cfg = TrainConfig.for_env(a.env, "zacl")
    changed = apply_overrides(base_cfg, a.set)
    sets = {k: getattr(changed, k) for k in vars(base_cfg) if getattr(changed, k) !=
            getattr(base_cfg, k)}

    assert len(jax.devices()) >= a.devices, jax.devices()
    ways = {"1 device": {}, f"{a.devices} devices, shard=envs":
            {"devices": a.devices, "shard": "envs"}}
    figs = {(algo, w): [] for algo in a.algos.split(",") for w in ways}
    for r in range(a.rounds):
        for algo in a.algos.split(","):
            for w, over in ways.items():
                sps = train_steps_per_second(a.env, algo, 10, 3, **sets, **over)["sps"]
                figs[(algo, w)].append(sps)
                print(f"round {r + 1}: {algo:<6} {w:<22} {sps:10,.0f} env steps/s", flush=True)
    print(f"{a.env}{' ' + ' '.join(a.set) if a.set else ''}, one seed, env steps/s (median "
          f"of {a.rounds} rounds), jax {jax.__version__}:")
    for algo in a.algos.split(","):
        base = statistics.median(figs[(algo, "1 device")])
        for w in ways:
            med = statistics.median(figs[(algo, w)])
            print(f"  {algo:<6} {w:<22} {med:10,.0f}   x{med / base:.2f}")


if __name__ == "__main__":
    main()
