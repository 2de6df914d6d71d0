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
