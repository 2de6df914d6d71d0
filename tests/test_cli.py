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
