"""Command line: ``zacl train``, ``zacl envs``, ``zacl exploit``, ``zacl bench`` and more.

Every bad value is reported as one line naming the option, with exit status 2, before
anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

from zacl.config import ALGOS, CURRICULA, ConfigError, TrainConfig, apply_overrides, validate
from zacl.experiments.responses import DEFAULT_BR_MAX_MULT

EPILOG_TRAIN = """\
examples:
  zacl train predator-prey --algo zacl --steps 2000000 --out runs/zacl
  zacl train predator-prey --algo mappo --steps 2e6 --seeds 3 --out runs/mappo \\
      --set num_envs=200 --set env.num_obstacles=3
  zacl train predator-prey --algo fsp --curriculum zacl --steps 2e6 --out runs/fsp-zacl
  zacl train predator-prey --algo psro --set psro_population=3 --steps 3e6 --out runs/psro
  zacl train --resume runs/zacl --steps 4000000     # continue runs/zacl to 4M steps
  zacl envs predator-prey                           # every env.NAME parameter, with defaults

algos (all on the same MAPPO learner; --curriculum combines with every one):
  zacl      self-play (latest vs latest) with the ZACL curriculum (3 critics per team)
  mappo     self-play without curriculum (the same as selfplay)
  selfplay  latest vs latest
  fsp       half the envs train each team against a uniformly drawn past snapshot of the
            other (pool_size snapshots, one every snapshot_every iterations)
  pfsp      as fsp, opponents drawn in proportion to (1 - x)^2 of the learner's estimated
            win rate x (its return's position in the range horizon * reward_bounds)
  psro      psro_population best responses per team to the other's Nash meta-strategy
            (payoff matrix simulated, meta-game solved by LP; payoff steps are samples)
  rnad      self-play on R-NaD's transformed reward (rnad_eta, rnad_reg_every)

--set keys (paper Table 2 defaults; see docs/design.md):
{keys}
  env.NAME=VALUE          environment parameter, e.g. env.num_predators=2, env.horizon=100;
                          `zacl envs ENV` lists every one with its default

Ctrl-C writes a checkpoint and prints the command that resumes the run.
"""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _config_keys_help() -> str:
    from zacl.config import KEY_HELP

    lines = []
    for f in dataclasses.fields(TrainConfig):
        if f.name in ("env", "env_kwargs", "algo"):
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        lines.append(f"  {f.name + '=' + as_typed(default):<24}{KEY_HELP.get(f.name, '')}")
    return "\n".join(lines)


def as_typed(value) -> str:
    """A default as one would type it after ``--set key=``: true, auto, 64,64, 0.0005."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "auto"
    if isinstance(value, tuple | list):
        return ",".join(as_typed(v) for v in value)
    return str(value)


#: one line per built-in env for ``zacl envs``; other envs show their docstring's first line
ENV_DESCRIPTIONS = {
    "predator-prey": "the paper's predator-prey (Appendix B): MPE simple_tag physics, arena "
                     "[-1,1]^2, 2 obstacles",
    "predator-prey-sacl": "predator-prey in the SACL layout: 4 x 4 arena, corner spawns",
    "hide-and-seek": "OpenAI's quadrant hide-and-seek (paper 5.2): a box, a ramp, a room "
                     "with one door, locks, vision cones",
    "hide-and-seek-ramp-use": "cooperative Ramp-Use (paper 5.4): the seeker must get the "
                              "ramp to the room's wall to see the hider inside",
    "rps": "rock-paper-scissors as a one-step game (exact exploitability)",
    "biased-rps": "biased rock-paper-scissors (Nash 1/2, 1/3, 1/6) as a one-step game",
    "grid-pursuit": "a tiny grid predator-prey game solved exactly (exact exploitability)",
}


def _env_description(name: str, env) -> str:
    from zacl.envs import _REGISTRY

    text = ENV_DESCRIPTIONS.get(name)
    if text is None:
        for obj in (_REGISTRY.get(name), type(env)):
            doc = (getattr(obj, "__doc__", None) or "").strip()
            if doc:
                text = doc.splitlines()[0].rstrip(".")
                break
    sizes = " vs ".join(f"{t} x{n}" for t, n in zip(env.team_names, env.team_sizes,
                                                     strict=True))
    return f"{text + '; ' if text else ''}{sizes}, horizon {env.horizon}"


def _field_comments(cls) -> dict:
    """Comments of a config dataclass's fields in its source: the one after the field on
    its line, else the comment lines just above it."""
    import inspect
    import io
    import re
    import textwrap
    import tokenize

    try:
        lines = textwrap.dedent(inspect.getsource(cls)).splitlines()
    except (OSError, TypeError):
        return {}
    out, above = {}, []
    for ln in lines[1:]:
        st = ln.strip()
        if st.startswith("#"):
            above.append(st.lstrip("#").strip())
            continue
        m = re.match(r"(\w+)\s*:", st)
        if m:
            try:
                toks = list(tokenize.generate_tokens(io.StringIO(st + "\n").readline))
            except (tokenize.TokenError, SyntaxError):
                toks = []
            trailing = [t.string.lstrip("#").strip() for t in toks if t.type == tokenize.COMMENT]
            text = trailing[0] if trailing else " ".join(above)
            if text:
                out[m.group(1)] = text
        above = []
    return out


def env_parameters(env) -> list[tuple[str, str, object, str]]:
    """(name, type, default, comment) of every parameter of ``env``: the fields of its
    ``cfg`` dataclass (values as this env builds them), else its constructor's keywords."""
    import inspect

    cfg = getattr(env, "cfg", None)
    if dataclasses.is_dataclass(cfg):
        notes = _field_comments(type(cfg))
        return [(f.name, type(getattr(cfg, f.name)).__name__, getattr(cfg, f.name),
                 notes.get(f.name, "")) for f in dataclasses.fields(cfg)]
    rows = []
    for p in inspect.signature(type(env).__init__).parameters.values():
        if p.name in ("self", "name", "game") or p.default is inspect.Parameter.empty:
            continue
        value = getattr(env, p.name, p.default)
        rows.append((p.name, type(value).__name__, value, ""))
    return rows


def _envs(args) -> int:
    import textwrap

    from zacl.envs import make, registered

    prog = "zacl envs"
    if args.name is not None and args.name not in registered():
        return _fail(prog, f"NAME: unknown env {args.name!r} (registered: "
                     f"{', '.join(registered())})")
    out = []  # printed at once (a pipe into head gets it whole)
    if args.name is None:
        out.append("registered environments (`zacl envs NAME` lists its parameters):")
        for name in registered():
            out.append(textwrap.fill(_env_description(name, make(name)), 100,
                                     initial_indent=f"  {name:<24}", subsequent_indent=" " * 26))
        print("\n".join(out))
        return 0
    env = make(args.name)
    out.append(f"{args.name}: {_env_description(args.name, env)}")
    rows = env_parameters(env)
    if rows:
        out.append(f"parameters (set with --set env.NAME=VALUE; defaults of {args.name}):")
        width = max(24, max(len(n) + len(as_typed(v)) + 3 for n, _, v, _ in rows))
        for name, kind, value, note in rows:
            head = f"  {name + '=' + as_typed(value):<{width}}{kind:<7}"
            out.append(textwrap.fill(note, 100, initial_indent=head,
                                     subsequent_indent=" " * len(head)) if note else head.rstrip())
    else:
        out.append("no parameters")
    defaults = dict(getattr(env, "config_defaults", None) or {})
    if defaults:
        out.append(f"training defaults {args.name} sets (--set KEY=VALUE overrides them):")
        plain = [f"{k}={as_typed(v)}" for k, v in defaults.items() if not isinstance(v, dict)]
        lines = [", ".join(plain)] if plain else []
        for key, value in defaults.items():
            if isinstance(value, dict):  # "algo:NAME": defaults for that algo only
                lines.append(f"with --algo {key.split(':', 1)[1]}: "
                             + ", ".join(f"{k}={as_typed(v)}" for k, v in value.items()))
        out += [textwrap.fill(ln, 100, initial_indent="  ", subsequent_indent="    ")
                for ln in lines]
    print("\n".join(out))
    return 0


def _steps(text: str) -> int:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of env steps, got {text!r}") from None
    if v != v or v < 1 or v > 1e13:
        raise argparse.ArgumentTypeError(f"must be a positive number of env steps, got {text}")
    return int(v)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    from zacl.envs import registered

    p = _Parser(prog="zacl", description="ZACL: automatic curricula for two-team zero-sum "
                "multi-agent RL, in JAX. Train, resume and benchmark from the command line.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    t = sub.add_parser(
        "train", help="train ZACL or MAPPO on a registered environment (or resume a run)",
        description="Train ZACL (MAPPO + value-ensemble curriculum) or plain MAPPO. Shows a "
        "progress bar, writes DIR/config.json, DIR/metrics.jsonl, DIR/checkpoint.npz, "
        "DIR/summary.json (and TensorBoard events in DIR/tb if tensorboardX is installed; a "
        "Weights & Biases run with --wandb), then prints an evaluation against random "
        "opponents. Uses every device: on a CPU the cores (at most 8) as host devices, "
        "whole seeds per device when they split evenly, else each seed's envs split over "
        "them (shard=envs; self-play schemes); it prints which. --set devices=1, or "
        "ZACL_DEVICES=1 in the environment, keeps a run on one device (ZACL_DEVICES=N: at "
        "most N).",
        epilog=EPILOG_TRAIN.format(keys=_config_keys_help()),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    t.add_argument("env", nargs="?", metavar="ENV",
                   help=f"environment name: {', '.join(registered())} (`zacl envs ENV` lists "
                   "its env.NAME parameters)")
    t.add_argument("--algo", choices=ALGOS, default=None, metavar="ALGO",
                   help=f"training scheme: {', '.join(ALGOS)} (see below); default zacl")
    t.add_argument("--curriculum", choices=CURRICULA, default=None,
                   help="initial-state curriculum: zacl (ZACL's value-ensemble buffer), "
                   "uniform (uniform over the valid state space), gmm (ALP-GMM-style "
                   "mixture), goalgan (GoalGAN generator) or none; default zacl for --algo "
                   "zacl, none otherwise")
    t.add_argument("--steps", type=_steps, default=None, metavar="N",
                   help="env steps per seed to train for (a new run: default 2e6; with "
                   "--resume: the new total, default the run's own). One step = one joint "
                   "step of one environment; rounded up to whole iterations")
    t.add_argument("--seeds", type=_positive_int, default=1, metavar="S",
                   help="independent seeds trained at once (vmapped), default 1")
    t.add_argument("--out", metavar="DIR", help="run directory (must be new or empty)")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value (repeatable); keys listed below")
    t.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint")
    t.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    t.add_argument("--no-eval", action="store_true",
                   help="skip the evaluation against random opponents at the end")
    t.add_argument("--wandb", nargs="?", const="zacl", default=None, metavar="PROJECT",
                   help="also log every scalar to Weights & Biases, in PROJECT (default zacl; "
                   "pip install '.[wandb]'; WANDB_MODE=offline logs to DIR/wandb)")

    e = sub.add_parser(
        "exploit", help="exploitability: train a best response to a frozen team of a run",
        description="Freeze TEAM of a trained run (what the method outputs: its latest "
        "policy, or for PSRO its Nash meta-strategy and for FSP its pool's uniform mixture), "
        "train a fresh best response for the other team with MAPPO "
        "and no curriculum from the default initial distribution (with the env's best-"
        "response settings, e.g. predator-prey's 16 minibatches at lr 1e-3; --set changes "
        "them), evaluate it on >= 1000 "
        "episodes per seed and write DIR/exploit.json (br_return_mean, br_return_std over "
        "seeds, still_improving, the learning curve). DIR is also a normal run directory.",
        epilog="example:\n  zacl exploit runs/zacl --team prey --steps 2e6 --out runs/zacl/exploit",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("run_dir", metavar="RUN_DIR", help="a directory written by zacl train")
    e.add_argument("--team", required=True, help="the team to freeze, e.g. prey")
    e.add_argument("--steps", type=_steps, default=2_000_000, metavar="N",
                   help="best-response training env steps per seed (default 2e6)")
    e.add_argument("--out", required=True, metavar="DIR", help="new directory for the result")
    e.add_argument("--policy", choices=("auto", "latest", "mixture"), default="auto",
                   help="what to freeze: latest policy, or the run's mixture (PSRO "
                   "meta-strategy; FSP/PFSP pool uniform); auto = the method's output: mixture for "
                   "psro and fsp, latest otherwise")
    e.add_argument("--max-steps", type=_steps, default=None, metavar="N",
                   help="if the best response is still improving at the end of --steps, "
                   "train it on from its checkpoint, its budget doubled each time, until it "
                   "stops improving or reaches N steps (default: never)")
    e.add_argument("--episodes", type=_positive_int, default=1000,
                   help="evaluation episodes per seed (>= 1000, default 1000)")
    e.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a best-response config value (as zacl train --set)")
    e.add_argument("--no-progress", action="store_true", help="do not show the progress bar")

    tb = sub.add_parser(
        "table1", help="the paper's Table 1: train every method, measure the prey's "
        "exploitability", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Train ZACL, self-play, FSP, PFSP, R-NaD, PSRO and PSRO-3x on predator-prey "
        "or --env (seeds vmapped), freeze each prey (FSP and PFSP both as their "
        "latest policy and as their pool's mixture), train --br-seeds MAPPO best "
        "responses against it for --br-mult times the method's own training samples, "
        "check each prey against every other method's responses too (cross-play), "
        "and write DIR/table1.md (strongest best response per seed, mean and 95% "
        "bootstrap interval, ZACL against every method), DIR/table1.json, "
        "DIR/table1.png and DIR/curves.png. Running the same command again resumes "
        "where it stopped.",
        epilog="examples:\n  zacl table1 --out runs/table1                 # 1M steps x 3 "
        "seeds per method, 3 BRs at 2x\n  zacl table1 --paper-budget --out runs/table1-15M  "
        "# 15M steps x 3 seeds (PSRO-3x 45M)\n  zacl table1 --env predator-prey-sacl --steps 3e6 "
        "--out runs/table1-sacl  # SACL's layout")
    tb.add_argument("--env", default="predator-prey", metavar="ENV",
                    help="an env with predator and prey teams: predator-prey (the paper's, "
                    "the default) or predator-prey-sacl; the paper's numbers are shown for "
                    "predator-prey only")
    tb.add_argument("--steps", type=_steps, default=None, metavar="N",
                    help="training env steps per method and seed (default 1e6; PSRO-3x gets 3N)")
    tb.add_argument("--br-mult", type=float, default=2.0, metavar="X",
                    help="best-response env steps as a multiple of the method's own training "
                    "samples (default 2)")
    tb.add_argument("--br-max-mult", type=float, default=DEFAULT_BR_MAX_MULT, metavar="X",
                    help="a best response still improving at the end of its budget trains "
                    "on, its budget doubled each time, up to this multiple (default "
                    f"{DEFAULT_BR_MAX_MULT:g}; --br-max-mult equal to --br-mult: never)")
    tb.add_argument("--br-seeds", type=_positive_int, default=3, metavar="R",
                    help="independent best responses per frozen policy; per training seed "
                    "the strongest counts (default 3)")
    tb.add_argument("--seeds", type=_positive_int, default=None, metavar="S",
                    help="seeds per method, vmapped (default 3)")
    tb.add_argument("--paper-budget", action="store_true",
                    help="the paper's budget: 15M steps per seed (PSRO-3x 45M), 3 seeds")
    tb.add_argument("--methods", default=None, metavar="LIST",
                    help="comma-separated subset of: zacl,selfplay,fsp,pfsp,rnad,psro,psro3x")
    tb.add_argument("--out", required=True, metavar="DIR", help="output directory")
    tb.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for every method's training (as zacl train --set)")
    tb.add_argument("--no-cross-play", action="store_true",
                    help="do not check each frozen prey against every other method's best "
                    "responses once all are done (inference only, minutes; see "
                    "docs/zerosum.md)")
    tb.add_argument("--no-progress", action="store_true", help="do not show progress bars")

    cp = sub.add_parser(
        "compare", help="exploitability of several methods along training, with strong "
        "best responses and 95%% confidence intervals",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Train every method (seeds vmapped), snapshot it at --points budgets, "
        "train --br-seeds best responses against the frozen --team of every snapshot for "
        "--br-mult times its training steps, and write DIR/compare.md, DIR/compare.json, "
        "DIR/compare.png and DIR/curves.png: per point the strongest and the mean best "
        "response, means over seeds with 95% bootstrap intervals, BRs still improving, and "
        "for each pair of methods the difference, its interval and Welch's p ('tied' when "
        "the two methods' 95% intervals overlap). "
        "The frozen team is the method's output (FSP: its pool's mixture; PSRO: its Nash "
        "mixture, with --points 1 only; otherwise the latest policy). Running the same "
        "command again resumes where it stopped.",
        epilog="examples:\n  zacl compare predator-prey --out ~/runs/cmp   # zacl vs mappo, "
        "3 seeds x 5M, 3 points, 3 BRs at 2x\n  zacl compare predator-prey --methods "
        "zacl,own=zacl,ensemble_targets=own --steps 2e6 --points 1 --br-seeds 1 --out "
        "~/runs/targets")
    cp.add_argument("env", metavar="ENV", help=f"environment name: {', '.join(registered())}")
    cp.add_argument("--methods", action="append", default=None, metavar="SPEC",
                    help="a method: an algo (zacl, mappo, fsp, ...) or NAME=ALGO,key=value,... "
                    "with config overrides for it alone; repeatable, or comma-separated plain "
                    "algos (default: zacl and mappo)")
    cp.add_argument("--steps", type=_steps, default=5_000_000, metavar="N",
                    help="training env steps per method and seed (default 5e6)")
    cp.add_argument("--seeds", type=_positive_int, default=3, metavar="S",
                    help="training seeds per method, vmapped (default 3; at least 2)")
    cp.add_argument("--points", type=_positive_int, default=3, metavar="P",
                    help="snapshots along training, evenly spaced (default 3)")
    cp.add_argument("--br-mult", type=float, default=2.0, metavar="X",
                    help="best-response budget as a multiple of the snapshot's (default 2)")
    cp.add_argument("--br-max-mult", type=float, default=DEFAULT_BR_MAX_MULT, metavar="X",
                    help="a best response still improving at the end of its budget trains "
                    "on, its budget doubled each time, up to this multiple of the "
                    f"snapshot's (default {DEFAULT_BR_MAX_MULT:g}; equal to --br-mult: never)")
    cp.add_argument("--br-seeds", type=_positive_int, default=3, metavar="R",
                    help="independent best responses per snapshot (default 3)")
    cp.add_argument("--team", default="prey", help="the team to freeze (default prey)")
    cp.add_argument("--out", required=True, metavar="DIR", help="output directory")
    cp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for every method's training")
    cp.add_argument("--br-set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for the best responses")
    cp.add_argument("--no-progress", action="store_true", help="do not show progress bars")

    ab = sub.add_parser(
        "ablate", help="one of the paper's ablation families (Figs. 6, 7, 8, 10): ZACL "
        "variants compared by exploitability, and whether the paper's ordering holds",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="FAMILY is metric (variance / td / gae, Fig. 6), sampler (buffer / gmm "
        "/ goalgan / uniform, Fig. 7), rescore (latest / running_average / stale, Fig. 8) or "
        "p_exp (0.1 / 0.7 / 0.9, Fig. 10). Every variant is trained and measured as by zacl "
        "compare (same options, resumable the same way), and DIR/ablate.md, "
        "DIR/ablate.json and DIR/ablate.png say per claim of the paper whether it holds, is "
        "tied (the two variants' 95% intervals overlap) or is reversed.",
        epilog="example:\n  zacl ablate sampler predator-prey --seeds 3 --steps 2e6 --out "
        "~/runs/ablate-sampler")
    ab.add_argument("family", metavar="FAMILY", help="metric, sampler, rescore or p_exp")
    ab.add_argument("env", metavar="ENV", help=f"environment name: {', '.join(registered())}")
    for a in cp._actions:  # zacl compare's options, except --methods
        if a.option_strings and a.dest not in ("help", "methods"):
            ab._add_action(a)
    ab.add_argument("--from", dest="start", default=None, metavar="RUN_DIR",
                    help="start every variant from this run's final policies, critics, "
                    "optimisers and normalisers (and its curriculum buffer where the shapes "
                    "agree); --steps then counts from there")

    ev = sub.add_parser("envs", help="list the registered environments, or one env's "
                        "parameters (--set env.NAME=VALUE) with their defaults",
                        description="Without NAME: every registered environment with a "
                        "one-line description. With NAME: every parameter of that env "
                        "(set with zacl train --set env.NAME=VALUE) with its type, default "
                        "and meaning, and the training defaults the env changes.")
    ev.add_argument("name", nargs="?", metavar="NAME", help="an environment name")

    pl = sub.add_parser("plot", help="learning curves of one or more runs",
                        description="Draw team returns, exploitability (exploit.json files in "
                        "or under the run directories), buffer statistics and hide-and-seek "
                        "phases against env steps, mean and spread over seeds.")
    pl.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    pl.add_argument("--out", required=True, metavar="FILE.png")
    pl.add_argument("--labels", default=None, help="comma-separated legend labels")

    dn = sub.add_parser("density", help="where the curriculum starts episodes (paper Fig. 4)",
                        description="Draw the score-weighted density of one entity's position "
                        "over the curriculum buffer's states at several points of training, "
                        "beside the same under the default start distribution rho_0 (from the "
                        "run's buffer snapshots, buffers/it-*.npz).")
    dn.add_argument("run_dir", metavar="RUN_DIR")
    dn.add_argument("--entity", default=None,
                    help="e.g. 'prey 0', 'predator 1', 'hider 0', 'ramp 0' (default: the prey, "
                    "or a hider)")
    dn.add_argument("--points", type=_positive_int, default=4,
                    help="snapshots to draw, evenly spaced over training (default 4)")
    dn.add_argument("--out", default=None, metavar="FILE.png",
                    help="default RUN_DIR/density-<entity>.png")

    rd = sub.add_parser("render", help="render an episode of a trained run as a GIF",
                        description="Play one episode with the run's trained policies (both "
                        "teams) from the default initial distribution (or, with --start "
                        "buffer, from a state of the run's curriculum buffer) and write a GIF. "
                        "Every frame shows the step, both teams' returns so far, where the "
                        "episode started, and a legend of the colours.")
    rd.add_argument("run_dir", metavar="RUN_DIR",
                    help="a run directory written by zacl train (its checkpoint is played)")
    rd.add_argument("--out", required=True, metavar="FILE.gif", help="the GIF file to write")
    rd.add_argument("--seed-index", type=int, default=0, help="which trained seed (default 0)")
    rd.add_argument("--episode-seed", type=int, default=0, help="PRNG seed of the episode")
    rd.add_argument("--greedy", action="store_true", help="most likely actions, not sampled")
    rd.add_argument("--fps", type=float, default=10.0,
                    help="frames (env steps) per second of the GIF (default 10)")
    rd.add_argument("--start", choices=("default", "buffer"), default="default",
                    help="where the episode starts: a draw from the env's default "
                    "distribution (default), or a state of the run's curriculum buffer drawn "
                    "as training draws them (by score)")

    b = sub.add_parser("bench", help="measure env and training throughput on this machine",
                       description="Raw env steps/s (random actions) at several batch sizes, "
                       "training env steps/s (compile time apart) for mappo and zacl with the "
                       "env's default settings, and peak memory. On a CPU the cores are also "
                       "exposed as devices and the largest batch is timed split over them.")
    b.add_argument("--env", default="predator-prey", help="environment, default predator-prey")
    b.add_argument("--json", action="store_true", help="print the results as one JSON object")
    b.add_argument("--quick", action="store_true", help="fewer repetitions (for smoke tests)")
    b.add_argument("--devices", type=int, default=min(os.cpu_count() or 1, 8), metavar="N",
                   help="host devices to split the largest env batch over (sets XLA_FLAGS="
                   "--xla_force_host_platform_device_count=N unless XLA_FLAGS already sets "
                   "it; 1: no split; default: the CPU cores, at most 8)")
    return p


def _fail(prog: str, msg: str) -> int:
    """One line on stderr, exit status 2; with ``ZACL_DEBUG=1`` the traceback of the
    exception being handled (if any) comes first."""
    if os.environ.get("ZACL_DEBUG") and sys.exc_info()[0] is not None:
        import traceback

        traceback.print_exc()
    print(f"{prog}: error: {msg}", file=sys.stderr)
    return 2


def _train(args) -> int:
    import jax

    from zacl import envs
    from zacl.train import (
        WANDB_HINT,
        Interrupted,
        LoggerError,
        NonFiniteError,
        Run,
        RunDirError,
        auto_devices,
        check_new_run_dir,
        format_summary,
        load_run,
        train,
    )

    prog = "zacl train"
    if args.wandb is not None:
        import importlib.util

        if importlib.util.find_spec("wandb") is None:
            return _fail(prog, WANDB_HINT)
    try:
        if args.resume:
            if (args.env or args.algo or args.out or args.set or args.seeds != 1
                    or args.curriculum):
                return _fail(prog, "--resume: give only --steps with --resume (the run's own "
                             "config is used)")
            run = load_run(args.resume, args.steps)
            if run.generations and args.steps is not None:
                with open(run.path("config.json")) as f:
                    planned = json.load(f)["total_steps"]
                if args.steps != planned:
                    raise ConfigError("--steps", f"a psro run's generations are fixed by its "
                                      f"budget ({planned:,} steps); resume it without --steps")
            resume = True
        else:
            if not args.env:
                return _fail(prog, "ENV: give an environment name (or --resume DIR)")
            if not args.out:
                return _fail(prog, "--out: give a run directory")
            if args.env not in envs.registered():
                return _fail(prog, f"ENV: unknown env {args.env!r} (registered: "
                             f"{', '.join(envs.registered())})")
            cfg = TrainConfig.for_env(args.env, args.algo or "zacl")
            cfg = apply_overrides(cfg, args.set)
            if args.curriculum is not None:
                on, sampler = CURRICULA[args.curriculum]
                cfg = dataclasses.replace(cfg, curriculum=on, sampler=sampler)
            validate(cfg)
            check_new_run_dir(args.out, resume_hint=True)
            why = None
            if not _devices_set(args):  # every core (or GPU) unless told otherwise
                one = cfg
                cfg, why = auto_devices(cfg, args.seeds, min(len(jax.devices()),
                                                             _device_cap() or 10**6))
            try:
                try:
                    run = Run(cfg, args.seeds, args.steps or 2_000_000, args.out)
                except ConfigError:
                    if why is None:
                        raise
                    why = None  # the split does not fit this config: one device
                    run = Run(one, args.seeds, args.steps or 2_000_000, args.out)
            except (TypeError, ValueError) as e:
                if isinstance(e, ConfigError):
                    raise
                raise ConfigError("--set env.*", str(e)) from None
            if why:
                print(f"{prog}: {why}", flush=True)
            resume = False
        validate(run.cfg)
        if resume:
            done = _checkpoint_iteration(run)
            if done >= run.total_iters and os.path.isfile(run.path("summary.json")):
                print(f"{run.out} already holds {done * run.trainer.steps_per_iteration:,} env "
                      f"steps (>= {run.total_steps:,}); nothing to do")
                return 0
        summary = train(run, resume=resume, progress=not args.no_progress,
                        evaluate=not args.no_eval, wandb_project=args.wandb)
    except (ConfigError, RunDirError, LoggerError) as e:
        return _fail(prog, str(e))
    except NonFiniteError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return e.exit_code
    except Interrupted as e:
        if not e.checkpointed:
            print(f"{prog}: stopped at once; the last checkpoint is kept (continue with: zacl "
                  f"train --resume {run.out})", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        return 130
    print(format_summary(run, summary))
    return 0


def _exploit(args) -> int:
    from zacl.evaluation.exploit import exploit, format_result
    from zacl.train import NonFiniteError, RunDirError

    prog = "zacl exploit"
    if args.max_steps is not None and args.max_steps < args.steps:
        return _fail(prog, f"--max-steps: must be >= --steps ({args.steps:,}), got "
                     f"{args.max_steps:,}")
    try:
        kw = dict(policy=args.policy, episodes=args.episodes, overrides=args.set,
                  progress=not args.no_progress)
        result = exploit(args.run_dir, args.team, args.steps, args.out, **kw)
        while result["still_improving"] and result["br_steps"] < (args.max_steps or 0):
            budget = min(args.max_steps, 2 * result["br_steps"])
            print(f"still improving after {result['br_steps']:,} steps; training on to "
                  f"{budget:,}")
            result = exploit(args.run_dir, args.team, budget, args.out, resume=True, **kw)
    except (ConfigError, RunDirError) as e:
        return _fail(prog, str(e).replace("--resume: ", "RUN_DIR: "))
    except NonFiniteError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt as e:
        return getattr(e, "exit_code", 130)
    print(format_result(result))
    print(f"written: {args.out}/exploit.json")
    return 0


def _table1(args) -> int:
    from zacl.experiments.table1 import DEFAULT_STEPS, METHODS, PAPER_STEPS, format_table, table1

    prog = "zacl table1"
    steps = args.steps or (PAPER_STEPS if args.paper_budget else DEFAULT_STEPS)
    seeds = args.seeds or 3
    methods = None
    if args.methods:
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        known = [m[0] for m in METHODS]
        bad = [m for m in methods if m not in known]
        if bad:
            return _fail(prog, f"--methods: unknown {', '.join(bad)} (known: {', '.join(known)})")
    from zacl.envs import registered

    if args.env not in registered():
        return _fail(prog, f"--env: unknown {args.env!r} (known: {', '.join(registered())})")

    def run():
        validate(apply_overrides(TrainConfig(), args.set))
        table1(args.out, steps=steps, seeds=seeds, br_mult=args.br_mult,
               br_max_mult=args.br_max_mult, br_seeds=args.br_seeds, methods=methods,
               overrides=args.set, env=args.env, progress=not args.no_progress,
               cross=not args.no_cross_play)

    return _experiment(prog, args.out, run, lambda: format_table(args.out),
                       "table1.md, table1.json, table1.png, curves.png")


def _experiment(prog: str, out: str, run, report, written: str) -> int:
    """Run a resumable experiment command: one line and exit 2 for bad input, the resume
    hint on Ctrl-C, the report and the files written at the end."""
    from zacl.train import NonFiniteError, RunDirError

    try:
        if os.path.exists(out) and not os.path.isdir(out):
            raise RunDirError(f"--out: {out} exists and is not a directory")
        run()
    except (ConfigError, RunDirError) as e:
        return _fail(prog, str(e))
    except NonFiniteError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt as e:
        print(f"interrupted; run the same command again to resume in {out}")
        return getattr(e, "exit_code", 130)
    print(report())
    print(f"written: {out}/{written}")
    return 0


def _compare(args) -> int:
    from zacl.experiments.compare import compare, format_report

    prog = "zacl compare"
    methods = []
    for spec in args.methods or ["zacl,mappo"]:
        # "a,b" is two plain algos; "name=algo,k=v" one method with overrides
        methods += [spec] if "=" in spec else [m for m in spec.split(",") if m.strip()]
    bad = _bad_comparison_args(args)
    if bad:
        return _fail(prog, bad)

    def run():
        compare(args.out, args.env, methods, steps=args.steps, seeds=args.seeds,
                points=args.points, br_mult=args.br_mult, br_seeds=args.br_seeds,
                team=args.team, overrides=args.set, br_overrides=args.br_set,
                progress=not args.no_progress, br_max_mult=args.br_max_mult)

    return _experiment(prog, args.out, run, lambda: format_report(args.out),
                       "compare.md, compare.json, compare.png, curves.png")


def _bad_comparison_args(args) -> str | None:
    """What is wrong with zacl compare's (and ablate's) ENV and --br-mult, or None."""
    from zacl.envs import registered

    if args.env not in registered():
        return f"ENV: unknown environment {args.env!r} (choose from {', '.join(registered())})"
    if not args.br_mult > 0:
        return f"--br-mult: must be > 0, got {args.br_mult}"
    return None


def _ablate(args) -> int:
    from zacl.experiments.ablate import FAMILIES, ablate, format_report

    prog = "zacl ablate"
    if args.family not in FAMILIES:
        return _fail(prog, f"FAMILY: unknown family {args.family!r} (choose from "
                     f"{', '.join(FAMILIES)})")
    bad = _bad_comparison_args(args)
    if bad:
        return _fail(prog, bad)

    def run():
        ablate(args.out, args.family, args.env, steps=args.steps, seeds=args.seeds,
               points=args.points, br_mult=args.br_mult, br_seeds=args.br_seeds,
               team=args.team, overrides=args.set, br_overrides=args.br_set,
               progress=not args.no_progress, start=args.start,
               br_max_mult=args.br_max_mult)

    if args.start is not None and not os.path.isfile(os.path.join(args.start, "config.json")):
        return _fail(prog, f"--from: {args.start} is not a zacl run directory (no config.json)")
    return _experiment(prog, args.out, run, lambda: format_report(args.out),
                       "ablate.md, ablate.json, ablate.png, compare.md, curves.png")


def _plot(args) -> int:
    from zacl.viz.plots import plot_runs

    prog = "zacl plot"
    for d in args.run_dirs:
        if not os.path.isfile(os.path.join(d, "metrics.jsonl")):
            return _fail(prog, f"RUN_DIR: {d} is not a zacl run directory (no metrics.jsonl)")
    labels = args.labels.split(",") if args.labels else None
    if labels is not None and len(labels) != len(args.run_dirs):
        return _fail(prog, f"--labels: {len(labels)} labels for {len(args.run_dirs)} runs")
    try:
        plot_runs(args.run_dirs, args.out, labels=labels)
    except (ValueError, ImportError) as e:
        return _fail(prog, str(e))
    print(f"written: {args.out}")
    return 0


def _density(args) -> int:
    from zacl.train import RunDirError
    from zacl.viz.density import DensityError, plot_density

    try:
        out = plot_density(args.run_dir, out=args.out, entity=args.entity, points=args.points)
    except (DensityError, ConfigError, RunDirError, ImportError) as e:
        return _fail("zacl density", str(e))
    print(f"written: {out}")
    return 0


def _render(args) -> int:
    import jax

    from zacl.evaluation.play import play_episode
    from zacl.train import RunDirError, load_run, load_state

    prog = "zacl render"
    try:
        run = load_run(args.run_dir)
    except RunDirError as e:
        return _fail(prog, str(e).replace("--resume: ", "RUN_DIR: "))
    if not 0 <= args.seed_index < run.seeds:
        return _fail(prog, f"--seed-index: the run has {run.seeds} seed(s), got "
                     f"{args.seed_index}")
    try:
        from zacl.viz.render import frames_for, save_gif
    except ImportError as e:
        return _fail(prog, str(e))
    try:
        ts, _ = load_state(run)
    except RunDirError as e:
        return _fail(prog, str(e))
    params = jax.tree.map(lambda x: x[args.seed_index], ts.actor_params)
    init, start = None, None  # None: the renderers say "start: default distribution (rho_0)"
    if args.start == "buffer":
        from zacl.curriculum.buffer import sample_indices

        if ts.buffer is None or run.cfg.sampler != "buffer":
            return _fail(prog, "--start: the run has no curriculum buffer (trained without "
                         "--curriculum zacl); use --start default")
        buf = jax.tree.map(lambda x: x[args.seed_index], ts.buffer)
        if int(buf.size) == 0:
            return _fail(prog, "--start: the run's curriculum buffer is empty")
        idx = int(sample_indices(buf, jax.random.PRNGKey(args.episode_seed + 1), 1,
                                 run.cfg.score_floor)[0])
        init = jax.tree.map(lambda x: x[idx], buf.states)
        start = (f"start: curriculum buffer state {idx} (score {float(buf.scores[idx]):.3g}; "
                 f"{int(buf.size)} stored)")
    states, rewards, _ = play_episode(run.trainer, params, jax.random.PRNGKey(args.episode_seed),
                                      greedy=args.greedy, init_state=init)
    try:
        frames = frames_for(run.env, states, rewards, start=start)
        save_gif(frames, args.out, fps=args.fps)
    except (ValueError, ImportError) as e:
        return _fail(prog, str(e))
    total = rewards.sum(axis=0)
    names = run.env.team_names
    print(f"written: {args.out} ({len(frames)} frames; episode return {names[0]} "
          f"{float(total[0]):.1f}, {names[1]} {float(total[1]):.1f})")
    return 0


def _checkpoint_iteration(run) -> int:
    """The iteration ``run``'s checkpoint holds (0 when it has none yet); RunDirError for a
    file that is not a readable checkpoint of this run's config."""
    import numpy as np

    from zacl.train import read_checkpoint

    if not os.path.isfile(run.path("checkpoint.npz")):
        return 0
    return int(np.asarray(read_checkpoint(run)[1]["iteration"]))


def _devices_set(args) -> bool:
    """Whether ``--set devices=...`` was given."""
    return any(kv.partition("=")[0].strip() == "devices" for kv in getattr(args, "set", None)
               or [])


def _device_cap() -> int | None:
    """``ZACL_DEVICES``: the most devices ``zacl train`` spreads a run over when ``--set
    devices`` is not given (a number), or None for ``auto`` (unset): every device, on a CPU
    the cores (at most 8)."""
    v = os.environ.get("ZACL_DEVICES", "auto").strip().lower()
    if v in ("", "auto"):
        return None
    try:
        n = int(v)
    except ValueError:
        n = 0
    if n < 1:
        raise ConfigError("ZACL_DEVICES", f"must be a whole number >= 1 or auto, got {v!r}")
    return n


def _expose_requested_devices(args) -> None:
    """Expose the CPU's cores as host devices before JAX starts (it reads XLA_FLAGS once),
    so device options work without setting XLA_FLAGS by hand: ``--set devices=N``; for
    ``zacl train`` without it, as many as :func:`_device_cap` allows (the cores), and on
    ``--resume`` as many as the run was made with. An XLA_FLAGS that already names a device
    count is left alone."""
    from zacl.bench import expose_host_devices

    n = 1
    for kv in getattr(args, "set", None) or []:
        key, _, value = kv.partition("=")
        if key.strip() == "devices":
            try:
                n = int(value)
            except ValueError:
                return  # the config's validation names the bad value
    if args.command == "train" and getattr(args, "resume", None):
        try:
            with open(os.path.join(args.resume, "config.json")) as f:
                n = int(json.load(f)["config"]["devices"])
        except (OSError, ValueError, KeyError, TypeError):
            return  # load_run names what is wrong with the directory
    elif args.command == "train" and not _devices_set(args):
        n = _device_cap() or min(os.cpu_count() or 1, 8)  # host devices: the CPU's cores
    if n > 1:
        expose_host_devices(n)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        _expose_requested_devices(args)
    except ConfigError as e:
        return _fail(f"zacl {args.command}", str(e))
    if args.command == "train":
        return _train(args)
    if args.command == "table1":
        return _table1(args)
    if args.command == "compare":
        return _compare(args)
    if args.command == "ablate":
        return _ablate(args)
    if args.command == "envs":
        return _envs(args)
    if args.command == "plot":
        return _plot(args)
    if args.command == "render":
        return _render(args)
    if args.command == "density":
        return _density(args)
    if args.command == "exploit":
        return _exploit(args)
    if args.command == "bench":
        from zacl.bench import main as bench_main

        return bench_main(args)
    return 2


def console() -> None:
    """The ``zacl`` command. After a signal it leaves through ``os._exit``: the checkpoint
    and logs are written and closed by then, and a compilation still running in its worker
    thread must not meet the interpreter's shutdown."""
    import signal

    from zacl import train

    def leave(signum, frame):  # outside a run (before it, or after it stopped)
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, RuntimeError, ValueError):  # re-entered or closed: exit anyway
                pass
        os._exit(128 + signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, leave)
    train._Signals.exit_at_once = True
    code = main()
    if code in (130, 143):
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, RuntimeError, ValueError):
                pass
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console()
