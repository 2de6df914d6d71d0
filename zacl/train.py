"""The host loop around the pure iteration: progress, logs, checkpoints, resume, Ctrl-C.

A run directory holds:

- ``config.json``: the fully resolved configuration, seeds and step budget;
- ``metrics.jsonl``: one JSON object per log point (one per jitted call);
- ``checkpoint.npz``: the whole vmapped training state (plain arrays, no pickle), written
  atomically every ``checkpoint_every`` iterations, at least every ``checkpoint_minutes``
  of training, at the end and on a signal; its meta holds the iteration, a fingerprint of
  the config (:mod:`zacl.rundir`) and the metrics of a log interval it cuts;
- ``summary.json``: written atomically at the end (env steps, wall time, throughput,
  evaluation);
- ``.lock``: the run's exclusive lock (see :class:`zacl.rundir.RunLock`);
- ``tb/``: TensorBoard events when ``tensorboardX`` is installed;
- ``wandb/``: the Weights & Biases run's local files with ``wandb_project`` (``--wandb``),
  unless ``WANDB_DIR`` says where.

Resuming continues exactly: the iteration is a pure function of the checkpointed state, so
N steps and then a resume to 2N gives the same parameters as 2N in one go. Log points are at
multiples of ``iters_per_call`` (and at the end and PSRO's generations) whatever cut the
calls short, so an interrupted and resumed run writes the same log records; a run stopped
at a budget N that is not a log point ends with a record at N, so its resumed log splits
that interval in two.
Failures are exceptions with one-line messages: :class:`RunDirError`, :class:`ConfigError`,
:class:`NonFiniteError` (exit status 3 in the CLI), :class:`Interrupted` (130 / 143).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import signal
import sys
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from zacl import __version__, checkpoint
from zacl.config import ENV_SPLIT_SCHEMES, SCHEMES, ConfigError, TrainConfig, validate
from zacl.envs import make
from zacl.rundir import (
    LOCK_FILE,
    RunDirError,
    RunLock,
    available_memory,
    clean_temp_files,
    fingerprint,
    fingerprint_diff,
    gib,
    holder,
    is_locked,
    json_record,
    write_atomic,
)
from zacl.trainer import Trainer, TrainState

__all__ = ["Run", "RunDirError", "NonFiniteError", "train", "load_run", "load_state",
           "check_new_run_dir", "evaluate_run", "format_summary", "auto_devices",
           "YNN_OPTION", "ynnpack_off_options"]

CONFIG_FILE, METRICS_FILE, CKPT_FILE, SUMMARY_FILE = (
    "config.json", "metrics.jsonl", "checkpoint.npz", "summary.json")


def auto_devices(cfg: TrainConfig, seeds: int, available: int | None = None):
    """How ``zacl train`` spreads a run over ``available`` local devices (default: all of
    ``jax.devices()``; on a CPU the cores, which the CLI exposes as host devices) when the
    user does not set ``devices``. Returns ``(cfg, why)``: ``cfg`` with ``devices`` and
    ``shard`` chosen, and a line that says so (None when it stays on one device).

    - Whole seeds per device (``shard=seeds``) when the seeds split evenly over two or more
      devices: the same results as on one device, up to float rounding.
    - Otherwise each seed's envs split over the devices (``shard=envs``, data-parallel; not
      bit-identical to one device, see docs/design.md) for the self-play schemes (mappo,
      zacl, selfplay, rnad), over the most devices that divide ``num_envs``.
    - Otherwise (FSP, PFSP, PSRO with one seed, or envs that do not split) one device.
    Both splits measured faster than one device on the 2-core VM (README, "Speed")."""
    n = len(jax.devices()) if available is None else available
    if cfg.devices != 1 or n < 2:
        return cfg, None

    def most(k: int) -> int:  # the most devices (<= n) that split k evenly
        return max(d for d in range(1, n + 1) if k % d == 0)

    d = most(seeds)
    if d > 1:
        return (dataclasses.replace(cfg, devices=d, shard="seeds"),
                f"{d} devices, {seeds // d} seed(s) each (--set devices=1 for one device)")
    d = most(cfg.num_envs)
    if d > 1 and SCHEMES[cfg.algo] in ENV_SPLIT_SCHEMES:
        return (dataclasses.replace(cfg, devices=d, shard="envs"),
                f"{d} devices, each seed's {cfg.num_envs} envs split over them "
                f"(shard=envs; --set devices=1 for one device)")
    return cfg, None


@dataclasses.dataclass
class Run:
    """Everything the host loop needs for one run directory."""

    cfg: TrainConfig
    seeds: int
    total_steps: int
    out: str
    #: (team, pool capacity) for an exploitability run; see zacl.evaluation.exploit
    frozen: tuple | None = None
    #: applied to the freshly initialised (vmapped) state, e.g. to load a frozen team
    init_hook: object = None

    def __post_init__(self):
        self.env, self.trainer = _shared_trainer(self.cfg, self.frozen)
        self.cfg = self.cfg.resolved()
        spi = self.trainer.steps_per_iteration
        self.total_iters = max(1, math.ceil(self.total_steps / spi))
        self.generations: list[int] = []  # PSRO: iterations at which generations end
        if self.trainer.scheme == "psro" and self.frozen is None:
            from zacl.zerosum import psro

            self.total_iters, self.generations = psro.plan(self.trainer, self.total_steps)
        self.mesh = None
        if self.cfg.devices > 1:
            devs = jax.devices()
            if len(devs) < self.cfg.devices:
                raise ConfigError("--set devices", f"asked for {self.cfg.devices} devices, "
                                  f"{len(devs)} available (on the CPU set XLA_FLAGS="
                                  "--xla_force_host_platform_device_count=N)")
            if self.trainer.axis is not None:  # shard = envs: each seed's envs split
                self.mesh = Mesh(np.array(devs[: self.cfg.devices]), (self.trainer.axis,))
                return
            if self.seeds % self.cfg.devices:
                raise ConfigError("--seeds", f"{self.seeds} seeds cannot be split evenly over "
                                  f"{self.cfg.devices} devices")
            self.mesh = Mesh(np.array(devs[: self.cfg.devices]), ("seeds",))

    def compiler_options(self) -> dict:
        """The XLA options the training program is compiled with: on the CPU, with
        ``cpu_ynnpack`` off, no fusions on YNNPACK (:func:`ynnpack_off_options`)."""
        if self.cfg.cpu_ynnpack or jax.default_backend() != "cpu":
            return {}
        return ynnpack_off_options()

    # ---- pure parts, batched over seeds ---------------------------------------------------
    def init_state(self):
        # One seed at a time, then stacked, each finished before the next starts. Inits
        # used to hang here (all threads idle); the one caught in a native stack was the
        # batched QR of the critic members' orthogonal initialisers waiting on XLA:CPU's
        # own thread pool (see zacl.networks.mlp.init_members, which now initialises the
        # members one by one). Vmapped seeds or two inits in flight put more such kernels
        # in flight at once.
        init = self.trainer.memo("jit init", lambda: jax.jit(self._seed_init()))
        per_seed = [jax.block_until_ready(init(jax.random.PRNGKey(self.cfg.seed + s)))
                    for s in range(self.seeds)]
        ts = jax.tree.map(lambda *x: jnp.stack(x), *per_seed)
        if self.init_hook is not None:
            ts = self.init_hook(ts)
        return self._place(ts)

    def _seed_init(self):
        """One seed's initialisation; data-parallel, every device initialises its envs."""
        if self.trainer.axis is None:
            return self.trainer.init

        def build():
            # the state's structure (one device's shapes), which the specs are read from
            local = jax.eval_shape(jax.shard_map(
                self.trainer.init, mesh=self.mesh, in_specs=PartitionSpec(),
                out_specs=PartitionSpec(), check_vma=False), jax.random.PRNGKey(0))
            return jax.shard_map(self.trainer.init, mesh=self.mesh, in_specs=PartitionSpec(),
                                 out_specs=self._specs(local, seed_axis=False), check_vma=False)

        return self.trainer.memo("sharded init", build)

    def _one_seed_shapes(self):
        """One seed's state as shapes (traced once per configuration)."""
        return self.trainer.memo("shapes", lambda: jax.eval_shape(self._seed_init(),
                                                                  jax.random.PRNGKey(0)))

    def state_shapes(self):
        """The shapes (and shardings) of :meth:`init_state`'s result, computed without
        initialising anything (one seed traced, the seed axis prepended)."""
        one = self._one_seed_shapes()
        sharding = self._sharding(one)
        if not isinstance(sharding, TrainState):  # None, or one sharding for every leaf
            sharding = jax.tree.map(lambda _: sharding, one)
        return jax.tree.map(lambda x, s: jax.ShapeDtypeStruct((self.seeds, *x.shape), x.dtype,
                                                              sharding=s), one, sharding)

    def _specs(self, ts, seed_axis: bool = True):
        """Per leaf of a training state its PartitionSpec under shard = envs: the envs'
        leaves (env states, observations, returns, recurrent carries) split on their env
        axis, everything else (networks, optimisers, the curriculum, pools) the same on
        every device."""
        lead = (None,) if seed_axis else ()
        split, whole = PartitionSpec(*lead, self.trainer.axis), PartitionSpec()
        per_env = {"env_state", "obs", "ep_return", "fresh"}
        specs = {}
        for f in dataclasses.fields(ts):
            v = getattr(ts, f.name)
            if f.name in per_env:
                specs[f.name] = jax.tree.map(lambda _: split, v)
            elif f.name == "hidden" and v is not None:  # the actors' and R-NaD's carries
                specs[f.name] = {k: jax.tree.map(lambda _, k=k: split if k != "opp" else whole,
                                                 x) for k, x in v.items()}
            else:
                specs[f.name] = jax.tree.map(lambda _: whole, v)
        return ts.replace(**specs)

    def _sharding(self, example=None):
        """The state's sharding: None on one device, one NamedSharding (seeds split) or,
        with shard = envs, one per leaf of ``example`` (a one-seed state or its shapes)."""
        if self.mesh is None:
            return None
        if self.trainer.axis is None:
            return NamedSharding(self.mesh, PartitionSpec("seeds"))
        if example is None:
            example = self._one_seed_shapes()
        return jax.tree.map(lambda p: NamedSharding(self.mesh, p), self._specs(example),
                            is_leaf=lambda x: isinstance(x, PartitionSpec))

    def _place(self, ts):
        if self.mesh is None:
            return ts
        return jax.device_put(ts, self._sharding())

    def chunk_fn(self, example=None, should_stop=None):
        """One jitted ``f(state, n) -> (state, metrics, done)`` running up to
        ``n <= iters_per_call`` iterations for every seed. The loop has a fixed length with
        the iterations past ``n`` skipped by ``lax.cond``, so a run compiles once whatever its
        step budget; metrics come back as (seeds, iters_per_call) arrays of which the first
        ``done`` columns count.

        The loop also stops early, at an iteration boundary, after the first iteration in
        which a metric or a parameter of any seed is not finite (metric ``nonfinite``), and,
        given ``should_stop`` (a host function returning a bool, asked once per iteration
        through ``io_callback``), when it says so: a signal or a due checkpoint then waits
        for one iteration, not for the whole call. Skipped iterations leave the state as it
        is, so ``done`` iterations here equal ``done`` iterations of any other call.

        Built (and traced) once per configuration, state shapes and ``should_stop``.
        """
        example = self.state_shapes() if example is None else example  # only its shapes
        key = ("chunk", should_stop, tuple((tuple(x.shape), str(x.dtype))
                                           for x in jax.tree.leaves(example)))
        return self.trainer.memo(key, lambda: self._build_chunk(example, should_stop))

    def _build_chunk(self, example, should_stop):
        k = self.cfg.iters_per_call
        step = jax.vmap(_checked(self.trainer.iterate))
        if self.trainer.axis is not None:  # data-parallel: each device its share of envs
            specs = self._specs(example)
            step = jax.shard_map(step, mesh=self.mesh, in_specs=(specs,),
                                 out_specs=(specs, PartitionSpec()), check_vma=False)
        metric_shapes = jax.eval_shape(step, example)[1]

        def skip(ts):
            return ts, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), metric_shapes)

        def body(carry, i, n):
            ts, done, bad = carry
            go = (i < n) & ~bad
            if should_stop is not None:
                from jax.experimental import io_callback

                # the first iteration always runs, so every call makes progress
                go = go & ((i == 0) | ~io_callback(should_stop,
                                                   jax.ShapeDtypeStruct((), jnp.bool_)))
            ts, metrics = jax.lax.cond(go, step, skip, ts)
            bad = bad | jnp.any(metrics["nonfinite"] > 0)
            return (ts, done + go.astype(jnp.int32), bad), metrics

        def chunk(ts, n):
            carry = (ts, jnp.int32(0), jnp.bool_(False))
            (ts, done, _), metrics = jax.lax.scan(lambda c, i: body(c, i, n), carry,
                                                  jnp.arange(k))
            return ts, jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), metrics), done

        return jax.jit(chunk, compiler_options=self.compiler_options() or None)

    # ---- files ----------------------------------------------------------------------------
    def path(self, name: str) -> str:
        return os.path.join(self.out, name)

    def config_record(self) -> dict:
        return {"zacl_version": __version__, "config": dataclasses.asdict(self.cfg),
                "seeds": self.seeds, "total_steps": self.total_steps,
                "steps_per_iteration": self.trainer.steps_per_iteration,
                "frozen": list(self.frozen) if self.frozen is not None else None,
                "env_params": env_params(self.env)}


