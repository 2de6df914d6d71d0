"""Where a batched hide-and-seek step spends its time, kernel by kernel, on the CPU.

Traces ``jit(vmap(env.step))`` (automatic resets included) with the JAX profiler and sums the
time of every XLA:CPU kernel over a few calls; prints the top kernels with the jax operation
each comes from (from the compiled HLO's metadata). Usage::

    python benchmarks/hns_profile.py [--batch 4096] [--top 20] [--calls 10]

It sets ``XLA_FLAGS=--xla_cpu_enable_xprof_traceme=true`` (per-kernel trace events) before
jax starts, and reads the trace with jax's private ``_profile_data`` reader, so it may need
changes on another jax version. Profiling adds overhead: compare kernels with each other,
not the traced total with ``zacl bench``.

This is how the YNNPACK reduce kernels of jax 0.10 were found (a third of the step's time at
batch 4096 before the sums over 2-3 entries were unrolled).
"""

from __future__ import annotations

import argparse
import collections
import glob
import os
import re
import sys
import tempfile
import time

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_cpu_enable_xprof_traceme=true").strip()

import jax  # noqa: E402

from zacl.envs import make  # noqa: E402


def kernel_times(call, calls: int) -> collections.Counter:
    """Nanoseconds per XLA:CPU kernel (by HLO instruction name), summed over ``calls``
    traced calls of ``call()``. A loop's or call's own event, which spans its body's
    kernels, is among them (names ``while...``, ``call...``, ``conditional...``)."""
    from jax._src.lib import _profile_data

    with tempfile.TemporaryDirectory() as d:
        jax.profiler.start_trace(d)
        for _ in range(calls):
            call()
        jax.profiler.stop_trace()
        path = glob.glob(os.path.join(d, "**", "*.xplane.pb"), recursive=True)[0]
        prof = _profile_data.ProfileData.from_file(path)
    per_kernel = collections.Counter()
    for plane in prof.planes:
        for line in plane.lines:
            if "Eigen" not in line.name and "CpuClient" not in line.name:
                continue  # kernels run on XLA's worker threads
            for ev in line.events:
                if "ThunkExecutor" not in ev.name:
                    per_kernel[ev.name] += ev.duration_ns
    return per_kernel


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="hide-and-seek")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--calls", type=int, default=10)
    ap.add_argument("--top", type=int, default=20)
    a = ap.parse_args(argv)
    env = make(a.env)
    key = jax.random.PRNGKey(0)
    keys = jax.random.split(key, a.batch)
    states = jax.vmap(env.sample_initial_state)(keys)
    actions = jax.vmap(env.random_actions)(keys)
    step = jax.jit(jax.vmap(env.step))
    hlo = step.lower(keys, states, actions, states).compile().as_text()
    for _ in range(3):
        jax.block_until_ready(step(keys, states, actions, states))
    t = time.perf_counter()
    for _ in range(a.calls):
        jax.block_until_ready(step(keys, states, actions, states))
    wall = (time.perf_counter() - t) / a.calls
    per_kernel = kernel_times(lambda: jax.block_until_ready(step(keys, states, actions, states)),
                              a.calls)
    # a loop's (or small call's) event may span its body's kernels: shown, not summed
    loops = {n: ns for n, ns in per_kernel.items() if re.match(r"(while|call)\b", n)}
    total = sum(ns for n, ns in per_kernel.items() if n not in loops) / a.calls / 1e6
    print(f"{a.env}, batch {a.batch}, jax {jax.__version__}: {wall * 1e3:.1f} ms per step "
          f"untraced ({a.batch / wall / 1e3:.0f}k env steps/s); kernels {total:.1f} ms traced "
          "(summed over threads)")
    for n, ns in loops.items():
        print(f"  loop {n}: {ns / a.calls / 1e6:.2f} ms (its own event; body kernels listed too)")
    for n in loops:
        del per_kernel[n]
    by_kind = collections.Counter()
    for name, ns in per_kernel.items():
        by_kind[re.sub(r"[.\d]+$", "", name)] += ns
    print("by kind:", ", ".join(f"{k} {v / a.calls / 1e6:.2f}"
                                for k, v in by_kind.most_common(6)))
    print(f"{'ms':>7}  kernel (shape, operation)")
    for name, ns in per_kernel.most_common(a.top):
        m = re.search(r"%" + re.escape(name) + r" = (\S+) .*?op_name=\"([^\"]*)\"", hlo)
        where = f"{m.group(1)} {m.group(2).split('/')[-1]}" if m else ""
        print(f"{ns / a.calls / 1e6:7.3f}  {name} ({where})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
