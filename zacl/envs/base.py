"""The environment protocol every zacl game implements.

A zacl environment is a two-team zero-sum game with discrete actions. The object holds only
static configuration (counts, sizes, horizon); every method is a pure function of its
arguments, so a single environment is written once and batched with ``jax.vmap``.

Agents are laid out team by team: agents ``0 .. team_sizes[0]-1`` form team 0, the rest
team 1. Rewards are per team (shape ``(2,)``) and must sum to zero (the protocol tests in
``tests/test_envs.py`` check it for every registered env).

What a new game implements (see :class:`TeamEnv`):

- ``sample_initial_state(key)``: a draw from the default initial distribution rho_0;
- ``step_env(key, state, actions)``: one transition *without* reset, returning
  ``(next_state, team_rewards, terminated, truncated, info)``;
- ``observe(state)``: per-agent observations ``(num_agents, obs_dim)``;
- ``global_state(state)``: the critic's input ``(global_dim,)``;
- ``state_vector(state)``: the flat vector the curriculum's distance test uses;
- ``check_state(state)``: host-side validation of a user-supplied state.

The base class builds ``reset``, ``reset_to_state`` and ``step`` (with automatic reset to a
*supplied* state) on top of those, so every episode start inside a rollout can come from
the curriculum.
"""

from __future__ import annotations

import abc
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

State = Any  # a pytree of arrays (usually a flax.struct.dataclass)


class StepResult(NamedTuple):
    """What ``TeamEnv.step`` returns for one environment."""

    obs: jax.Array  # (num_agents, obs_dim), of the state after any automatic reset
    state: State  # the state after any automatic reset
    reward: jax.Array  # (2,) team rewards of this transition
    terminated: jax.Array  # () bool: the episode ended in a terminal state (no bootstrap)
    truncated: jax.Array  # () bool: the episode hit its time limit (bootstrap the value)
    final_global: jax.Array  # (global_dim,) critic input of the pre-reset next state
    info: dict


class InvalidStateError(ValueError):
    """A state handed to ``reset_to_state`` is malformed or outside the game."""


