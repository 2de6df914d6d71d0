"""Test-wide settings: a persistent XLA compilation cache shared by the tests and the
subprocesses they start, so identical training programs compile once per session; and one
device for the ``zacl train`` processes they start (``ZACL_DEVICES=1``): the tests run side
by side on every core already, and what they check was written for one device. The
default split over every core has its own tests (tests/test_data_parallel.py), which set
``ZACL_DEVICES`` themselves."""

import os
import tempfile

import jax

CACHE = os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", os.path.join(tempfile.gettempdir(), f"zacl-test-xla-{os.getuid()}")
)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("ZACL_DEVICES", "1")
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core, at most 4. Most of a test's time is XLA compiling on
    one thread, so workers scale with cores; each holds its compiled programs (up to a few
    GB), so more would cost memory for little time."""
    return max(1, min(os.cpu_count() or 1, 4))
