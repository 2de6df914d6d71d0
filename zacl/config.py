"""Training configuration: one flat, frozen dataclass; every field settable by ``--set``.

Static fields (shapes, loop lengths) and traced hyper-parameters live side by side here;
the learner reads them once when it builds its pure functions and never mutates them.
Environment parameters travel in ``env_kwargs`` and are set with ``--set env.NAME=VALUE``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import types
import typing
from dataclasses import dataclass, field

#: training schemes; ``zacl`` is self-play with the curriculum, ``mappo`` self-play without
ALGOS = ("zacl", "mappo", "selfplay", "fsp", "pfsp", "psro", "rnad")
#: the opponent scheme behind each algo
SCHEMES = {"zacl": "selfplay", "mappo": "selfplay", "selfplay": "selfplay", "fsp": "fsp",
           "pfsp": "pfsp", "psro": "psro", "rnad": "selfplay"}
#: the schemes whose envs all play one pairing (latest against latest), so ``shard = envs``
#: can split a seed's envs over devices; the pool schemes play opponents in env blocks
ENV_SPLIT_SCHEMES = ("selfplay",)
#: ``--curriculum`` choices: name -> (``curriculum`` switch, ``sampler``)
CURRICULA = {"none": (False, "buffer"), "zacl": (True, "buffer"), "uniform": (True, "uniform"),
             "gmm": (True, "gmm"), "goalgan": (True, "goalgan")}


@dataclass(frozen=True)
class TrainConfig:
    env: str = "predator-prey"
    env_kwargs: dict = field(default_factory=dict)
    algo: str = "zacl"
    seed: int = 0
    # MAPPO (paper Table 2)
    num_envs: int = 100
    rollout_len: int = 0  # 0 = the env's horizon
    lr: float = 5e-4
    adam_eps: float = 1e-5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    max_grad_norm: float = 20.0
    value_coef: float = 1.0
    entropy_coef: float = 0.01
    entropy_final: float = 0.0  # annealing target (with entropy_anneal_iters > 0)
    entropy_anneal_iters: int = 0  # 0 = constant entropy_coef
    clip_eps: float = 0.2
    value_clip_eps: float = 0.2
    huber_delta: float = 10.0
    adv_norm: bool = True  # normalise advantages per team and batch
    epochs: int = 4
    minibatches: int = 2
    hidden: tuple = (64, 64)
    # mlp | attention (entity attention; the env needs entity_layout) | mlp_lstm |
    # attention_lstm (the same trunks followed by an LSTM; zacl.networks.recurrent)
    network: str = "mlp"
    embed: int = 128  # attention: entity embedding size
    heads: int = 4  # attention: heads
    attn_blocks: int = 1  # attention: residual self-attention blocks
    lstm_size: int = 0  # *_lstm: LSTM units; 0 = the last hidden layer's size
    chunk_len: int = 10  # *_lstm: PPO backpropagates through chunks of this many steps
    # exploitability: the frozen team's network when it differs from ``network`` ("" = same)
    frozen_network: str = ""
    ensemble: int = 0  # critics per team; 0 = by algo (zacl 3, mappo 1)
    ensemble_targets: str = "own"  # own (each member's own GAE return) | shared (the mean's)
    shuffle: str = "feistel"  # minibatch permutations: feistel | sort (jax.random.permutation)
    # ZACL curriculum (paper Table 2, SPEC 2)
    curriculum: bool | None = None  # None = by algo (on for zacl, off for mappo)
    p_exp: float = 0.7
    capacity: int = 2000
    delta: float = 1.0
    score: str = "variance"  # variance | td | gae
    score_team: str = "both"  # both | team0 | team1
    score_norm: str = "none"  # none (the paper's) | relative: var / (mean^2 + return var)
    rescore: str = "latest"  # latest | running_average | stale
    max_insert: int = 256  # candidates accepted per iteration at most
    score_floor: float = 1e-8
    prior_states: int = 0  # easy-task prior: seed the buffer with this many env.easy states
    drop_solved: bool = False  # buffer: keep out candidates the env calls solved (VACL)
    # which curriculum (zacl.curriculum.samplers): buffer (ZACL) | uniform | gmm | goalgan
    sampler: str = "buffer"
    gmm_components: int = 8  # gmm: mixture components
    gmm_iters: int = 5  # gmm: EM iterations per training iteration (warm-started)
    gmm_uniform: float = 0.2  # gmm: share of component draws uniform over components
    gan_steps: int = 20  # goalgan: GAN training steps per training iteration
    gan_band_lo: float = 0.5  # goalgan: positives score between these quantiles of the
    gan_band_hi: float = 0.95  # window's scores
    phase_eval_episodes: int = 0  # rho_0 evaluation episodes per log point (0: off)
    # zero-sum schemes (SPEC 3)
    groups: int = 5  # opponent groups per learning team (fsp, pfsp, psro, exploit)
    pool_size: int = 20  # snapshots kept per team (fsp, pfsp)
    pool_kind: str = "ring"  # ring (most recent) | reservoir (uniform over the history)
    snapshot_every: int = 10  # iterations between snapshots (fsp, pfsp)
    pfsp_uniform: float = 0.1  # uniform share of PFSP's opponent distribution
    winrate_rate: float = 0.1  # EMA rate of PFSP's win-rate estimates
    psro_population: int = 3  # policies per team PSRO trains
    psro_eval_episodes: int = 100  # episodes per payoff-matrix entry (PSRO)
    rnad_eta: float = 0.2  # R-NaD regularisation strength
    rnad_reg_every: int = 50  # iterations between R-NaD regularisation-policy updates
    # host loop
    iters_per_call: int = 10  # iterations scanned inside one jitted call
    checkpoint_every: int = 50  # iterations between checkpoints
    checkpoint_minutes: float = 5.0  # and at most this much training time between them
    buffer_snapshot_every: int = 100  # iterations between buffer snapshots (0 = none)
    devices: int = 1  # shard the seed axis (or each seed's envs) over this many devices
    shard: str = "seeds"  # what devices > 1 splits: "seeds", or "envs" (data-parallel)
    # XLA:CPU: the training program's fusions on YNNPACK (XLA's default) or not (products on
    # Eigen: faster for predator-prey on one device, slower for hide-and-seek's attention
    # networks; docs/design.md); ignored on other platforms
    cpu_ynnpack: bool = True

    def resolved(self) -> TrainConfig:
        """Fill the algo-dependent defaults (curriculum switch, ensemble size)."""
        cur = (self.algo == "zacl") if self.curriculum is None else self.curriculum
        ens = self.ensemble or (3 if cur and self.score == "variance" else 1)
        # with one critic its own value is the ensemble mean: one canonical spelling
        targets = "shared" if ens == 1 else self.ensemble_targets
        return dataclasses.replace(self, ensemble=ens, curriculum=cur,
                                   ensemble_targets=targets)

    @classmethod
    def for_env(cls, env: str, algo: str = "zacl", **kwargs) -> TrainConfig:
        """The defaults for ``env``: these fields, updated with the env's
        ``config_defaults`` (e.g. hide-and-seek's paper Table 3; a key ``"algo:NAME"``
        holds further defaults for that algo only), then ``kwargs``."""
        from zacl.envs import make

        defaults = dict(getattr(make(env, **kwargs.get("env_kwargs", {})), "config_defaults",
                                {}) or {})
        per_algo = {k: defaults.pop(k) for k in list(defaults) if k.startswith("algo:")}
        defaults.update(per_algo.get(f"algo:{algo}", {}))  # e.g. "algo:psro": {...}
        if "hidden" in defaults:
            defaults["hidden"] = tuple(defaults["hidden"])
        defaults.update(kwargs)
        return cls(env=env, algo=algo, **defaults)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        """The config saved in a run's ``config.json``; a key added since the run was made
        takes the value that reproduces the old behaviour (``LEGACY_DEFAULTS``).

        Every known key is checked against its field's type (a hand-edited file fails
        here, naming the key, instead of deep inside training); an unknown key is left
        to the constructor, which refuses it with a ``TypeError`` as it always has.
        """
        if not isinstance(d, dict):
            raise ConfigError("config.json: config", f"expected an object of settings, got "
                              f"{_json_text(d)}")
        d = {**LEGACY_DEFAULTS, **d}
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.name in d:
                d[f.name] = _from_json(f.name, d[f.name], hints[f.name])
        return cls(**d)


#: the actor networks (``--set network``); those ending in ``_lstm`` are recurrent
NETWORKS = ("mlp", "attention", "mlp_lstm", "attention_lstm")


#: for config keys added after zacl 0.1, the value that behaves as 0.1 did (runs saved
#: without the key resume as they were trained)
LEGACY_DEFAULTS = {"ensemble_targets": "shared", "shuffle": "sort", "cpu_ynnpack": True}

#: defaults changed after runs were made with the old one: key -> (old default, new
#: default). A run made with the old default still counts as one of the new default's
#: settings (:func:`same_settings`), so a comparison or table started before the change
#: keeps its runs and best responses, and resumes them with the setting they were made with.
CHANGED_DEFAULTS: dict[str, tuple] = {"shuffle": ("sort", "feistel")}


def same_settings(have: TrainConfig, want: TrainConfig) -> bool:
    """Whether a saved run's config ``have`` counts as the planned config ``want``: equal,
    or differing only in keys of ``CHANGED_DEFAULTS`` where ``have`` holds the old default and
    ``want`` the new one (a run made before that default changed)."""
    if have == want:
        return True
    for f in dataclasses.fields(TrainConfig):
        a, b = getattr(have, f.name), getattr(want, f.name)
        if a != b and CHANGED_DEFAULTS.get(f.name) != (a, b):
            return False
    return True


KEY_HELP = {
    "seed": "first PRNG seed (seed s of --seeds S uses seed + s)",
    "num_envs": "parallel environments per seed",
    "rollout_len": "steps per rollout and env (0 = the env's horizon)",
    "lr": "Adam learning rate (actors and critics)",
    "adam_eps": "Adam epsilon (the paper's 'Adam stepsize')",
    "gamma": "discount",
    "gae_lambda": "GAE lambda",
    "max_grad_norm": "global-norm gradient clipping, per network",
    "value_coef": "value loss coefficient",
    "entropy_coef": "entropy bonus coefficient",
    "entropy_final": "entropy coefficient reached by linear annealing",
    "entropy_anneal_iters": "iterations to anneal entropy_coef to entropy_final (0 = off)",
    "clip_eps": "PPO ratio clipping",
    "value_clip_eps": "value clipping (normalised value space)",
    "huber_delta": "Huber loss delta of the value loss",
    "adv_norm": "normalise advantages per batch (off keeps their scale, e.g. matrix games)",
    "epochs": "PPO epochs per iteration",
    "minibatches": "minibatches per epoch (>= 2 so critics see different splits)",
    "hidden": "MLP hidden sizes, e.g. 64,64 (attention: the layers after pooling)",
    "network": "mlp | attention (entity encoders + self-attention + pooling) | mlp_lstm | "
               "attention_lstm (the same followed by an LSTM, trained on chunks)",
    "embed": "attention: entity embedding size",
    "heads": "attention: number of heads (must divide embed)",
    "attn_blocks": "attention: residual self-attention blocks",
    "lstm_size": "mlp_lstm / attention_lstm: LSTM units (0 = the last hidden layer's size)",
    "chunk_len": "mlp_lstm / attention_lstm: PPO's chunks of timesteps (must divide "
                 "rollout_len)",
    "frozen_network": "best responses: the frozen team's network if not network's "
                      "(set by zacl exploit from the frozen run)",
    "ensemble": "critics per team (0 = 3 with the variance curriculum, else 1)",
    "ensemble_targets": "critic targets: own (each member regresses on the GAE return "
                        "bootstrapped on its own value; default) | shared (every member on "
                        "that of the ensemble mean)",
    "shuffle": "PPO's minibatch permutations: feistel (a random permutation drawn without "
               "a sort, 9x cheaper to draw; zacl/learner/shuffle.py; default) | sort "
               "(jax.random.permutation, the default before 2026-12)",
    "curriculum": "state-buffer curriculum: true | false | auto (on for zacl only); "
                  "also --curriculum zacl|none",
    "p_exp": "probability that an episode starts from the buffer",
    "capacity": "buffer capacity K",
    "delta": "minimum state distance for insertion",
    "score": "progress score: variance | td | gae",
    "score_team": "whose values score states: both | team0 | team1",
    "score_norm": "variance score: none (the paper's) | relative (divided by the mean value "
                  "squared plus the returns' variance; not the paper's; easy-prior states "
                  "enter with score 1 until rescored)",
    "rescore": "stored scores each iteration: latest | running_average | stale",
    "max_insert": "most candidates accepted into the buffer per iteration",
    "score_floor": "added to every score when sampling from the buffer",
    "prior_states": "seed the buffer with this many easy states (env.easy_initial_state)",
    "drop_solved": "ZACL's buffer admits no candidate the env calls already solved "
                   "(env.is_solved, e.g. Ramp-Use: a seeker inside the room or seeing the "
                   "hider; VACL-style, not the paper's)",
    "sampler": "where curriculum starts come from: buffer (ZACL's, default) | uniform (over "
               "the valid state space) | gmm (ALP-GMM-style) | goalgan; also --curriculum",
    "gmm_components": "gmm curriculum: Gaussian components",
    "gmm_iters": "gmm curriculum: EM iterations per training iteration (warm-started)",
    "gmm_uniform": "gmm curriculum: share of draws spread uniformly over the components",
    "gan_steps": "goalgan curriculum: GAN training steps per training iteration",
    "gan_band_lo": "goalgan curriculum: positives score at least this quantile of the window",
    "gan_band_hi": "goalgan curriculum: positives score at most this quantile of the window",
    "phase_eval_episodes": "play this many episodes per seed from the default distribution "
                           "at every log point (logged as eval/...; hide-and-seek detects "
                           "its phases on them; 0 = off)",
    "groups": "opponent groups per learning team (fsp, pfsp, psro, exploit)",
    "pool_size": "past snapshots kept per team (fsp, pfsp)",
    "pool_kind": "fsp/pfsp pool: ring (the latest pool_size) | reservoir (uniform history)",
    "snapshot_every": "iterations between pool snapshots (fsp, pfsp)",
    "pfsp_uniform": "uniform share mixed into PFSP's (1-x)^2 opponent weights",
    "winrate_rate": "EMA rate of PFSP's per-opponent win-rate estimates",
    "psro_population": "policies per team that PSRO trains (budget split evenly)",
    "psro_eval_episodes": "simulated episodes per PSRO payoff-matrix entry",
    "rnad_eta": "R-NaD reward-transform strength eta",
    "rnad_reg_every": "iterations between R-NaD regularisation-policy updates",
    "iters_per_call": "iterations per jitted call (= per log point)",
    "cpu_ynnpack": "CPU only: XLA's fusions on YNNPACK (true, XLA's default) or off it "
                   "(false: products on Eigen; predator-prey 1.16x on one device, tied "
                   "split over cores; attention networks 0.85x)",
    "checkpoint_every": "iterations between checkpoints",
    "buffer_snapshot_every": "iterations between snapshots of the curriculum buffer's "
                             "entity positions and scores in buffers/ (zacl density); 0: none",
    "checkpoint_minutes": "minutes of training between checkpoints at most (also cuts a "
                          "jitted call short, at an iteration boundary)",
    "devices": "devices to shard the seeds (or, with shard=envs, each seed's envs) over",
    "shard": "what devices > 1 splits: seeds (whole seeds per device) or envs (one seed's "
             "envs and minibatches over every device, gradients averaged)",
}


class ConfigError(ValueError):
    """A bad configuration value; ``option`` names the offending option."""

    def __init__(self, option: str, message: str):
        super().__init__(f"{option}: {message}")
        self.option = option


#: what a config.json value of each field type must be, in words
_EXPECTED = {str: "a string", int: "an integer", float: "a finite number",
             bool: "true or false", tuple: "a list of integers such as [64, 64]",
             dict: "an object such as {\"arena_size\": 2.0}"}


def _json_text(value) -> str:
    """``value`` as it reads in a JSON file (``"abc"``, ``2.5``, ``NaN``), for messages."""
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _is_int(value) -> bool:
    """An integer that is not a bool (JSON's ``true`` is no layer size or count)."""
    return isinstance(value, int) and not isinstance(value, bool)


def _converted(value, hint):
    """``value`` as the field type ``hint`` holds it, or ``None`` when it does not fit.

    Ints are numbers too (``"lr": 1``), and JSON writes tuples as lists; the tuple field
    (``hidden``) holds integers.
    """
    if hint is float:
        if _is_int(value) or isinstance(value, float):
            try:
                f = float(value)
            except OverflowError:
                return None
            return f if math.isfinite(f) else None
        return None
    if hint is int:
        return value if _is_int(value) else None
    if hint is tuple:
        ok = isinstance(value, list | tuple) and all(_is_int(x) for x in value)
        return tuple(value) if ok else None
    if hint is dict:
        return value if isinstance(value, dict) and all(isinstance(k, str) for k in value) \
            else None
    return value if isinstance(value, hint) else None


def _from_json(name: str, value, hint):
    """The config.json value of field ``name``, checked against its type ``hint``.

    Raises :class:`ConfigError` naming ``config.json: NAME`` and the expected type.
    """
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if value is None and type(None) in options:
        return None
    for option in options:
        if option is not type(None):
            got = _converted(value, option)
            if got is not None:
                return got
    expected = " or ".join("null" if o is type(None) else _EXPECTED.get(o, o.__name__)
                           for o in options)
    raise ConfigError(f"config.json: {name}", f"expected {expected}, got {_json_text(value)}")


def _parse_value(text: str, current):
    if isinstance(current, bool) or current is None:
        low = text.lower()
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
        if current is None and low in ("none", "auto"):
            return None
        raise ValueError(f"expected true/false, got {text!r}")
    if isinstance(current, int):
        try:
            v = float(text)  # "1e4" is an integer too
        except ValueError:
            v = None
        if v is None or not v.is_integer():
            raise ValueError(f"expected an integer, got {text!r}")
        return int(text) if text.strip().lstrip("+-").isdigit() else int(v)
    if isinstance(current, float):
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"expected a number, got {text!r}") from None
    if isinstance(current, tuple):
        parts = [x.strip() for x in text.replace("(", "").replace(")", "").split(",")]
        try:
            return tuple(int(x) for x in parts if x)
        except ValueError:
            raise ValueError(f"expected comma-separated integers such as 64,64, got "
                             f"{text!r}") from None
    return text


