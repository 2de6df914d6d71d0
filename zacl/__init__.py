"""zacl: automatic curricula over initial states for two-team zero-sum multi-agent RL."""

import os as _os
from importlib import metadata as _metadata

__version__ = "0.2.0"


def _jaxlib_older_than(major: int, minor: int) -> bool:
    try:
        parts = _metadata.version("jaxlib").split(".")
        return (int(parts[0]), int(parts[1])) < (major, minor)
    except Exception:  # not installed the usual way: leave XLA alone
        return False


# XLA's concurrency-optimised CPU scheduler deadlocks on our vmapped multi-critic update with
# jax 0.10.x (the call never returns, all threads idle; seen on 2-core CPUs with 3 critics per
# team). jax 0.12 does not hang and is faster with the scheduler on, so the flag is only set for
# jaxlib < 0.11, before JAX creates its CPU backend, and only if the user has not chosen.
_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"
if _jaxlib_older_than(0, 11) and _FLAG not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + f" {_FLAG}=false").strip()