def platform_record() -> dict:
    """What a result was computed with beyond the config: library versions and the CPU
    (float results differ between machines and versions; this says which ones)."""
    import platform
    from importlib import metadata

    libs = {}
    for name in ("jax", "jaxlib", "flax", "optax", "numpy"):
        try:
            libs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:  # pragma: no cover - always installed
            libs[name] = None
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")),
                       cpu)
    except OSError:
        pass
    return {"python": platform.python_version(), **libs, "cpu": cpu,
            "devices": [str(d) for d in jax.devices()]}


def _checked(iterate):
    """``iterate`` with one more metric, ``nonfinite``: 1.0 when any float metric, actor or
    critic parameter, optimiser state or value normaliser came out NaN or infinite (one
    reduction per iteration, on the device: no host sync)."""
    def step(ts):
        ts, metrics = iterate(ts)
        learned = (ts.actor_params, ts.critic_params, ts.actor_opt, ts.critic_opt, ts.vnorm)
        leaves = [x for x in jax.tree.leaves((metrics, learned))
                  if jnp.issubdtype(x.dtype, jnp.floating)]
        ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
        return ts, {**metrics, "nonfinite": (~ok).astype(jnp.float32)}

    return step


def env_params(env) -> dict | None:
    """Every parameter of ``env`` (its config dataclass as a dict), or None."""
    cfg = getattr(env, "cfg", None)
    return dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else None