def _parse_env_value(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    return text


def apply_overrides(cfg: TrainConfig, items: list[str]) -> TrainConfig:
    """Apply ``key=value`` strings; ``env.NAME=VALUE`` goes to ``env_kwargs``."""
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    updates: dict = {}
    env_kwargs = dict(cfg.env_kwargs)
    for item in items:
        if "=" not in item:
            raise ConfigError("--set", f"expected key=value, got {item!r}")
        key, text = item.split("=", 1)
        key = key.strip()
        if key.startswith("env."):
            env_kwargs[key[4:]] = _parse_env_value(text)
            continue
        settable = names - {"env", "env_kwargs", "algo"}
        if key not in settable:
            known = ", ".join(sorted(settable))
            raise ConfigError("--set", f"unknown key {key!r} (known: {known}, env.*)")
        try:
            updates[key] = _parse_value(text, getattr(cfg, key))
        except ValueError as e:
            raise ConfigError(f"--set {key}", str(e)) from None
    return dataclasses.replace(cfg, env_kwargs=env_kwargs, **updates)


def _non_finite(value):
    """The first number in ``value`` (a number or nested lists/tuples of them) that is
    nan or infinite, else ``None``; bools and other types are no numbers here."""
    if isinstance(value, list | tuple):
        for v in value:
            bad = _non_finite(v)
            if bad is not None:
                return bad
        return None
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        try:
            return None if math.isfinite(value) else value
        except OverflowError:  # an int too large for a float
            return value
    return None


def _check_finite(cfg: TrainConfig) -> None:
    """Refuse nan and inf in every float field and every ``env.NAME`` value: they pass
    range checks such as ``x > 0`` unnoticed and would poison training silently."""
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"--set {f.name}", f"must be a finite number, got {v}")
    for name, value in cfg.env_kwargs.items():
        bad = _non_finite(value)
        if bad is not None:
            what = "a finite number" if bad is value else "finite numbers only"
            raise ConfigError(f"--set env.{name}", f"must be {what}, got {bad}")


