"""Environments: the protocol (:mod:`zacl.envs.base`) and a registry by name.

>>> from zacl.envs import make, register
>>> env = make("predator-prey", num_obstacles=3)

Register your own game with ``register("my-game", factory)``; ``factory(**kwargs)`` must
return a :class:`~zacl.envs.base.TeamEnv`.
"""

from __future__ import annotations

from collections.abc import Callable

from zacl.envs.base import InvalidStateError, StepResult, TeamEnv
from zacl.envs.games import register_games
from zacl.envs.predator_prey import PredatorPrey, make_paper, make_sacl

_REGISTRY: dict[str, Callable[..., TeamEnv]] = {}


def register(name: str, factory: Callable[..., TeamEnv], overwrite: bool = False) -> None:
    """Make ``factory`` available as ``make(name, **kwargs)``."""
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"environment {name!r} is already registered")
    _REGISTRY[name] = factory


def make(name: str, **kwargs) -> TeamEnv:
    """Build a registered environment; unknown names raise ``KeyError`` listing the known ones."""
    if name not in _REGISTRY:
        raise KeyError(f"unknown env {name!r}; registered: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](**kwargs)


def registered() -> list[str]:
    return sorted(_REGISTRY)


register("predator-prey", make_paper)
register("predator-prey-sacl", make_sacl)
register_games(register)  # rps, biased-rps, grid-pursuit

__all__ = ["InvalidStateError", "PredatorPrey", "StepResult", "TeamEnv", "make", "register",
           "registered"]

from zacl.envs.hide_and_seek import make_hide_and_seek, make_ramp_use  # noqa: E402

register("hide-and-seek", make_hide_and_seek)
register("hide-and-seek-ramp-use", make_ramp_use)
