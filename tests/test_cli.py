"""The command line: help text, and one-line errors with exit status 2 for bad input."""

from __future__ import annotations

import os

import pytest

from zacl.cli import main


def run_cli(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as e:  # argparse exits
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv, option", [
    (["train", "predator-prey", "--set", "bogus=1"], "bogus"),
    (["train", "no-such-env"], "ENV"),
    (["train", "predator-prey", "--algo", "nope"], "--algo"),
    (["train", "predator-prey", "--steps", "0"], "--steps"),
    (["train", "predator-prey", "--steps", "-5"], "--steps"),
    (["train", "predator-prey", "--steps", "many"], "--steps"),
    (["train", "predator-prey", "--seeds", "0"], "--seeds"),
    (["train", "predator-prey", "--set", "p_exp=1.5"], "p_exp"),
    (["train", "predator-prey", "--set", "p_exp=-0.1"], "p_exp"),
    (["train", "predator-prey", "--set", "capacity=0"], "capacity"),
    (["train", "predator-prey", "--set", "num_envs=0"], "num_envs"),
    (["train", "predator-prey", "--set", "lr=abc"], "lr"),
    (["train", "predator-prey", "--set", "score=magic"], "score"),
    (["train", "predator-prey", "--set", "env.num_prey=0"], "env"),
    (["train", "predator-prey", "--set", "env.no_such_param=3"], "env"),
    (["train", "predator-prey", "--set", "noequals"], "--set"),
    (["train", "predator-prey", "--set", "env.horizon=80.5"], "horizon"),
    (["train", "predator-prey", "--set", "env.hard_boundary=maybe"], "hard_boundary"),
    (["train", "predator-prey", "--set", "lr=nan"], "lr"),
    (["train", "predator-prey", "--set", "score_floor=-1"], "score_floor"),
    (["train", "predator-prey", "--algo", "mappo", "--set", "curriculum=true",
      "--set", "ensemble=1"], "ensemble"),
    (["train", "predator-prey", "--curriculum", "plr"], "--curriculum"),
    (["train", "predator-prey", "--algo", "psro", "--steps", "50000"], "--steps"),
    (["train", "predator-prey", "--algo", "fsp", "--set", "groups=3"], "groups"),
    (["train", "predator-prey", "--set", "pfsp_uniform=2"], "pfsp_uniform"),
    (["train", "predator-prey", "--set", "minibatches=100000"], "minibatches"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(argv, option, capsys, tmp_path):
    out_dir = tmp_path / "run"
    code, out, err = run_cli(argv + ["--out", str(out_dir)], capsys)
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert option in lines[0]
    assert not out_dir.exists()


def test_dir_with_another_run_is_refused_untouched(capsys, tmp_path):
    d = tmp_path / "old"
    d.mkdir()
    (d / "config.json").write_text("precious")
    code, _, err = run_cli(["train", "predator-prey", "--out", str(d)], capsys)
    assert code == 2 and "--out" in err and len(err.strip().splitlines()) == 1
    assert os.listdir(d) == ["config.json"]
    assert (d / "config.json").read_text() == "precious"


def test_resume_of_a_non_run_is_refused(capsys, tmp_path):
    code, _, err = run_cli(["train", "--resume", str(tmp_path)], capsys)
    assert code == 2 and "--resume" in err and len(err.strip().splitlines()) == 1
    assert os.listdir(tmp_path) == []


def test_resume_takes_no_other_config(capsys, tmp_path):
    code, _, err = run_cli(["train", "--resume", str(tmp_path), "--set", "lr=1"], capsys)
    assert code == 2 and "--resume" in err


def test_missing_out_is_refused(capsys):
    code, _, err = run_cli(["train", "predator-prey"], capsys)
    assert code == 2 and "--out" in err


@pytest.mark.parametrize("argv", [["--help"], ["train", "--help"], ["bench", "--help"]])
def test_help_explains_every_option(argv, capsys):
    code, out, _ = run_cli(argv, capsys)
    assert code == 0
    if argv == ["train", "--help"]:
        for opt in ("--algo", "--steps", "--seeds", "--out", "--set", "--resume", "p_exp",
                    "capacity", "delta", "ensemble", "env.NAME", "predator-prey"):
            assert opt in out, opt
    if argv == ["bench", "--help"]:
        assert "--json" in out and "--env" in out
    if argv == ["--help"]:
        assert "train" in out and "bench" in out


def test_bench_unknown_env(capsys):
    code, _, err = run_cli(["bench", "--env", "nope"], capsys)
    assert code == 2 and "--env" in err


def test_env_values_are_typed():
    from zacl.envs import make

    env = make("predator-prey", horizon=1e2, hard_boundary=False, arena_size=2)
    assert env.horizon == 100 and isinstance(env.horizon, int)
    assert env.cfg.hard_boundary is False and env.cfg.arena_size == 2.0


def test_every_config_key_is_explained():
    import dataclasses

    from zacl.config import KEY_HELP, TrainConfig

    settable = {f.name for f in dataclasses.fields(TrainConfig)} - {"env", "env_kwargs", "algo"}
    assert settable == set(KEY_HELP)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A real (tiny) self-play run on the one-step biased RPS game."""
    d = tmp_path_factory.mktemp("cli") / "rps"
    code = main(["train", "biased-rps", "--algo", "selfplay", "--steps", "2000", "--out", str(d),
                 "--no-progress", "--no-eval", "--set", "num_envs=100"])
    assert code == 0
    return d


@pytest.mark.parametrize("extra, option", [
    (["--team", "wolf"], "--team"),
    (["--team", "column", "--policy", "mixture"], "--policy"),
    (["--team", "column", "--episodes", "10"], "--episodes"),
    (["--team", "column", "--steps", "2e4", "--max-steps", "1e4"], "--max-steps"),
])
def test_exploit_bad_input(tiny_run, extra, option, capsys, tmp_path):
    out = tmp_path / "ex"
    code, _, err = run_cli(["exploit", str(tiny_run), "--out", str(out), *extra], capsys)
    assert code == 2 and option in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_commands_refuse_a_directory_that_is_not_a_run(capsys, tmp_path):
    for argv, option in ((["exploit", str(tmp_path), "--team", "prey", "--out",
                           str(tmp_path / "x")], "RUN_DIR"),
                         (["plot", str(tmp_path), "--out", str(tmp_path / "p.png")], "RUN_DIR"),
                         (["render", str(tmp_path), "--out", str(tmp_path / "r.gif")],
                          "RUN_DIR")):
        code, _, err = run_cli(argv, capsys)
        assert code == 2 and option in err and len(err.strip().splitlines()) == 1, err
    assert os.listdir(tmp_path) == []


def test_table1_unknown_method(capsys, tmp_path):
    code, _, err = run_cli(["table1", "--methods", "zacl,alphazero", "--out", str(tmp_path / "t")],
                           capsys)
    assert code == 2 and "alphazero" in err
    assert not (tmp_path / "t").exists()


def test_exploit_and_plot_of_a_real_run(tiny_run, capsys, tmp_path):
    import json

    out = tmp_path / "ex"
    code, stdout, _ = run_cli(["exploit", str(tiny_run), "--team", "column", "--steps",
                               "20000", "--out", str(out), "--no-progress"], capsys)
    assert code == 0, stdout
    res = json.loads((out / "exploit.json").read_text())
    for key in ("br_return_mean", "br_return_std", "still_improving", "curve", "frozen_policy"):
        assert key in res
    assert res["br_team"] == "row" and res["episodes_per_seed"] == 1000
    png = tmp_path / "p.png"
    code, _, _ = run_cli(["plot", str(tiny_run), str(out), "--out", str(png)], capsys)
    assert code == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_exploit_trains_a_still_improving_best_response_on_to_max_steps(tiny_run, capsys,
                                                                         monkeypatch, tmp_path):
    import json

    from zacl.evaluation import exploit

    monkeypatch.setattr(exploit, "still_improving", lambda curve: True)
    out = tmp_path / "ex"
    code, stdout, err = run_cli(["exploit", str(tiny_run), "--team", "column", "--steps",
                                 "2000", "--max-steps", "7000", "--out", str(out),
                                 "--no-progress"], capsys)
    assert code == 0, err
    assert "still improving after 2,000 steps; training on to 4,000" in stdout
    assert "training on to 7,000" in stdout  # the last doubling stops at --max-steps
    res = json.loads((out / "exploit.json").read_text())
    assert res["br_steps"] >= 7000 and res["still_improving"]


# ---- what a new user trips over: real subprocesses where the printed output matters ------

def zacl(*args, timeout=120, **kw):
    """``zacl ARGS`` in a fresh interpreter: (exit status, stdout, stderr)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "zacl.cli", *args], capture_output=True,
                       text=True, timeout=timeout, **kw)
    return r.returncode, r.stdout, r.stderr