def _check_attention(cfg: TrainConfig) -> None:
    """The attention network's sizes, each reported under its own option."""
    if cfg.embed < 1:
        raise ConfigError("--set embed", f"must be >= 1, got {cfg.embed}")
    if cfg.heads < 1:
        raise ConfigError("--set heads", f"must be >= 1, got {cfg.heads}")
    if cfg.embed % cfg.heads:
        raise ConfigError("--set heads", f"must divide embed = {cfg.embed}, got {cfg.heads}")
    if cfg.attn_blocks < 0:
        raise ConfigError("--set attn_blocks", f"must be >= 0, got {cfg.attn_blocks}")


def _check_sampler(cfg: TrainConfig) -> None:
    from zacl.curriculum.samplers import SAMPLERS

    if cfg.sampler not in SAMPLERS:
        raise ConfigError("--set sampler", f"must be one of {', '.join(SAMPLERS)}, got "
                          f"{cfg.sampler!r}")
    if cfg.drop_solved and cfg.sampler != "buffer":
        raise ConfigError("--set drop_solved", f"filters ZACL's buffer; sampler={cfg.sampler} "
                          "has none")
    if cfg.prior_states and cfg.sampler != "buffer":
        raise ConfigError("--set prior_states", f"seeds ZACL's buffer; sampler={cfg.sampler} "
                          "has none")
    for name in ("gmm_components", "gmm_iters", "gan_steps"):
        if getattr(cfg, name) < 1:
            raise ConfigError(f"--set {name}", f"must be >= 1, got {getattr(cfg, name)}")
    if not 0.0 <= cfg.gmm_uniform <= 1.0:
        raise ConfigError("--set gmm_uniform", f"must lie in [0, 1], got {cfg.gmm_uniform}")
    if not 0.0 <= cfg.gan_band_lo < cfg.gan_band_hi <= 1.0:
        raise ConfigError("--set gan_band_lo", f"needs 0 <= gan_band_lo < gan_band_hi <= 1, "
                          f"got {cfg.gan_band_lo} and {cfg.gan_band_hi}")


