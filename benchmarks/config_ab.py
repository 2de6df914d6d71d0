"""Time one training iteration under config variants, side by side in one process (issue 14:
every speed change measured as a ratio in one run).

    python benchmarks/config_ab.py [--env predator-prey] [--rounds 4] VARIANT [VARIANT ...]

A VARIANT is comma-separated ``key=value`` settings: ``algo=NAME`` first picks the algo
(both teams learn, as ``zacl train``); without it the variant is a best response (MAPPO with
the env's ``br_defaults``, the predator learning against a frozen prey, as ``zacl exploit``
and the experiments train them). ``""`` is the default best response. Examples:

    python benchmarks/config_ab.py "shuffle=sort" "shuffle=feistel"
    python benchmarks/config_ab.py "algo=zacl,shuffle=sort" "algo=zacl,shuffle=feistel"

A setting whose key starts with ``xla_`` is an XLA compiler option, not a config key: the
variant's iteration is compiled with it (``compile(compiler_options=...)``), so XLA's own
choices can be compared in one process too (in its value, ``+`` stands for a comma):

    python benchmarks/config_ab.py "algo=zacl,cpu_ynnpack=true" "algo=zacl,cpu_ynnpack=false"

(``cpu_ynnpack``, a config key since 2026-12-24, is passed as the option that keeps XLA's
fusions off YNNPACK when false, as ``zacl train`` does.)

Every variant is compiled first, then the rounds take turns over the variants; each figure
is the best of 2 x 3 back-to-back iterations. It prints both CPU time (the process's, all
threads; steadier than wall time when other work shares the machine) and wall time.
"""

from __future__ import annotations

import argparse
import statistics
import time

from iteration_profile import _best  # (benchmarks/ is on the path when run as a script)


def build(env: str, spec: str):
    """(jitted iterate, its argument) of one variant."""
    import jax

    from zacl.config import TrainConfig, apply_overrides, validate
    from zacl.evaluation.exploit import br_config
    from zacl.train import Run

    sets = [s for s in spec.split(",") if s]
    xla = dict(s.split("=", 1) for s in sets if s.startswith("xla_"))
    xla = {k: v.replace("+", ",") for k, v in xla.items()}
    sets = [s for s in sets if not s.startswith("xla_")]
    if sets and sets[0].startswith("algo="):
        cfg = apply_overrides(TrainConfig.for_env(env, sets[0][5:]), sets[1:])
        frozen = None
    else:
        src = TrainConfig.for_env(env, "zacl")
        cfg = apply_overrides(br_config(src, 1), sets)
        frozen = (1, 1)
    validate(cfg)
    run = Run(cfg, 1, 10**12, out="", frozen=frozen)
    tr = run.trainer
    ts = jax.jit(tr.init)(jax.random.PRNGKey(0))
    ts = jax.block_until_ready(jax.jit(lambda s: tr.iterate_many(s, 3)[0])(ts))
    xla = {**run.compiler_options(), **xla}  # cpu_ynnpack, as zacl train compiles it
    fn = jax.jit(tr.iterate)
    return (fn.lower(ts).compile(compiler_options=xla) if xla else fn), ts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("variants", nargs="+", metavar="VARIANT")
    ap.add_argument("--env", default="predator-prey")
    ap.add_argument("--rounds", type=int, default=4)
    a = ap.parse_args()
    built = {v or "(default)": build(a.env, v) for v in a.variants}
    rows = {name: [] for name in built}
    for r in range(a.rounds):
        line = []
        for name, (fn, ts) in built.items():
            cpu = 1e3 * _best(fn, (ts,), 2, 3, time.process_time)
            wall = 1e3 * _best(fn, (ts,), 2, 3)
            rows[name].append((cpu, wall))
            line.append(f"{name}: cpu {cpu:.0f} ms, wall {wall:.0f} ms")
        print(f"round {r + 1}: " + " | ".join(line), flush=True)
    med = {name: [statistics.median(v[i] for v in vals) for i in (0, 1)]
           for name, vals in rows.items()}
    first = next(iter(med))
    print("\n| variant | CPU ms (rounds) | wall ms (rounds) | median CPU, wall | speed vs the "
          "first (CPU, wall) |\n|---|---|---|---|---|")
    for name, vals in rows.items():
        c, w = med[name]
        print(f"| {name} | {', '.join(f'{x:.0f}' for x, _ in vals)} | "
              f"{', '.join(f'{x:.0f}' for _, x in vals)} | {c:.0f}, {w:.0f} | "
              f"x{med[first][0] / c:.2f}, x{med[first][1] / w:.2f} |")


if __name__ == "__main__":
    main()
