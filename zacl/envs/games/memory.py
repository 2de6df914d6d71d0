"""A memory task as a two-team game: the cue is shown once, the reward comes later.

At ``t = 0`` both agents see a cue (one of ``num_actions`` values, one-hot); from ``t = 1``
on the cue is hidden (the observation's cue block is zero) and only the clock ``t / horizon``
is shown. At ``t = delay`` the recaller (team 0) is paid +1 if its action names the cue and
-1 otherwise; the adversary (team 1, whose actions change nothing) gets the negative, so
the game stays zero-sum. The episode ends (terminated) after that step, ``horizon = delay +
1`` steps in all; actions at other steps are ignored.

A feed-forward policy cannot do better than chance at ``t = delay`` (expected return
``(2 - num_actions) / num_actions``, 0 for two cues); a policy with memory can reach +1. The
critics see the cue in the global state (centralised critics). Used by the recurrent-policy
tests (``tests/test_recurrent.py``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from zacl.envs.base import InvalidStateError, TeamEnv, check_state_shapes


@struct.dataclass
class MemoryState:
    t: jax.Array  # () int32
    cue: jax.Array  # () int32 in [0, num_actions)


class MemoryCue(TeamEnv):
    """Cue at ``t = 0``, answer at ``t = delay`` (see the module docstring)."""

    team_names = ("recaller", "adversary")
    team_sizes = (1, 1)
    config_defaults = {"num_envs": 64, "hidden": (32,), "rollout_len": 20, "chunk_len": 10,
                       "lr": 3e-3, "epochs": 4, "minibatches": 2, "gamma": 1.0}

    def __init__(self, name: str = "memory-cue", delay: int = 4, num_actions: int = 2):
        if delay < 1:
            raise ValueError(f"delay must be >= 1, got {delay}")
        if num_actions < 2:
            raise ValueError(f"num_actions must be >= 2, got {num_actions}")
        self.name, self.delay, self.num_actions = name, int(delay), int(num_actions)
        self.horizon = self.delay + 1
        self.obs_dim = self.num_actions + 1
        self.global_dim = self.num_actions + 1
        self.state_vector_dim = 2
        self.reward_bounds = (-1.0, 1.0)

    def sample_initial_state(self, key):
        cue = jax.random.randint(key, (), 0, self.num_actions)
        return MemoryState(t=jnp.zeros((), jnp.int32), cue=cue.astype(jnp.int32))

    def step_env(self, key, state, actions):
        del key
        at_answer = state.t == self.delay
        right = jnp.asarray(actions)[0] == state.cue
        r = jnp.where(at_answer, jnp.where(right, 1.0, -1.0), 0.0).astype(jnp.float32)
        nxt = state.replace(t=state.t + 1)
        terminated = nxt.t >= self.horizon
        return nxt, jnp.stack([r, -r]), terminated, jnp.zeros((), bool), {}

    def _clock(self, state):
        return (state.t.astype(jnp.float32) / self.horizon)[None]

    def observe(self, state):
        cue = jax.nn.one_hot(state.cue, self.num_actions) * (state.t == 0)
        return jnp.broadcast_to(jnp.concatenate([cue, self._clock(state)]), (2, self.obs_dim))

    def global_state(self, state):
        return jnp.concatenate([jax.nn.one_hot(state.cue, self.num_actions),
                                self._clock(state)])

    def state_vector(self, state):
        return jnp.stack([state.cue, state.t]).astype(jnp.float32)

    def check_state(self, state):
        check_state_shapes(self, state)
        t, cue = int(np.asarray(state.t)), int(np.asarray(state.cue))
        if not 0 <= t <= self.delay or not 0 <= cue < self.num_actions:
            raise InvalidStateError(f"{self.name}: t={t}, cue={cue} outside t in "
                                    f"[0, {self.delay}], cue in [0, {self.num_actions})")

    def episode_start(self, state):
        return state.replace(t=jnp.zeros_like(state.t))
