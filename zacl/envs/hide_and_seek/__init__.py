"""Hide-and-seek quadrant game in pure JAX (see ``docs/hide_and_seek.md``)."""

from zacl.envs.hide_and_seek.env import (
    AGENT_FEATURES,
    GLOBAL_FEATURES,
    OBJECT_FEATURES,
    HideAndSeek,
    HideAndSeekConfig,
    HNSState,
    HNSStats,
    make_hide_and_seek,
    make_ramp_use,
)

__all__ = ["AGENT_FEATURES", "GLOBAL_FEATURES", "OBJECT_FEATURES", "HNSState", "HNSStats",
           "HideAndSeek", "HideAndSeekConfig", "make_hide_and_seek", "make_ramp_use"]
