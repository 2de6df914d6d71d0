"""The host loop around the pure iteration: progress, logs, checkpoints, resume, Ctrl-C.

A run directory holds:

- ``config.json``: the fully resolved configuration, seeds and step budget;
- ``metrics.jsonl``: one JSON object per log point (one per jitted call);
- ``checkpoint.npz``: the whole vmapped training state (plain arrays, no pickle), written
  atomically every ``checkpoint_every`` iterations, at the end and on Ctrl-C;
- ``summary.json``: written at the end (env steps, wall time, throughput, evaluation);
- ``tb/``: TensorBoard events when ``tensorboardX`` is installed;
- ``wandb/``: the Weights & Biases run's local files with ``wandb_project`` (``--wandb``),
  unless ``WANDB_DIR`` says where.

Resuming continues exactly: the iteration is a pure function of the checkpointed state, so
N steps and then a resume to 2N gives the same parameters as 2N in one go.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from zacl import __version__, checkpoint
from zacl.config import ConfigError, TrainConfig, validate
from zacl.envs import make
from zacl.learner.mappo import Trainer

CONFIG_FILE, METRICS_FILE, CKPT_FILE, SUMMARY_FILE = (
    "config.json", "metrics.jsonl", "checkpoint.npz", "summary.json")


class RunDirError(ValueError):
    """The output directory cannot be used (holds another run, or is not a zacl run)."""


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
        self.env = make(self.cfg.env, **self.cfg.env_kwargs)
        self.trainer = Trainer(self.env, self.cfg, frozen=self.frozen)
        self.cfg = self.trainer.cfg  # resolved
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
            if self.seeds % self.cfg.devices:
                raise ConfigError("--seeds", f"{self.seeds} seeds cannot be split evenly over "
                                  f"{self.cfg.devices} devices")
            self.mesh = Mesh(np.array(devs[: self.cfg.devices]), ("seeds",))

    # ---- pure parts, batched over seeds ---------------------------------------------------
    def init_state(self):
        # One seed at a time, then stacked: with jax 0.10 the initialisation vmapped over
        # seeds never returned for hide-and-seek with 3 critics per team (XLA:CPU, all
        # threads idle); one compiled init serves every seed.
        init = jax.jit(self.trainer.init)
        per_seed = [init(jax.random.PRNGKey(self.cfg.seed + s)) for s in range(self.seeds)]
        ts = jax.tree.map(lambda *x: jnp.stack(x), *per_seed)
        if self.init_hook is not None:
            ts = self.init_hook(ts)
        return self._place(ts)

    def _place(self, ts):
        if self.mesh is None:
            return ts
        return jax.device_put(ts, NamedSharding(self.mesh, PartitionSpec("seeds")))

    def chunk_fn(self, example=None):
        """One jitted ``f(state, n) -> (state, metrics)`` running ``n <= iters_per_call``
        iterations for every seed. The loop has a fixed length with the iterations past ``n``
        skipped by ``lax.cond``, so a run compiles once whatever its step budget; metrics
        come back as (seeds, iters_per_call) arrays of which the first ``n`` columns count.
        """
        k = self.cfg.iters_per_call
        step = jax.vmap(self.trainer.iterate)
        example = self.init_state() if example is None else example  # only its shapes
        metric_shapes = jax.eval_shape(step, example)[1]

        def body(ts, i, n):
            def skip(ts):
                return ts, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), metric_shapes)

            return jax.lax.cond(i < n, step, skip, ts)

        def chunk(ts, n):
            ts, metrics = jax.lax.scan(lambda c, i: body(c, i, n), ts, jnp.arange(k))
            return ts, jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), metrics)

        return jax.jit(chunk)

    # ---- files ----------------------------------------------------------------------------
    def path(self, name: str) -> str:
        return os.path.join(self.out, name)

    def config_record(self) -> dict:
        return {"zacl_version": __version__, "config": dataclasses.asdict(self.cfg),
                "seeds": self.seeds, "total_steps": self.total_steps,
                "steps_per_iteration": self.trainer.steps_per_iteration,
                "frozen": list(self.frozen) if self.frozen is not None else None,
                "env_params": env_params(self.env)}


def env_params(env) -> dict | None:
    """Every parameter of ``env`` (its config dataclass as a dict), or None."""
    cfg = getattr(env, "cfg", None)
    return dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else None


def _jsonable(x):
    return list(x) if isinstance(x, tuple) else x


def check_new_run_dir(out: str, resume_hint: bool = False) -> None:
    """Refuse an ``out`` that exists and is not an empty directory. ``resume_hint``: the
    caller has ``--resume`` (``zacl train``), suggested when ``out`` holds a zacl run."""
    if not os.path.exists(out):
        return
    if not os.path.isdir(out):
        raise RunDirError(f"--out: {out} exists and is not a directory; pick another directory")
    if not os.listdir(out):
        return
    if os.path.isfile(os.path.join(out, CONFIG_FILE)):
        hint = (f"use --resume {out} to continue it, or pick another directory" if resume_hint
                else "pick another directory")
        raise RunDirError(f"--out: {out} already holds a zacl run ({hint})")
    raise RunDirError(f"--out: {out} is not empty and holds no zacl run; pick a new or empty "
                      "directory")


def load_run(out: str, total_steps: int | None = None) -> Run:
    """Rebuild a :class:`Run` from ``out/config.json`` (for resume and evaluation)."""
    cpath = os.path.join(out, CONFIG_FILE)
    if not os.path.isfile(cpath) or not os.path.isfile(os.path.join(out, CKPT_FILE)):
        raise RunDirError(f"--resume: {out} is not a zacl run directory (no {CONFIG_FILE} "
                          f"and {CKPT_FILE})")
    with open(cpath) as f:
        rec = json.load(f)
    cfg = TrainConfig.from_dict(rec["config"])
    env_kwargs = dict(cfg.env_kwargs)
    saved = rec.get("env_params")
    if saved is None:
        # A run made before env parameters were recorded (v0.1): rebuild its env with the
        # defaults of that time where they have changed since.
        old = getattr(make(cfg.env, **env_kwargs), "legacy_kwargs", dict)()
        env_kwargs = {**old, **env_kwargs}
    cfg = dataclasses.replace(cfg, env_kwargs=env_kwargs)
    now = env_params(make(cfg.env, **env_kwargs))
    if saved is not None and now is not None:
        # A parameter added since the run was made is taken at its default (new parameters
        # default to the old behaviour, or their env's legacy_kwargs says otherwise).
        diff = sorted(k for k in saved if _jsonable(saved[k]) != _jsonable(now.get(k)))
        if diff:
            what = ", ".join(f"{k}: run {saved.get(k)!r}, now {now.get(k)!r}" for k in diff)
            raise RunDirError(f"RUN_DIR: {out} was made with other {cfg.env} parameters "
                              f"({what}); this zacl version cannot rebuild its env")
    frozen = tuple(rec["frozen"]) if rec.get("frozen") else None
    return Run(cfg, rec["seeds"], total_steps or rec["total_steps"], out, frozen=frozen)


def load_state(run: Run):
    """The checkpointed (vmapped) training state of ``run`` and its meta dict."""
    try:
        # Buffers of runs made before v0.2 have no insertion iterations (their age reads 0).
        ts, meta = checkpoint.load(run.path(CKPT_FILE), jax.eval_shape(run.init_state),
                                   optional=(".born",))
    except (OSError, ValueError, KeyError) as e:
        raise RunDirError(f"RUN_DIR: cannot read {run.path(CKPT_FILE)} ({e}); was it written "
                          "by another zacl version?") from None
    return jax.tree.map(jnp.asarray, ts), meta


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
    if run.cfg.curriculum:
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
            except (ValueError, KeyError):  # a line cut short by a hard kill
                continue
    _write_atomic(path, "".join(keep))


def _write_atomic(path: str, text: str) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


class _StopFlag:
    """SIGINT/SIGTERM set a flag; the loop checkpoints after the running call and stops.

    The jitted call cannot be interrupted anyway, so finishing it loses nothing. A second
    SIGINT gets Python's default behaviour (KeyboardInterrupt at once).
    """

    def __init__(self):
        self.signum = None
        self._old = {}

    def _handle(self, signum, frame):
        self.signum = signum
        signal.signal(signal.SIGINT, signal.default_int_handler)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def train(run: Run, resume: bool = False, progress: bool = True, evaluate: bool = True,
          log=print, wandb_project: str | None = None) -> dict:
    """Run (or resume) training to ``run.total_steps``; returns the summary dict.

    ``wandb_project``: also log every scalar to a Weights & Biases run in that project
    (needs ``pip install '.[wandb]'``; raises :class:`LoggerError` if it cannot start)."""
    validate(run.cfg)
    os.makedirs(run.out, exist_ok=True)
    template = run.init_state()
    done_iters, wall_before = 0, 0.0
    if resume:
        ts, meta = checkpoint.load(run.path(CKPT_FILE), template, optional=(".born",))
        ts = run._place(jax.tree.map(jnp.asarray, ts))
        done_iters, wall_before = int(meta["iteration"]), float(meta["wall_s"])
        _truncate_metrics(run.path(METRICS_FILE), done_iters)
    else:
        ts = template
    spi = run.trainer.steps_per_iteration
    start = time.perf_counter()  # wall time includes compilation
    it, last_ckpt, steady_steps, steady_time = done_iters, done_iters, 0, 0.0

    def extra():  # samples outside rollouts (PSRO's payoff estimation), equal over seeds
        return int(np.max(np.asarray(ts.extra_steps)))

    def save():
        checkpoint.save(run.path(CKPT_FILE), ts, {
            "iteration": it, "env_steps": it * spi + extra(),
            "wall_s": wall_before + time.perf_counter() - start})

    from zacl.evaluation.phases import detector_for

    phases = detector_for(run.env)
    phase_eval = None  # evaluation episodes from rho_0 (any env; the phases read them)
    if run.cfg.phase_eval_episodes > 0:
        from zacl.evaluation.play import make_episode_stats

        phase_eval = make_episode_stats(run.trainer, run.cfg.phase_eval_episodes)
    if phases is not None and resume:  # rebuild the detector from the kept log
        with open(run.path(METRICS_FILE)) as f:
            for line in f:
                if line.strip():
                    phases.update(_phase_input(json.loads(line), phase_eval is not None))
    _write_atomic(run.path(CONFIG_FILE), json.dumps(run.config_record(), indent=2))
    if not resume:
        save()  # iteration 0: the directory is a resumable run from the start
    stop = _StopFlag()
    with stop:
        writer = _writer(run.out, wandb_project, run.config_record())  # before compiling
        if progress:
            slow = run.cfg.network == "attention"
            log(f"compiling the training step ({run.cfg.algo} on {run.cfg.env}; first call, "
                f"this can take {'several minutes' if slow else 'a minute'})")
        chunk = run.chunk_fn(ts).lower(ts, jnp.int32(1)).compile()
        estimator = None
        if run.generations:
            from zacl.zerosum import psro

            estimator = psro.PayoffEstimator(run.trainer)
        compile_s = time.perf_counter() - start
        bar = _progress(run.total_iters * spi, done_iters * spi, progress)
        try:
            with open(run.path(METRICS_FILE), "a") as mf:
                while it < run.total_iters and stop.signum is None:
                    k = min(run.cfg.iters_per_call, run.total_iters - it)
                    ahead = [g for g in run.generations if g > it]
                    if ahead:  # a PSRO generation ends exactly at a call's end
                        k = min(k, ahead[0] - it)
                    t0 = time.perf_counter()
                    new_ts, metrics = chunk(ts, jnp.int32(k))
                    jax.block_until_ready(new_ts)
                    metrics = {name: np.asarray(v)[:, :k] for name, v in metrics.items()}
                    dt = time.perf_counter() - t0
                    ts, it = new_ts, it + k
                    steady_steps += k * spi * run.seeds
                    steady_time += dt
                    if it in run.generations:
                        gen = run.generations.index(it) + 1
                        ts = psro.end_generation(estimator, ts, gen,
                                                 jax.random.PRNGKey(run.cfg.seed * 7919 + gen))
                    wall = wall_before + time.perf_counter() - start
                    rec = _log_record(run, it, metrics, wall, dt, k * spi * run.seeds, extra())
                    if phase_eval is not None:
                        keys = jax.random.split(jax.random.fold_in(
                            jax.random.PRNGKey(run.cfg.seed), 7_000_003 + it), run.seeds)
                        ev = phase_eval(keys, ts.actor_params)
                        rec.update({f"eval/{k}": float(np.mean(v)) for k, v in ev.items()})
                    if phases is not None:
                        rec.update(phases.update(_phase_input(rec, phase_eval is not None)))
                    mf.write(json.dumps(rec) + "\n")
                    mf.flush()
                    if writer is not None:
                        writer.log(rec)
                    n0, n1 = run.env.team_names  # training-episode returns, not the eval's
                    bar.set_postfix_str(
                        f"sps={rec['sps']:.0f} train_ret {n0}={rec[f'{n0}_return']:.1f} "
                        f"{n1}={rec[f'{n1}_return']:.1f} buf={rec['buffer_size']:.0f}",
                        refresh=False)
                    bar.update(k * spi)  # one redraw, with the new postfix
                    if it - last_ckpt >= run.cfg.checkpoint_every:
                        save()
                        last_ckpt = it
        finally:
            bar.close()
            if writer is not None:
                writer.close()
        save()
    if stop.signum is not None:
        log(f"interrupted: checkpoint at {it * spi} env steps written to {run.path(CKPT_FILE)}; "
            f"continue with: zacl train --resume {run.out}")
        raise KeyboardInterrupt
    wall = wall_before + time.perf_counter() - start
    summary = {
        "env": run.cfg.env, "algo": run.cfg.algo, "seeds": run.seeds,
        "env_steps": it * spi + extra(), "env_steps_all_seeds": (it * spi + extra()) * run.seeds,
        "iterations": it, "payoff_steps": extra(),
        "wall_s": round(wall, 2), "compile_s": round(compile_s, 2),
        "sps": round(steady_steps / steady_time, 1) if steady_time else None,
    }
    if evaluate:
        summary["eval"] = evaluate_run(run, ts)
    with open(run.path(SUMMARY_FILE), "w") as f:
        json.dump(summary, f, indent=2)
    return summary


def evaluate_run(run: Run, ts, episodes: int = 1000) -> dict:
    """Versus-random evaluation of every seed's actors (team 0 returns)."""
    from zacl.evaluation.play import make_play, versus_random

    play = make_play(run.trainer, episodes)  # compiled once for all seeds
    per_seed = []
    for s in range(run.seeds):
        params = jax.tree.map(lambda x, s=s: x[s], ts.actor_params)
        per_seed.append(versus_random(run.trainer, params, jax.random.PRNGKey(10_000 + s),
                                      episodes, play))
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