def _jsonable(x):
    return list(x) if isinstance(x, tuple) else x


def check_new_run_dir(out: str, resume_hint: bool = False, keep=None) -> None:
    """Refuse an ``out`` that exists and is not an empty directory. ``resume_hint``: the
    caller has ``--resume`` (``zacl train``), suggested when ``out`` holds a zacl run.
    ``keep``: a predicate on file names that may stay (a best response's earlier records)."""
    if not os.path.exists(out):
        return
    if not os.path.isdir(out):
        raise RunDirError(f"--out: {out} exists and is not a directory; pick another directory")
    if is_locked(out):
        pid = holder(out)
        raise RunDirError(f"--out: {out} is in use by another zacl run "
                          f"({f'PID {pid}' if pid else 'another process'}); wait for it to "
                          "finish or pick another directory")
    if not [n for n in os.listdir(out) if n != LOCK_FILE and not (keep and keep(n))]:
        return  # empty, or left by a run killed before it wrote anything
    if os.path.isfile(os.path.join(out, CONFIG_FILE)):
        hint = (f"use --resume {out} to continue it, or pick another directory" if resume_hint
                else "pick another directory")
        raise RunDirError(f"--out: {out} already holds a zacl run ({hint})")
    raise RunDirError(f"--out: {out} is not empty and holds no zacl run; pick a new or empty "
                      "directory")


def load_run(out: str, total_steps: int | None = None) -> Run:
    """Rebuild a :class:`Run` from ``out/config.json`` (for resume and evaluation).

    Every way this can fail (no or unreadable config.json, a config edited to a bad value,
    env parameters this version cannot rebuild) raises :class:`RunDirError` or
    :class:`ConfigError` with a one-line message."""
    cpath = os.path.join(out, CONFIG_FILE)
    if not os.path.isfile(cpath):
        raise RunDirError(f"--resume: {out} is not a zacl run directory (no {CONFIG_FILE})")
    try:
        with open(cpath) as f:
            rec = json.load(f)
        cfg = TrainConfig.from_dict(rec["config"])
        seeds, steps = rec["seeds"], total_steps or rec["total_steps"]
        frozen = tuple(rec["frozen"]) if rec.get("frozen") else None
    except ConfigError:
        raise
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise RunDirError(f"--resume: {cpath} is not a valid zacl config ({type(e).__name__}: "
                          f"{e})") from None
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        raise RunDirError(f"--resume: {cpath}: seeds must be a whole number >= 1, got {seeds!r}")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise RunDirError(f"--resume: {cpath}: total_steps must be a whole number >= 1, got "
                          f"{steps!r}")
    validate(cfg)
    env_kwargs = dict(cfg.env_kwargs)
    saved = rec.get("env_params")
    try:
        if saved is None:
            # A run made before env parameters were recorded (v0.1): rebuild its env with the
            # defaults of that time where they have changed since.
            old = getattr(make(cfg.env, **env_kwargs), "legacy_kwargs", dict)()
            env_kwargs = {**old, **env_kwargs}
        cfg = dataclasses.replace(cfg, env_kwargs=env_kwargs)
        now = env_params(make(cfg.env, **env_kwargs))
    except (TypeError, ValueError, KeyError) as e:
        if isinstance(e, ConfigError):
            raise
        raise RunDirError(f"--resume: {cpath}: cannot build its env ({e})") from None
    if saved is not None and now is not None:
        # A parameter added since the run was made is taken at its default (new parameters
        # default to the old behaviour, or their env's legacy_kwargs says otherwise).
        diff = sorted(k for k in saved if _jsonable(saved[k]) != _jsonable(now.get(k)))
        if diff:
            what = ", ".join(f"{k}: run {saved.get(k)!r}, now {now.get(k)!r}" for k in diff)
            raise RunDirError(f"RUN_DIR: {out} was made with other {cfg.env} parameters "
                              f"({what}); its config.json was edited, or this zacl version cannot "
                              "rebuild its env")
    try:
        return Run(cfg, seeds, steps, out, frozen=frozen)
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError | RunDirError):
            raise
        raise RunDirError(f"--resume: {cpath}: cannot build the run ({e})") from None