class TeamEnv(abc.ABC):
    """Base class of two-team zero-sum environments with discrete actions."""

    #: registry name, set by subclasses
    name: str = "env"
    #: number of agents in team 0 and team 1
    team_sizes: tuple[int, int]
    #: number of discrete actions per agent
    num_actions: int
    #: per-agent observation length
    obs_dim: int
    #: critic input length
    global_dim: int
    #: length of ``state_vector``
    state_vector_dim: int
    #: episode length limit (a truncation, not a termination)
    horizon: int
    #: True when every episode lasts exactly ``horizon`` steps: no termination, and every
    #: start (rho_0, ``episode_start``, every sampler's) has its clock at 0. A rollout of
    #: ``horizon`` steps then ends every episode on its last step and no other, so the
    #: learner draws episode starts for that step only (the same draws)
    fixed_episode_length: bool = False
    #: human-readable team names, e.g. ("predator", "prey")
    team_names: tuple[str, str] = ("team0", "team1")
    #: least and greatest team-0 reward of one step, or None if unbounded or unknown; PFSP
    #: maps episodic returns to win rates with it
    reward_bounds: tuple[float, float] | None = None
    #: training-config defaults for this game (``TrainConfig`` field -> value), applied
    #: before the user's ``--set`` overrides; e.g. hide-and-seek's paper Table 3
    config_defaults: dict = {}

    # ---- to implement -------------------------------------------------------------------
    @abc.abstractmethod
    def sample_initial_state(self, key: jax.Array) -> State: ...

    # ---- optional: the uniform curriculum's states --------------------------------------
    def sample_uniform_state(self, key: jax.Array) -> State:
        """A state drawn uniformly over the game's valid state space (not rho_0), for the
        ``uniform`` curriculum ablation."""
        raise NotImplementedError(f"{type(self).__name__} has no uniform state sampler")

    # ---- optional: where things are (for ``zacl density``) ------------------------------
    def entity_names(self) -> tuple[str, ...]:
        """Names of the entities :meth:`entity_positions` places (empty: not supported)."""
        return ()

    def entity_positions(self, state: State) -> jax.Array:
        """(E, 2) positions of the entities named by :meth:`entity_names`."""
        raise NotImplementedError(f"{type(self).__name__} does not place its entities")

    def arena_bounds(self) -> tuple[float, float]:
        """Least and greatest coordinate of the (square) arena, for plots."""
        raise NotImplementedError(f"{type(self).__name__} has no arena bounds")

    @abc.abstractmethod
    def step_env(self, key: jax.Array, state: State, actions: jax.Array):
        """One transition without reset: ``(next_state, reward, terminated, truncated, info)``."""

    @abc.abstractmethod
    def observe(self, state: State) -> jax.Array: ...

    @abc.abstractmethod
    def global_state(self, state: State) -> jax.Array: ...

    @abc.abstractmethod
    def state_vector(self, state: State) -> jax.Array: ...

    @abc.abstractmethod
    def check_state(self, state: State) -> None:
        """Raise :class:`InvalidStateError` if ``state`` is not a valid state of this game."""

    # ---- provided -----------------------------------------------------------------------
    @property
    def num_agents(self) -> int:
        return self.team_sizes[0] + self.team_sizes[1]

    @property
    def action_dims(self) -> tuple[int, ...]:
        """Sizes of each agent's action heads.

        The default is one head of ``num_actions``, and ``step_env`` takes actions of shape
        ``(num_agents,)``. A multi-discrete game (hide-and-seek: x force, y force, torque,
        grab, lock) overrides this with several heads and takes ``(num_agents, heads)``.
        """
        return (self.num_actions,)

    def random_actions(self, key: jax.Array) -> jax.Array:
        """Uniformly random actions for one environment, shaped as ``step_env`` takes them."""
        dims = self.action_dims
        # one uniform per head and a floor: cheaper than randint or Gumbel sampling on CPU
        if len(dims) == 1:
            u = jax.random.uniform(key, (self.num_agents,))
            return jnp.minimum((u * dims[0]).astype(jnp.int32), dims[0] - 1)
        u = jax.random.uniform(key, (self.num_agents, len(dims)))
        hi = jnp.asarray(dims, jnp.int32)
        return jnp.minimum((u * hi).astype(jnp.int32), hi - 1)

    @property
    def team_slices(self) -> tuple[slice, slice]:
        n0 = self.team_sizes[0]
        return slice(0, n0), slice(n0, self.num_agents)

    def reset(self, key: jax.Array) -> tuple[jax.Array, State]:
        state = self.sample_initial_state(key)
        return self.observe(state), state

    def reset_to_state(self, state: State, validate: bool = True) -> tuple[jax.Array, State]:
        """Start an episode from ``state``.

        With ``validate`` (the default) the state is checked on the host first and a
        malformed state (wrong shapes, NaN, outside the arena) raises
        :class:`InvalidStateError`. Inside jitted code pass ``validate=False``.
        """
        if validate:
            self.check_state(state)
        return self.observe(state), state

    def step(
        self, key: jax.Array, state: State, actions: jax.Array, reset_state: State
    ) -> StepResult:
        """Step, and if the episode ended restart it from ``reset_state``."""
        next_state, reward, terminated, truncated, info = self.step_env(key, state, actions)
        done = jnp.logical_or(terminated, truncated)
        final_global = self.global_state(next_state)
        state_out = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, next_state)
        return StepResult(
            self.observe(state_out), state_out, reward, terminated, truncated, final_global, info
        )

    def episode_start(self, state: State) -> State:
        """Turn a visited state into the start of a new episode (e.g. reset its clock).

        The curriculum stores visited states through this, so that an episode restarted from
        the buffer gets the full horizon. The default is the identity.
        """
        return state

    def state_spec(self) -> State:
        """A state of the right shapes and dtypes (``jax.ShapeDtypeStruct`` leaves)."""
        return jax.eval_shape(self.sample_initial_state, jax.random.PRNGKey(0))


