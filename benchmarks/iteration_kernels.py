"""Where a training iteration spends its time, kernel by kernel, on the CPU.

    python benchmarks/iteration_kernels.py [--env predator-prey] [--algo zacl] [--top 25]
        [--set KEY=VALUE ...]

Traces a few jitted calls of ``iterate_many`` (one seed, one device) with the JAX profiler
and sums the time of every XLA:CPU kernel. It prints the totals by kind of kernel (the
``dot`` thunks are Eigen's matrix products, ``ynn_fusion`` YNNPACK's), by the jax operation
each kernel comes from (``transpose(jvp(MLP))/Dense_1/transpose`` is the backward pass's
weight gradient of the second layer, ``jvp(MLP)/.../dot_general`` a forward product), and
the top kernels with their shapes. Run it as the lanes run to see what one core does
(``ZACL_DEVICES=1 XLA_FLAGS=--xla_cpu_multi_thread_eigen=false taskset -c 0``): kernels
then run one at a time, so their times add up to the iteration's.

It reads the trace with ``hns_profile.py``'s ``kernel_times`` (per-kernel trace events,
jax's private ``_profile_data`` reader), so it may need changes on another jax version.
Tracing adds overhead: compare kernels with each other, not the traced total with ``zacl
bench``. Not part of CI.
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
import time

# sets --xla_cpu_enable_xprof_traceme=true before jax starts (benchmarks/ is on the path
# when run as a script)
from hns_profile import jax, kernel_times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="predator-prey")
    ap.add_argument("--algo", default="zacl")
    ap.add_argument("--iters", type=int, default=5, help="iterations per jitted call")
    ap.add_argument("--calls", type=int, default=3, help="traced calls")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    from zacl.config import TrainConfig, apply_overrides
    from zacl.envs import make
    from zacl.trainer import make_trainer

    cfg = apply_overrides(TrainConfig.for_env(a.env, a.algo), a.set)
    tr = make_trainer(make(a.env), cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    compiled = jax.jit(lambda s: tr.iterate_many(s, a.iters)[0]).lower(ts).compile()
    hlo = compiled.as_text()
    for _ in range(4):  # warm-up: ZACL's buffer fills, so its cost is the full-buffer cost
        ts = jax.block_until_ready(compiled(ts))
    t = time.perf_counter()
    ts = jax.block_until_ready(compiled(ts))
    wall = (time.perf_counter() - t) / a.iters
    state = [ts]

    def call():
        state[0] = jax.block_until_ready(compiled(state[0]))

    per_kernel = kernel_times(call, a.calls)
    # a loop's or call's own event spans its body's kernels: left out of the sums
    for name in [n for n in per_kernel if re.match(r"(while|call|conditional)\b", n)]:
        del per_kernel[name]
    n_iter = a.iters * a.calls
    ms = lambda ns: ns / n_iter / 1e6  # noqa: E731
    total = sum(per_kernel.values())

    def about(name):
        m = re.search(r"%" + re.escape(name) + r" = (\S+) .*?op_name=\"([^\"]*)\"", hlo)
        if not m:
            return "", "?"
        return m.group(1), re.sub(r"jit\(<lambda>\)/(while/body/closed_call/)*", "", m.group(2))

    print(f"{a.env}, {a.algo}{' ' + ' '.join(a.set) if a.set else ''}, jax {jax.__version__}: "
          f"{wall * 1e3:.0f} ms per iteration untraced; kernels {ms(total):.0f} ms traced "
          "(summed over threads)")
    by_kind, by_source = collections.Counter(), collections.Counter()
    for name, ns in per_kernel.items():
        by_kind[re.sub(r"[.\d]+$", "", name)] += ns
        by_source[about(name)[1][:80]] += ns
    print("by kind of kernel (ms per iteration):",
          ", ".join(f"{k} {ms(v):.1f}" for k, v in by_kind.most_common(10)))
    print("by jax operation:")
    for src, ns in by_source.most_common(a.top):
        print(f"  {ms(ns):7.2f}  {100 * ns / total:4.1f}%  {src}")
    print("top kernels:")
    for name, ns in per_kernel.most_common(a.top):
        shape, src = about(name)
        print(f"  {ms(ns):7.2f}  {name} {shape} {src[-70:]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