def read_checkpoint(run: Run):
    """The checkpointed (vmapped) state of ``run`` and its meta, checked against the run's
    config. Raises :class:`RunDirError` (one line) for a missing, damaged or foreign file,
    and for a checkpoint whose fingerprint names another config."""
    path = run.path(CKPT_FILE)
    try:
        # Buffers of runs made before v0.2 have no insertion iterations (their age reads 0).
        ts, meta = checkpoint.load(path, run.state_shapes(), optional=(".born",))
    except checkpoint.CheckpointError as e:  # names the file
        raise RunDirError(f"RUN_DIR: {e}") from None
    stored = meta.get("fingerprint")
    if stored is not None:  # checkpoints of zacl < 0.3 have none
        diff = fingerprint_diff(stored, fingerprint(run.config_record()))
        if diff:
            raise RunDirError(f"RUN_DIR: {path} was trained with another config than "
                              f"{run.path(CONFIG_FILE)} says (differs in {', '.join(diff)}); "
                              "restore the config or start a new run")
    return ts, meta


def load_state(run: Run):
    """The checkpointed (vmapped) training state of ``run`` and its meta dict."""
    ts, meta = read_checkpoint(run)
    return run._place(jax.tree.map(jnp.asarray, ts)), meta


def _log_record(run: Run, iteration: int, metrics: dict, wall: float, dt: float,
                n_steps: int, extra_steps: int = 0) -> dict:
    """Reduce the stacked metrics of one call (seeds, iters) to one JSON record."""
    m = {k: np.asarray(v, np.float64) for k, v in metrics.items()}
    rec = {"iteration": iteration,
           "env_steps": iteration * run.trainer.steps_per_iteration + extra_steps,
           "wall_s": round(wall, 3), "sps": round(n_steps / dt, 1)}
    episodes = m.pop("episodes").sum(axis=1)  # per seed
    for k in [k for k in m if k.startswith("ep/")]:  # sums over finished episodes
        rec[k] = float((m.pop(k).sum(axis=1) / np.maximum(episodes, 1)).mean())
    per_seed = {}
    for name in run.env.team_names:
        eps = m.pop(f"{name}/episodes").sum(axis=1)
        ret = m.pop(f"{name}/return_sum").sum(axis=1) / np.maximum(eps, 1)
        rec[f"{name}_return"] = float(ret.mean())
        per_seed[f"{name}_return"] = [float(x) for x in ret]
    rec["episodes"] = float(episodes.sum())
    from_buffer, starts = m.pop("from_buffer").sum(axis=1), m.pop("starts").sum(axis=1)
    rec["from_buffer_frac"] = float((from_buffer / np.maximum(starts, 1)).mean())
    if "buffer/size" in m:  # a curriculum that keeps states (all but none and uniform)
        last = {k: m.pop(k)[:, -1] for k in ("buffer/size", "buffer/mean_score")}
        rec["buffer_size"] = float(last["buffer/size"].mean())
        rec["buffer_mean_score"] = float(last["buffer/mean_score"].mean())
        per_seed["buffer_size"] = [float(x) for x in last["buffer/size"]]
    else:
        rec["buffer_size"], rec["buffer_mean_score"] = 0.0, 0.0
    for k, v in m.items():
        rec[k] = float(v.mean())
    rec["per_seed"] = per_seed
    return rec


def _phase_input(rec: dict, from_eval: bool) -> dict:
    """What the phase detector reads from a log record: the training episodes' statistics,
    or (``phase_eval_episodes > 0``) those of the evaluation episodes from rho_0. A record
    without evaluation keys (logged before the option was turned on for a resumed run) is
    read as it is."""
    if not from_eval or not any(k.startswith("eval/") for k in rec):
        return rec
    return {"env_steps": rec["env_steps"],
            **{k[len("eval/"):]: v for k, v in rec.items() if k.startswith("eval/")}}


def _progress(total: int, initial: int, enabled: bool):
    """The progress bar (on stderr); follows the terminal's width, or is 80 columns wide
    where the terminal reports fewer than 20 (a 0-column terminal would hide it)."""
    import sys

    from tqdm import tqdm

    try:
        cols = os.get_terminal_size(sys.stderr.fileno()).columns
    except (AttributeError, ValueError, OSError):  # not a terminal: tqdm's own default
        cols = None
    narrow = cols is not None and cols < 20
    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, disable=not enabled,
                dynamic_ncols=not narrow, ncols=80 if narrow else None, smoothing=0.3)


class LoggerError(RuntimeError):
    """An optional logger that was asked for (``--wandb``) cannot start (one-line message)."""


WANDB_HINT = ("--wandb: needs the wandb package: pip install wandb (from a zacl checkout: "
              "pip install '.[wandb]')")


class _Writers:
    """The optional scalar loggers: TensorBoard (``tb/``, when tensorboardX is installed)
    and a Weights & Biases run. Both get every float of a log record, against env steps."""

    def __init__(self, tb, wb):
        self.tb, self.wb = tb, wb

    def log(self, rec: dict) -> None:
        scalars = {k: v for k, v in rec.items() if isinstance(v, float)}
        if self.tb is not None:
            for key, val in scalars.items():
                self.tb.add_scalar(key, val, rec["env_steps"])
        if self.wb is not None:
            self.wb.log({**scalars, "env_steps": rec["env_steps"]})

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
        if self.wb is not None:
            self.wb.finish()


def _wandb_run(out: str, project: str, config: dict | None):
    """A W&B run named after the run directory, its files under ``$WANDB_DIR`` or ``out``
    (``out/wandb/``), charted against ``env_steps``."""
    try:
        import wandb
    except ImportError:
        raise LoggerError(WANDB_HINT) from None
    try:
        wb = wandb.init(project=project, name=os.path.basename(os.path.abspath(out)),
                        config=config, dir=os.environ.get("WANDB_DIR") or out,
                        settings=wandb.Settings(console="off", quiet=True))
    except Exception as e:  # no login, no network, a bad project name, ...
        raise LoggerError(f"--wandb: cannot start a W&B run ({' '.join(str(e).split())}); "
                          "run `wandb login`, or set WANDB_MODE=offline") from None
    wb.define_metric("env_steps")
    wb.define_metric("*", step_metric="env_steps")
    return wb