def validate(cfg: TrainConfig) -> None:
    """Raise :class:`ConfigError` naming the first bad option."""
    from zacl.curriculum.scores import SCORE_NORMS, SCORE_TEAMS, SCORES

    _check_finite(cfg)
    if cfg.algo not in ALGOS:
        raise ConfigError("--algo", f"unknown algo {cfg.algo!r} (choose from {', '.join(ALGOS)})")
    positive = ["num_envs", "epochs", "minibatches", "iters_per_call", "checkpoint_every",
                "devices", "max_insert", "groups", "pool_size", "snapshot_every",
                "psro_population", "psro_eval_episodes", "rnad_reg_every"]
    for name in positive:
        if getattr(cfg, name) < 1:
            raise ConfigError(f"--set {name}", f"must be >= 1, got {getattr(cfg, name)}")
    if cfg.shard not in ("seeds", "envs"):
        raise ConfigError("--set shard", f"must be seeds or envs, got {cfg.shard!r}")
    if cfg.buffer_snapshot_every < 0:
        raise ConfigError("--set buffer_snapshot_every", f"must be >= 0 (0 = none), got "
                          f"{cfg.buffer_snapshot_every}")
    if not cfg.checkpoint_minutes > 0:
        raise ConfigError("--set checkpoint_minutes", f"must be > 0, got {cfg.checkpoint_minutes}")
    if cfg.rollout_len < 0:
        raise ConfigError("--set rollout_len", f"must be >= 0 (0 = env horizon), got "
                          f"{cfg.rollout_len}")
    if cfg.phase_eval_episodes < 0:
        raise ConfigError("--set phase_eval_episodes", f"must be >= 0 (0 = off), got "
                          f"{cfg.phase_eval_episodes}")
    if cfg.ensemble < 0:
        raise ConfigError("--set ensemble", f"must be >= 0 (0 = by algo), got {cfg.ensemble}")
    if not 0.0 <= cfg.p_exp <= 1.0:
        raise ConfigError("--set p_exp", f"must lie in [0, 1], got {cfg.p_exp}")
    if cfg.capacity < 1:
        raise ConfigError("--set capacity", f"must be >= 1, got {cfg.capacity}")
    if cfg.delta < 0:
        raise ConfigError("--set delta", f"must be >= 0, got {cfg.delta}")
    if cfg.lr <= 0:
        raise ConfigError("--set lr", f"must be > 0, got {cfg.lr}")
    for name in ("gamma", "gae_lambda"):
        if not 0 <= getattr(cfg, name) <= 1:
            raise ConfigError(f"--set {name}", f"must lie in [0, 1], got {getattr(cfg, name)}")
    if cfg.score not in SCORES:
        raise ConfigError("--set score", f"must be one of {', '.join(SCORES)}")
    if cfg.score_norm not in SCORE_NORMS:
        raise ConfigError("--set score_norm", f"must be one of {', '.join(SCORE_NORMS)}")
    if cfg.score_norm != "none" and cfg.score != "variance":
        raise ConfigError("--set score_norm", f"applies to score=variance only, got "
                                              f"score={cfg.score}")
    if cfg.score_team not in SCORE_TEAMS:
        raise ConfigError("--set score_team", f"must be one of {', '.join(SCORE_TEAMS)}")
    if cfg.ensemble_targets not in ("shared", "own"):
        raise ConfigError("--set ensemble_targets", f"must be shared or own, got "
                          f"{cfg.ensemble_targets!r}")
    if cfg.shuffle not in ("sort", "feistel"):
        raise ConfigError("--set shuffle", f"must be sort or feistel, got {cfg.shuffle!r}")
    if cfg.rescore not in ("latest", "running_average", "stale"):
        raise ConfigError("--set rescore", "must be latest, running_average or stale")
    if not cfg.hidden or any(h < 1 for h in cfg.hidden):
        raise ConfigError("--set hidden", "needs one or more positive layer sizes, e.g. 64,64")
    for name in ("max_grad_norm", "clip_eps", "value_clip_eps", "huber_delta", "adam_eps",
                 "score_floor"):
        if getattr(cfg, name) <= 0:
            raise ConfigError(f"--set {name}", f"must be > 0, got {getattr(cfg, name)}")
    if cfg.prior_states < 0:
        raise ConfigError("--set prior_states", f"must be >= 0, got {cfg.prior_states}")
    _check_sampler(cfg)
    if cfg.network not in NETWORKS:
        raise ConfigError("--set network", f"must be one of {', '.join(NETWORKS)}, got "
                          f"{cfg.network!r}")
    if cfg.frozen_network not in ("",) + NETWORKS:
        raise ConfigError("--set frozen_network", f"must be empty or one of "
                          f"{', '.join(NETWORKS)}, got {cfg.frozen_network!r}")
    for name in ("lstm_size", "chunk_len"):
        if getattr(cfg, name) < (0 if name == "lstm_size" else 1):
            raise ConfigError(f"--set {name}", f"must be >= {0 if name == 'lstm_size' else 1}, "
                              f"got {getattr(cfg, name)}")
    _check_attention(cfg)
    if cfg.pool_kind not in ("ring", "reservoir"):
        raise ConfigError("--set pool_kind", f"must be ring or reservoir, got {cfg.pool_kind!r}")
    if not 0.0 <= cfg.pfsp_uniform <= 1.0:
        raise ConfigError("--set pfsp_uniform", f"must lie in [0, 1], got {cfg.pfsp_uniform}")
    if not 0.0 < cfg.winrate_rate <= 1.0:
        raise ConfigError("--set winrate_rate", f"must lie in (0, 1], got {cfg.winrate_rate}")
    if cfg.entropy_anneal_iters < 0:
        raise ConfigError("--set entropy_anneal_iters", "must be >= 0 (0 = no annealing)")
    for name in ("value_coef", "entropy_coef", "entropy_final", "rnad_eta"):
        if getattr(cfg, name) < 0:
            raise ConfigError(f"--set {name}", f"must be >= 0, got {getattr(cfg, name)}")
    r = cfg.resolved()
    if r.curriculum and r.score == "variance" and r.ensemble < 2:
        raise ConfigError("--set ensemble", f"the variance score needs >= 2 critics per team, "
                          f"got {r.ensemble} (set ensemble=3 or score=td|gae)")