def test_table1_cli_checks_the_env_first(capsys, tmp_path):
    code, _, err = run_cli(["table1", "--env", "predator-pray", "--out", str(tmp_path / "t")],
                           capsys)
    assert code == 2 and "--env: unknown 'predator-pray'" in err
    assert not (tmp_path / "t").exists()


def test_table1_refuses_a_short_psro_budget_before_any_training(tmp_path):
    import time

    out = tmp_path / "D"
    t0 = time.perf_counter()
    code, _, err = zacl("table1", "--steps", "6e4", "--seeds", "1", "--out", str(out))
    assert code == 2
    # (predator-prey's PSRO population is 5, the tuning sweep's choice)
    assert err == ("zacl table1: error: --steps: method psro: psro with psro_population = 5 "
                   "needs at least 240,000 env steps (5 training iterations of 8,000 steps plus "
                   "5^2 x 100 payoff episodes), got 60,000\n")
    assert not out.exists()  # not one of the five runs before it was trained or created
    assert time.perf_counter() - t0 < 60


@pytest.mark.parametrize("argv, option, method", [
    (["--set", "num_envs=7"], "--set groups", "fsp"),  # fsp splits 2 x 5 groups
    (["--methods", "zacl,rnad", "--set", "env.num_prey=0"], "--set env.*", "zacl"),
    (["--methods", "selfplay,psro3x", "--steps", "2e4"], "--steps", "psro3x"),
])
def test_table1_checks_every_method_first_and_writes_nothing(argv, option, method, capsys,
                                                             tmp_path):
    out = tmp_path / "D"
    out.mkdir()  # an existing (empty) output directory stays as it was
    code, stdout, err = run_cli(["table1", *argv, "--seeds", "1", "--out", str(out),
                                 "--no-progress"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"zacl table1: error: {option}: method {method}: "), err
    assert "training" not in stdout
    assert os.listdir(out) == []


def test_table1_checks_the_team_and_the_best_responses_first(monkeypatch, tmp_path):
    from zacl.config import ConfigError
    from zacl.evaluation import exploit
    from zacl.experiments.table1 import table1

    out = tmp_path / "D"
    with pytest.raises(ConfigError, match="--team: method zacl: .*not 'wolf'"):
        table1(str(out), steps=20_000, seeds=1, team="wolf", progress=False, log=lambda _: None)
    assert not out.exists()
    calls = []

    def refuse(src_cfg, cap, overrides=None):
        calls.append((src_cfg.algo, cap))
        if src_cfg.algo == "psro":
            raise ConfigError("--set groups", "refused")
        return real(src_cfg, cap, overrides)

    real = exploit.br_config
    monkeypatch.setattr(exploit, "br_config", refuse)
    with pytest.raises(ConfigError, match="--set groups: method psro: refused"):
        table1(str(out), steps=400_000, seeds=1, progress=False, log=lambda _: None)
    assert not out.exists()
    # every method's best response was configured, PSRO's against its whole population
    # (FSP and PFSP both as their pool's mixture, 20 snapshots, and as their latest policy)
    assert calls == [("zacl", 1), ("selfplay", 1), ("fsp", 20), ("fsp", 1), ("pfsp", 1),
                     ("pfsp", 20), ("rnad", 1), ("psro", 6)]  # population 5 + the initial policy


def test_out_hints_lead_somewhere(tiny_run, capsys, tmp_path):
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    afile = tmp_path / "afile"
    afile.write_text("mine")
    code, _, err = zacl("train", "predator-prey", "--out", str(junk))
    assert code == 2 and err == (f"zacl train: error: --out: {junk} is not empty and holds no "
                                 "zacl run; pick a new or empty directory\n")
    code, _, err = zacl("train", "predator-prey", "--out", str(afile))
    assert code == 2 and err == (f"zacl train: error: --out: {afile} exists and is not a "
                                 "directory; pick another directory\n")
    # a directory holding a run: the hint is --resume, and following it works
    code, _, err = run_cli(["train", "predator-prey", "--out", str(tiny_run)], capsys)
    assert code == 2 and err == (f"zacl train: error: --out: {tiny_run} already holds a zacl "
                                 f"run (use --resume {tiny_run} to continue it, or pick "
                                 "another directory)\n")
    code, out, err = run_cli(["train", "--resume", str(tiny_run), "--no-progress"], capsys)
    assert code == 0 and "nothing to do" in out, err
    # zacl exploit has no --resume: never suggested
    for target, says in ((junk, "is not empty and holds no zacl run"),
                         (tiny_run, "already holds a zacl run (pick another directory)")):
        code, _, err = run_cli(["exploit", str(tiny_run), "--team", "column", "--out",
                                str(target)], capsys)
        assert code == 2 and says in err and "--resume" not in err, err
    assert (junk / "notes.txt").read_text() == "mine" and os.listdir(junk) == ["notes.txt"]


@pytest.mark.parametrize("item, says", [
    ("lr=abc", "--set lr: expected a number, got 'abc'"),
    ("hidden=abc", "--set hidden: expected comma-separated integers such as 64,64, got 'abc'"),
    ("num_envs=abc", "--set num_envs: expected an integer, got 'abc'"),
    ("num_envs=2.5", "--set num_envs: expected an integer, got '2.5'"),
])
def test_set_values_of_the_wrong_kind_are_the_projects_one_line(item, says, tmp_path):
    code, _, err = zacl("train", "predator-prey", "--set", item, "--out", str(tmp_path / "r"))
    assert code == 2 and err == f"zacl train: error: {says}\n"
    assert not (tmp_path / "r").exists()


def test_set_integers_may_be_written_in_e_notation():
    from zacl.config import TrainConfig, apply_overrides

    cfg = apply_overrides(TrainConfig(), ["capacity=1e4", "num_envs=200", "hidden=32,32"])
    assert (cfg.capacity, cfg.num_envs, cfg.hidden) == (10_000, 200, (32, 32))
    assert isinstance(cfg.capacity, int)


def test_train_help_points_to_envs_and_prints_defaults_as_typed():
    code, out, _ = zacl("train", "--help")
    assert code == 0
    assert "zacl envs" in out
    for typed in ("curriculum=auto", "adv_norm=true", "hidden=64,64"):
        assert typed in out, typed
    for literal in ("=None", "=True", "=False", "=(64"):
        assert literal not in out, literal
    # the examples are one block; none of them sits among the algos
    examples, algos = out.index("examples:"), out.index("algos (")
    assert examples < out.index("zacl train --resume runs/zacl") < algos
    block = out[algos:out.index("--set keys")]
    assert "zacl train" not in block


def test_envs_lists_every_env_and_every_parameter():
    import dataclasses

    from zacl.cli import as_typed
    from zacl.envs import make, registered

    code, out, _ = zacl("envs")
    assert code == 0
    listed = [ln.split()[0] for ln in out.splitlines()[1:] if ln.startswith("  ") and
              not ln.startswith("   ")]
    assert listed == registered()
    assert all(len(ln) <= 100 for ln in out.splitlines())
    code, out, _ = zacl("envs", "predator-prey-sacl")
    assert code == 0
    cfg = make("predator-prey-sacl").cfg
    lines = out.splitlines()
    for f in dataclasses.fields(cfg):
        row = [ln for ln in lines if ln.startswith(f"  {f.name}=")]
        assert len(row) == 1, f.name
        value = getattr(cfg, f.name)
        assert row[0].split()[:2] == [f"{f.name}={as_typed(value)}", type(value).__name__]
    assert any(ln.startswith("  arena_size=4.0 ") for ln in lines)  # the env's own default
    assert any(ln.startswith("  hard_boundary=true ") for ln in lines)
    assert "spawn_tries=8           int    candidates per agent" in out  # source comments
    code, out, _ = zacl("envs", "grid-pursuit")  # no cfg dataclass: constructor keywords
    assert code == 0 and "  height=3" in out and "  catch_reward=1.0" in out
    code, out, err = zacl("envs", "nope")
    assert code == 2 and out == "" and err.startswith("zacl envs: error: NAME: unknown env "
                                                      "'nope' (registered: ")


def test_render_help_explains_every_argument(capsys):
    from zacl.cli import build_parser

    p = build_parser()
    sub = next(a for a in p._actions if a.dest == "command").choices["render"]
    for action in sub._actions:
        assert action.help, action.dest
    code, out, _ = run_cli(["render", "--help"], capsys)
    assert code == 0 and "GIF file to write" in out and "frames (env steps) per second" in out


def test_training_says_it_compiles_and_labels_training_returns(tmp_path):
    out = tmp_path / "r"
    code, stdout, err = zacl("train", "biased-rps", "--algo", "selfplay", "--steps", "3000",
                             "--set", "num_envs=100", "--out", str(out), "--no-eval",
                             timeout=300)
    assert code == 0, err
    first = stdout.splitlines()[0]
    assert first == ("compiling the training step (selfplay on biased-rps; first call, this can "
                     "take a minute)")
    assert "train_ret row=" in err and "column=" in err  # the bar, on stderr


def test_one_redraw_per_log_point(monkeypatch, tmp_path):
    import io

    import tqdm as tqdm_module

    from zacl.config import TrainConfig, apply_overrides
    from zacl.train import Run, train

    buf = io.StringIO()

    class Every(tqdm_module.tqdm):  # draws on every update, into buf
        def __init__(self, *a, **kw):
            super().__init__(*a, **{**kw, "file": buf, "mininterval": 0, "miniters": 1})

    monkeypatch.setattr(tqdm_module, "tqdm", Every)
    cfg = apply_overrides(TrainConfig.for_env("biased-rps", "selfplay"), ["num_envs=100"])
    run = Run(cfg, 1, 5000, str(tmp_path / "r"))
    train(run, progress=True, evaluate=False, log=lambda _: None)
    log_points = len((tmp_path / "r" / "metrics.jsonl").read_text().splitlines())
    frames = [f for f in buf.getvalue().split("\r") if f.strip()]
    assert log_points == 5
    assert len(frames) <= log_points + 2, frames  # the start, one per log point, the close
    assert all("train_ret" in f for f in frames[1:]), frames


@pytest.mark.parametrize("columns, width", [(0, 80), (1, 80), (100, 99)])
def test_bar_keeps_a_width_in_a_terminal_of_zero_columns(columns, width, monkeypatch):
    import fcntl
    import pty
    import struct
    import sys
    import termios

    from zacl.train import _progress

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    with os.fdopen(slave, "w") as tty:
        monkeypatch.setattr(sys, "stderr", tty)
        bar = _progress(1000, 0, True)
        bar.update(500)
        bar.refresh()
        bar.close()
        tty.flush()
    chunks = []  # one read may return part of the output: read until the pty is drained
    while True:
        try:
            b = os.read(master, 65536)
        except OSError:  # EIO: the slave side is closed and everything was read
            break
        if not b:
            break
        chunks.append(b)
    os.close(master)
    text = b"".join(chunks).decode()
    last = [f for f in text.replace("\n", "\r").split("\r") if f.strip()][-1]
    assert "50%" in last and "500/1.00k" in last, text
    assert len(last.rstrip()) == width, last


def test_no_help_text_shows_a_doubled_percent_sign(capsys):
    """argparse %-formats help strings but not descriptions or epilogs: a "%%" written into
    one of those reaches the reader as it stands."""
    from zacl.cli import build_parser

    names = list(next(a for a in build_parser()._actions if a.dest == "command").choices)
    assert "table1" in names and "compare" in names
    for argv in [["--help"]] + [[n, "--help"] for n in names]:
        code, out, _ = run_cli(argv, capsys)
        assert code == 0 and "%%" not in out, argv