def _writer(out: str, wandb_project: str | None = None, config: dict | None = None):
    """The run's scalar loggers, or None when there are none."""
    wb = _wandb_run(out, wandb_project, config) if wandb_project is not None else None
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        tb = None
    else:
        tb = SummaryWriter(os.path.join(out, "tb"))
    return None if tb is None and wb is None else _Writers(tb, wb)


def _truncate_metrics(path: str, iteration: int) -> None:
    """Drop log records past the checkpoint (written after it, before an interruption)."""
    if not os.path.exists(path):
        return
    keep = []
    with open(path) as f:
        for ln in f:
            try:
                if json.loads(ln)["iteration"] <= iteration:
                    keep.append(ln)
            except (ValueError, KeyError, TypeError):  # a line cut short by a hard kill
                continue
    write_atomic(path, "".join(keep))


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal (``signum``: SIGINT or SIGTERM). ``checkpointed``:
    the checkpoint holds all work done (a first signal); False after a second signal, which
    stops at once with the work since the last checkpoint lost."""

    def __init__(self, signum: int, checkpointed: bool = True):
        super().__init__(signum)
        self.signum, self.checkpointed = signum, checkpointed

    @property
    def exit_code(self) -> int:
        return 128 + self.signum  # 130 for SIGINT, 143 for SIGTERM


class NonFiniteError(RuntimeError):
    """Training produced a NaN or an infinity; the checkpoint holds the last good state."""

    exit_code = 3


class _Signals:
    """SIGINT and SIGTERM for the whole of :func:`train` (training, evaluation, summary).

    The first sets ``signum``: the running jitted call stops at its next iteration boundary,
    the loop writes the checkpoint and raises :class:`Interrupted`. A second raises
    :class:`Interrupted` at once (``checkpointed=False``). Outside the main thread (where
    Python cannot take signals) nothing is installed.
    """

    #: set by the ``zacl`` command: a second signal then leaves the process through
    #: ``os._exit`` (an exception raised from a handler can land in any ``__del__`` or
    #: ``finally`` and be swallowed there); in a Python session it raises instead
    exit_at_once = False

    def __init__(self, out: str = ""):
        self.signum = None
        self.out = out
        self._old = {}

    def _handle(self, signum, frame):
        if self.signum is not None:
            if self.exit_at_once:  # os.write: a handler must not re-enter sys.stderr
                os.write(2, f"\nstopped at once; the last checkpoint in {self.out} is kept "
                         f"(continue with: zacl train --resume {self.out})\n".encode())
                os._exit(128 + signum)
            raise Interrupted(signum, checkpointed=False)
        self.signum = signum
        os.write(2, f"\n{signal.Signals(signum).name}: stopping at the next iteration and "
                 "writing a checkpoint (signal again to stop at once, losing the work since "
                 "the last checkpoint)\n".encode())

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def _wait(x) -> None:
    """Wait for ``x`` (a jax array) polling, so Python runs signal handlers meanwhile."""
    while not x.is_ready():
        time.sleep(0.02)


# The Trainers of this process, by configuration (most recently used last): runs of one
# configuration (a resumed run, the best responses of zacl compare, the tests' twin runs)
# share one, so the jitted functions built from it (Trainer.memo) are traced once.
_TRAINERS: dict = {}
_TRAINERS_MAX = 8


def _shared_trainer(cfg: TrainConfig, frozen):
    """``(env, Trainer)`` for ``cfg`` and ``frozen``, made once per process and kept for
    the :data:`_TRAINERS_MAX` most recently used configurations. Configurations that differ
    only in ``seed`` share one (with ``seed = 0``): a Trainer's functions take their keys as
    arguments, and the host loop derives them from the run's own seed."""
    cfg = dataclasses.replace(cfg.resolved(), seed=0)  # as a run directory keeps it
    key = json.dumps([dataclasses.asdict(cfg), frozen], sort_keys=True, default=repr)
    hit = _TRAINERS.pop(key, None)
    if hit is None:
        env = make(cfg.env, **cfg.env_kwargs)
        hit = (env, Trainer(env, cfg, frozen=frozen))
    _TRAINERS[key] = hit
    while len(_TRAINERS) > _TRAINERS_MAX:
        del _TRAINERS[next(iter(_TRAINERS))]
    return hit


# Compiled training chunks of this process, by their program: runs with the same program
# (the best responses of zacl compare, a resumed run, the tests' twin runs) compile once.
# XLA's persistent cache does not keep programs with host callbacks (the chunk's stop
# poll), so without this every run would compile again.
_COMPILED: dict = {}
_COMPILED_MAX = 8
# The stop poll the compiled chunks call: one function for every run, so a kept program
# asks the run that calls it now (one training at a time per process).
_STOP = [lambda: np.bool_(False)]


def _poll_stop():
    return _STOP[0]()


#: XLA:CPU's option that keeps fusions off YNNPACK (the matrix products go to Eigen)
YNN_OPTION = "xla_cpu_experimental_ynn_fusion_type"
_YNN_OFF: list = []  # [options] once probed in this process


def ynnpack_off_options() -> dict:
    """``{YNN_OPTION: ""}``, or ``{}`` (with a warning, once) where this jaxlib does not
    know the option: it is experimental, and a later XLA may rename or drop it."""
    if not _YNN_OFF:
        opts = {YNN_OPTION: ""}
        try:
            jax.jit(lambda x: x + 1, compiler_options=opts).lower(jnp.zeros(1)).compile()
        except Exception as e:  # noqa: BLE001 - any refusal means: not supported here
            print(f"zacl: this jaxlib does not take the XLA option {YNN_OPTION} "
                  f"({type(e).__name__}); training compiles with XLA's defaults",
                  file=sys.stderr)
            opts = {}
        _YNN_OFF.append(opts)
    return dict(_YNN_OFF[0])


def _chunk_key(lowered, run: Run) -> str:
    """The program's text, its compiler options and where it runs: equal keys,
    interchangeable executables."""
    h = hashlib.sha256(lowered.as_text().encode())
    h.update(json.dumps(run.compiler_options(), sort_keys=True).encode())
    h.update(repr(run.mesh).encode() if run.mesh is not None else b"one device")
    h.update(repr(jax.devices()).encode())
    return h.hexdigest()


def _remember(key: str, compiled) -> None:
    _COMPILED[key] = compiled
    while len(_COMPILED) > _COMPILED_MAX:  # the oldest first (dicts keep insertion order)
        del _COMPILED[next(iter(_COMPILED))]