def check_state_shapes(env: TeamEnv, state: State) -> None:
    """Compare a state's tree structure, shapes and dtypes against ``env.state_spec()``."""
    spec = env.state_spec()
    try:
        leaves, treedef = jax.tree.flatten(state)
    except Exception as e:  # pragma: no cover - flatten rarely fails
        raise InvalidStateError(f"{env.name}: state is not a pytree: {e}") from e
    spec_leaves, spec_def = jax.tree.flatten(spec)
    if treedef != spec_def:
        raise InvalidStateError(
            f"{env.name}: state has structure {treedef}, expected {spec_def}"
        )
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(spec)[0]]
    for path, leaf, want in zip(paths, leaves, spec_leaves, strict=True):
        shape = np.shape(leaf)
        if tuple(shape) != tuple(want.shape):
            raise InvalidStateError(
                f"{env.name}: state field {path} has shape {tuple(shape)}, "
                f"expected {tuple(want.shape)}"
            )
        if jnp.issubdtype(want.dtype, jnp.floating) and not isinstance(leaf, jax.core.Tracer):
            if not np.all(np.isfinite(np.asarray(leaf))):
                raise InvalidStateError(f"{env.name}: state field {path} holds NaN or inf")


def typed_kwargs(config_cls, kwargs: dict, what: str) -> dict:
    """Check env parameters against the dataclass ``config_cls``'s field types (an integral
    float counts as an int, so ``horizon=1e2`` works and ``horizon=80.5`` is refused);
    ``what`` names the game in the errors."""
    import dataclasses

    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    out = {}
    for key, value in kwargs.items():
        if key not in fields:
            raise ValueError(f"unknown {what} parameter {key!r} (known: {', '.join(fields)})")
        want = type(fields[key].default)
        if want is bool:
            ok = isinstance(value, bool | np.bool_)
        elif want is int:
            ok = isinstance(value, int | np.integer) and not isinstance(value, bool)
            if isinstance(value, float) and value.is_integer():
                value, ok = int(value), True
        elif want is float:
            ok = isinstance(value, int | float | np.number) and not isinstance(value, bool)
            value = float(value) if ok else value
        else:
            ok = isinstance(value, want)
        if not ok:
            raise ValueError(f"{what} parameter {key} must be {want.__name__}, got {value!r}")
        out[key] = value
    return out


def where_batch(cond, a, b):
    """``where`` over two batches of env states (pytrees whose leaves have the batch on
    axis 0): per batch entry ``a`` where ``cond`` (B,) holds, else ``b``."""
    return jax.tree.map(
        lambda x, y: jnp.where(cond.reshape(cond.shape + (1,) * (x.ndim - 1)), x, y), a, b
    )


def take_rows(x, order):
    """``x[order]`` for a static integer array ``order`` (e.g. (num_agents, num_entities):
    the entities in the order each agent sees them), built from slices of ``x``: each
    row's runs of consecutive indices are sliced and concatenated. The same values as the
    gather ``x[order]``, which XLA:CPU compiles to element-by-element code: in a ZACL
    iteration the rollout's observation kernel (f32[100,4,42]) went from a 9.9-11.7 ms
    gather to a 3.8 ms copy (one core, ``benchmarks/iteration_kernels.py``)."""
    order = np.asarray(order)
    rows = []
    for row in order.reshape(-1, order.shape[-1]):
        runs, start = [], 0
        for k in range(1, len(row) + 1):
            if k == len(row) or row[k] != row[k - 1] + 1:
                runs.append(x[int(row[start]):int(row[k - 1]) + 1])
                start = k
        rows.append(runs[0] if len(runs) == 1 else jnp.concatenate(runs))
    return jnp.stack(rows).reshape(order.shape + x.shape[1:])
