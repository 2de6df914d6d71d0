"""zacl: automatic curricula over initial states for two-team zero-sum multi-agent RL."""

import os as _os

__version__ = "0.1.0"

# XLA's concurrency-optimised CPU scheduler deadlocks on our vmapped multi-critic update with
# jax 0.10.x (the call never returns, all threads idle; seen on 2-core CPUs, m = 3 critics).
# Turning it off is harmless elsewhere. It must be set before JAX creates its CPU backend,
# and only if the user has not chosen a value.
_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"
if _FLAG not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + f" {_FLAG}=false").strip()