def _compile(lowered, signals: _Signals):
    """``lowered.compile()`` in a worker thread, so a signal is answered at once: compiling
    is not work a checkpoint could keep, so a signal then raises :class:`Interrupted`."""
    box: dict = {}

    def work():
        try:
            box["compiled"] = lowered.compile()
        except BaseException as e:  # noqa: BLE001 - passed on to the caller below
            box["error"] = e

    worker = threading.Thread(target=work, daemon=True, name="zacl-compile")
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
        if signals.signum is not None:
            raise Interrupted(signals.signum)
    if "error" in box:
        raise box["error"]
    return box["compiled"]


def _state_bytes(tree) -> int:
    return sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))


def _check_memory(run: Run, need: int, what: str) -> None:
    """Refuse (one line) a run whose estimated memory ``need`` exceeds what is available."""
    avail = available_memory()
    if avail is None or jax.default_backend() != "cpu" or need <= avail:
        return
    c = run.cfg
    raise ConfigError("--seeds", f"this run needs about {gib(need)} of memory ({what}; "
                      f"{run.seeds} seed(s) x {c.num_envs} envs x buffer capacity "
                      f"{c.capacity if c.curriculum else 0}), but {gib(avail)} is available; "
                      "use fewer seeds or envs")


def _pack_pending(pending) -> dict | None:
    """The metrics of iterations past the last log point, as JSON for a checkpoint's meta
    (float32 values are exact in JSON's doubles), so a resumed run logs the same records."""
    if pending is None:
        return None
    metrics, dt = pending
    return {"dt": dt, "metrics": {k: {"dtype": v.dtype.str, "shape": list(v.shape),
                                      "data": v.ravel().tolist()} for k, v in metrics.items()}}


def _unpack_pending(packed):
    if not packed:
        return None
    metrics = {k: np.array(v["data"], dtype=np.dtype(v["dtype"])).reshape(v["shape"])
               for k, v in packed["metrics"].items()}
    return metrics, float(packed["dt"])


def _merge(pending, metrics: dict, dt: float):
    if pending is None:
        return metrics, dt
    old, old_dt = pending
    return {k: np.concatenate([old[k], metrics[k]], axis=1) for k in metrics}, old_dt + dt


BUFFERS_DIR = "buffers"
#: states per seed a buffer snapshot keeps (a uniform subsample of the stored ones)
SNAPSHOT_STATES = 1000


def buffer_snapshotter(run: Run):
    """``f(ts, iteration)`` writing ``buffers/it-<iteration>.npz``: per seed the entity
    positions (n, E, 2) and scores (n,) of up to :data:`SNAPSHOT_STATES` stored states, for
    ``zacl density``; None for a run without ZACL's buffer (no curriculum, or another
    sampler) or an env that cannot place its entities."""
    if not run.cfg.curriculum or run.cfg.sampler != "buffer" or not run.env.entity_names():
        return None
    positions = jax.jit(jax.vmap(jax.vmap(run.env.entity_positions)))
    os.makedirs(run.path(BUFFERS_DIR), exist_ok=True)

    def write(ts, iteration: int) -> None:
        buf = ts.buffer
        pos = np.asarray(positions(buf.states))
        valid, scores = np.asarray(buf.valid), np.asarray(buf.scores)
        rng = np.random.default_rng(iteration)
        arrays = {}
        for s in range(run.seeds):
            idx = np.flatnonzero(valid[s])
            if len(idx) > SNAPSHOT_STATES:
                idx = np.sort(rng.choice(idx, SNAPSHOT_STATES, replace=False))
            arrays[f"pos_{s}"] = pos[s, idx].astype(np.float32)
            arrays[f"score_{s}"] = scores[s, idx].astype(np.float32)
        arrays["names"] = np.array(run.env.entity_names())
        arrays["env_steps"] = np.array(iteration * run.trainer.steps_per_iteration)
        path = run.path(os.path.join(BUFFERS_DIR, f"it-{iteration:08d}.npz"))
        tmp = path + ".tmp"
        try:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)
        except OSError as e:
            raise RunDirError(f"cannot write {path} ({e.strerror or e})") from None

    return write


def _nonfinite_name(metrics: dict, col: int) -> str:
    """What went non-finite first in iteration column ``col``: a metric (and its seed), or
    the parameters."""
    for k in sorted(metrics, key=lambda k: "loss" not in k):  # losses first
        v = metrics[k]
        bad = ~np.isfinite(np.asarray(v[:, col], np.float64))
        if bad.any():
            return f"{k} = {v[int(np.argmax(bad)), col]} (seed {int(np.argmax(bad))})"
    return "a network parameter"


def train(run: Run, resume: bool = False, progress: bool = True, evaluate: bool = True,
          log=print, wandb_project: str | None = None) -> dict:
    """Run (or resume) training to ``run.total_steps``; returns the summary dict.

    The run holds ``run.out``'s lock throughout (:class:`zacl.rundir.RunLock`). Raises
    :class:`RunDirError` (the directory cannot be used or its checkpoint read),
    :class:`ConfigError` (bad config, or too little memory), :class:`NonFiniteError`
    (training diverged; the last good state is checkpointed) and :class:`Interrupted`
    (SIGINT/SIGTERM; checkpointed). With ``resume``, a directory holding only config.json
    starts from iteration 0, and a finished run whose summary is missing gets its
    evaluation and summary.

    ``wandb_project``: also log every scalar to a Weights & Biases run in that project
    (needs ``pip install '.[wandb]'``; raises :class:`LoggerError` if it cannot start)."""
    validate(run.cfg)
    signals = _Signals(run.out)
    with signals, RunLock(run.out):
        return _train(run, resume, progress, evaluate, log, wandb_project, signals)


def _train(run: Run, resume: bool, progress: bool, evaluate: bool, log, wandb_project,
           signals: _Signals) -> dict:
    clean_temp_files(run.out)
    has_ckpt = os.path.isfile(run.path(CKPT_FILE))
    if not resume and (has_ckpt or os.path.isfile(run.path(CONFIG_FILE))):
        raise RunDirError(f"--out: {run.out} already holds a zacl run (started by another "
                          "process meanwhile?); pick another directory")
    spi = run.trainer.steps_per_iteration
    record = run.config_record()
    shapes = run.state_shapes()
    state = _state_bytes(shapes)
    _check_memory(run, 2 * state, "the training state and its update")
    done_iters, wall_before, pending = 0, 0.0, None
    if resume and has_ckpt:
        ts, meta = load_state(run)
        try:
            done_iters, wall_before = int(meta["iteration"]), float(meta["wall_s"])
        except (KeyError, TypeError, ValueError):
            raise RunDirError(f"RUN_DIR: {run.path(CKPT_FILE)} has no iteration in its meta "
                              "data; it was not written by zacl train") from None
        pending = _unpack_pending(meta.get("pending"))
        if done_iters > 0 and not os.path.isfile(run.path(METRICS_FILE)):
            log(f"warning: {run.path(METRICS_FILE)} is missing; its records of iterations 1-"
                f"{done_iters} are lost and the log restarts at iteration {done_iters + 1}")
        _truncate_metrics(run.path(METRICS_FILE), done_iters)
    else:
        if resume and run.frozen is not None and run.init_hook is None:
            raise RunDirError(f"--resume: {run.out} is a best response that stopped before its "
                              "first checkpoint; run its zacl exploit (or compare) again")
        if resume:
            log(f"{run.out} has no checkpoint yet: starting from iteration 0")
        ts = run.init_state()
    start = time.perf_counter()  # wall time includes compilation
    it, last_ckpt, steady_steps, steady_time = done_iters, done_iters, 0, 0.0
    last_save_t = time.monotonic()

    def extra():  # samples outside rollouts (PSRO's payoff estimation), equal over seeds
        return int(np.max(np.asarray(ts.extra_steps)))

    def save():
        nonlocal last_ckpt, last_save_t
        meta = {"iteration": it, "env_steps": it * spi + extra(),
                "wall_s": wall_before + time.perf_counter() - start,
                "fingerprint": fingerprint(record), "pending": _pack_pending(pending)}
        try:
            checkpoint.save(run.path(CKPT_FILE), ts, meta)
        except OSError as e:
            raise RunDirError(f"cannot write {run.path(CKPT_FILE)} ({e.strerror or e}); the "
                              "previous checkpoint is kept") from None
        last_ckpt, last_save_t = it, time.monotonic()

    try:
        write_atomic(run.path(CONFIG_FILE), json.dumps(record, indent=2))
    except OSError as e:
        raise RunDirError(f"--out: cannot write to {run.out} ({e.strerror or e})") from None
    if not (resume and has_ckpt):
        save()  # iteration 0: the directory is a resumable run from the start

    from zacl.evaluation.phases import detector_for

    phases = detector_for(run.env)
    phase_eval = None  # evaluation episodes from rho_0 (any env; the phases read them)
    if run.cfg.phase_eval_episodes > 0:
        from zacl.evaluation.play import make_episode_stats

        phase_eval = make_episode_stats(run.trainer, run.cfg.phase_eval_episodes)
    if phases is not None and resume and os.path.isfile(run.path(METRICS_FILE)):
        with open(run.path(METRICS_FILE)) as f:  # rebuild the detector from the kept log
            for line in f:
                if line.strip():
                    phases.update(_phase_input(json.loads(line), phase_eval is not None))
    snapshot = buffer_snapshotter(run)
    compile_s = 0.0
    if it < run.total_iters:
        due = [math.inf]  # time.monotonic() at which the running call should stop

        def should_stop():
            return np.bool_(signals.signum is not None or time.monotonic() >= due[0])

        # a host callback per iteration costs ~30 us on the CPU; with several devices the
        # call runs whole (the callback would have to run per device)
        _STOP[0] = should_stop
        chunk_fn = run.chunk_fn(shapes, _poll_stop if run.mesh is None else None)
        writer = _writer(run.out, wandb_project, record)
        try:
            try:
                lowered = chunk_fn.lower(shapes, jnp.int32(1))
                key = _chunk_key(lowered, run)
                chunk = _COMPILED.get(key)
                if chunk is None:
                    if progress:
                        slow = run.cfg.network.startswith("attention")
                        log(f"compiling the training step ({run.cfg.algo} on {run.cfg.env}; "
                            f"first call, this can take "
                            f"{'several minutes' if slow else 'a minute'})")
                    chunk = _compile(lowered, signals)
                    _remember(key, chunk)
            except Interrupted:
                log(f"interrupted while compiling (nothing lost: the checkpoint holds "
                    f"{it * spi:,} env steps); continue with: zacl train --resume {run.out}")
                raise
            last_save_t = time.monotonic()  # checkpoint_minutes count training, not compiling
            mem = chunk.memory_analysis()
            if mem is not None:  # the state is allocated; the update and a host copy are not
                _check_memory(run, mem.output_size_in_bytes + mem.temp_size_in_bytes,
                              "the compiled update's buffers")
            estimator = None
            if run.generations:
                from zacl.zerosum import psro

                estimator = psro.PayoffEstimator(run.trainer)
            compile_s = time.perf_counter() - start
            every_s = run.cfg.checkpoint_minutes * 60
            bar = _progress(run.total_iters * spi, done_iters * spi, progress)
            with bar, open(run.path(METRICS_FILE), "a") as mf:
                while it < run.total_iters and signals.signum is None:
                    ipc = run.cfg.iters_per_call
                    end = min((it // ipc + 1) * ipc, run.total_iters,
                              *[g for g in run.generations if g > it])  # a log point
                    due[0] = last_save_t + every_s
                    t0 = time.perf_counter()
                    new_ts, metrics, done = chunk(ts, jnp.int32(end - it))
                    _wait(done)
                    done = int(done)
                    metrics = {name: np.asarray(v)[:, :done] for name, v in metrics.items()}
                    dt = time.perf_counter() - t0
                    bad = metrics.pop("nonfinite").any(axis=0)
                    if bad.any():
                        col = int(np.argmax(bad))
                        what = _nonfinite_name(metrics, col)
                        nm, ndt = _merge(pending, metrics, dt)
                        rec = _log_record(run, it + done, nm, wall_before + time.perf_counter()
                                          - start, ndt, nm["episodes"].shape[1] * spi
                                          * run.seeds, extra())
                        rec["nonfinite"] = what
                        mf.write(json_record(rec) + "\n")
                        save()  # the state before this call: every iteration of it was finite
                        raise NonFiniteError(
                            f"training diverged at iteration {it + col + 1}: {what} is not "
                            f"finite; the last good state (iteration {it}) is kept in "
                            f"{run.path(CKPT_FILE)}; start a new run with a lower lr (or "
                            "max_grad_norm)")
                    ts, it = new_ts, it + done
                    pending = _merge(pending, metrics, dt)
                    steady_steps += done * spi * run.seeds
                    steady_time += dt
                    if it == end:  # a log point
                        if it in run.generations:
                            gen = run.generations.index(it) + 1
                            ts = run._place(psro.end_generation(  # sharded as before
                                estimator, ts, gen, jax.random.PRNGKey(run.cfg.seed * 7919
                                                                       + gen)))
                        m, mdt = pending
                        pending = None
                        wall = wall_before + time.perf_counter() - start
                        rec = _log_record(run, it, m, wall, mdt,
                                          m["episodes"].shape[1] * spi * run.seeds, extra())
                        if phase_eval is not None:
                            keys = jax.random.split(jax.random.fold_in(
                                jax.random.PRNGKey(run.cfg.seed), 7_000_003 + it), run.seeds)
                            ev = phase_eval(keys, ts.actor_params)
                            rec.update({f"eval/{k}": float(np.mean(v)) for k, v in ev.items()})
                            rec["per_seed"].update({f"eval/{k}": [float(x) for x in np.asarray(v)]
                                                    for k, v in ev.items()})
                        if phases is not None:
                            rec.update(phases.update(_phase_input(rec, phase_eval is not None)))
                        mf.write(json_record(rec) + "\n")
                        mf.flush()
                        every = run.cfg.buffer_snapshot_every
                        if snapshot is not None and every and it % every == 0:
                            snapshot(ts, it)
                        if writer is not None:
                            writer.log(rec)
                        n0, n1 = run.env.team_names  # training-episode returns, not the eval's
                        bar.set_postfix_str(
                            f"sps={rec['sps']:.0f} train_ret {n0}={rec[f'{n0}_return']:.1f} "
                            f"{n1}={rec[f'{n1}_return']:.1f} buf={rec['buffer_size']:.0f}",
                            refresh=False)
                        if it - last_ckpt >= run.cfg.checkpoint_every:
                            save()
                    bar.update(done * spi)  # one redraw per call, with the new postfix
                    if time.monotonic() >= due[0] and it > last_ckpt:
                        save()  # by wall time: a hard kill loses at most checkpoint_minutes
        except OSError as e:  # the log, TensorBoard: a full disk, a vanished directory
            raise RunDirError(f"cannot write to {run.out} ({e.strerror or e}); the last "
                              f"checkpoint is kept; continue with: zacl train --resume "
                              f"{run.out}") from None
        finally:
            if writer is not None:
                writer.close()
        save()
    if signals.signum is not None:
        log(f"interrupted: checkpoint at {it * spi:,} env steps written to "
            f"{run.path(CKPT_FILE)}; continue with: zacl train --resume {run.out}")
        raise Interrupted(signals.signum)
    wall = wall_before + time.perf_counter() - start
    summary = {
        "env": run.cfg.env, "algo": run.cfg.algo, "seeds": run.seeds,
        "env_steps": it * spi + extra(), "env_steps_all_seeds": (it * spi + extra()) * run.seeds,
        "iterations": it, "payoff_steps": extra(),
        "wall_s": round(wall, 2), "compile_s": round(compile_s, 2),
        "sps": round(steady_steps / steady_time, 1) if steady_time else None,
    }
    if evaluate:
        summary["eval"] = evaluate_run(run, ts, stop=lambda: signals.signum is not None)
        if signals.signum is not None:
            log(f"interrupted during the final evaluation: training is finished and "
                f"checkpointed; zacl train --resume {run.out} writes the evaluation and "
                "summary")
            raise Interrupted(signals.signum)
    try:
        write_atomic(run.path(SUMMARY_FILE), json.dumps(summary, indent=2))
    except OSError as e:
        raise RunDirError(f"cannot write {run.path(SUMMARY_FILE)} ({e.strerror or e}); "
                          f"training is checkpointed: zacl train --resume {run.out} writes "
                          "it") from None
    return summary


def evaluate_run(run: Run, ts, episodes: int = 1000, stop=None) -> dict:
    """Versus-random evaluation of every seed's actors (team 0 returns). ``stop``: asked
    after each seed; when it says True the evaluation ends early (a partial result)."""
    from zacl.evaluation.play import make_play, versus_random

    play = make_play(run.trainer, episodes)  # compiled once for all seeds
    per_seed = []
    for s in range(run.seeds):
        params = jax.tree.map(lambda x, s=s: x[s], ts.actor_params)
        per_seed.append(versus_random(run.trainer, params, jax.random.PRNGKey(10_000 + s),
                                      episodes, play))
        if stop is not None and stop():
            return {}
    out = {}
    for name in per_seed[0]:
        vals = np.array([p[name]["team0_return_mean"] for p in per_seed])
        out[name] = {"team0_return_mean": float(vals.mean()),
                     "team0_return_std_over_seeds": float(vals.std()),
                     "per_seed": [float(v) for v in vals], "episodes_per_seed": episodes}
    return out


def format_summary(run: Run, summary: dict) -> str:
    names = run.env.team_names
    lines = [f"{run.cfg.algo} on {run.cfg.env}: {summary['env_steps']:,} env steps x "
             f"{run.seeds} seed(s) in {summary['wall_s']:.0f} s "
             f"({summary['sps'] or 0:,.0f} env steps/s after {summary['compile_s']:.0f} s "
             "of compilation)"]
    ev = summary.get("eval")
    if ev:
        n = ev["trained_vs_random"]["episodes_per_seed"]
        lines.append(f"{names[0]} return per episode, {n} episodes from the default start "
                     "distribution (mean over seeds):")
        rows = (("trained_vs_random", f"trained {names[0]} vs random {names[1]}"),
                ("random_vs_random", f"random {names[0]} vs random {names[1]}"),
                ("random_vs_trained", f"random {names[0]} vs trained {names[1]}"))
        for key, label in rows:
            e = ev[key]
            lines.append(f"  {label:<32} {e['team0_return_mean']:8.1f}  "
                         f"(std over seeds {e['team0_return_std_over_seeds']:.1f})")
    lines.append(f"logs: {run.out}/metrics.jsonl   summary: {run.out}/summary.json")
    return "\n".join(lines)
