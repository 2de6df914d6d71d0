"""`zacl compare`: method specs, budget points, bootstrap intervals, and a tiny real run."""

from __future__ import annotations

import json
import os
import re
import shutil

import jax
import numpy as np
import pytest

from zacl.config import ConfigError
from zacl.experiments import compare as cmp
from zacl.experiments.stats import bootstrap_ci, bootstrap_diff_ci, verdict


def test_parse_method():
    assert cmp.parse_method("zacl") == ("zacl", "zacl", [])
    assert cmp.parse_method("own=zacl,ensemble_targets=own,p_exp=0.5") == (
        "own", "zacl", ["ensemble_targets=own", "p_exp=0.5"])
    with pytest.raises(ConfigError, match="unknown algo"):
        cmp.parse_method("x=nosuch")
    assert cmp.parse_method("p=psro,psro_population=2") == ("p", "psro",
                                                            ["psro_population=2"])
    with pytest.raises(ConfigError, match="bad method name"):
        cmp.parse_method("a b=zacl")


def test_budget_points_are_whole_iterations():
    assert cmp.budget_points(5_000_000, 3, 8000) == [1_664_000, 3_336_000, 5_000_000]
    assert cmp.budget_points(8000, 1, 8000) == [8000]
    with pytest.raises(ConfigError, match="too few"):
        cmp.budget_points(16000, 3, 8000)


def test_bootstrap_intervals():
    lo, hi = bootstrap_ci([5.0, 5.0, 5.0])
    assert lo == hi == 5.0
    rng = np.random.default_rng(1)
    covered = 0
    for _ in range(200):  # a 95% interval of the mean of 10 normals covers 0 most times
        lo, hi = bootstrap_ci(rng.normal(size=10), n=2000, seed=int(rng.integers(1 << 30)))
        covered += lo <= 0.0 <= hi
    assert 0.8 < covered / 200 < 0.99
    lo, hi = bootstrap_diff_ci([10.0, 11.0, 12.0], [1.0, 2.0, 3.0])
    assert 7.0 <= lo <= 9.0 <= hi <= 11.0
    assert verdict([10.0, 11.0, 12.0], [1.0, 2.0, 3.0], ("a", "b")) == "b better"
    assert verdict([1.0, 2.0, 3.0], [10.0, 11.0, 12.0], ("a", "b")) == "a better"
    assert verdict([1.0, 5.0, 3.0], [2.0, 4.0, 3.5], ("a", "b")) == "tied"
    # the means' intervals overlap ([1, 6] and [5.5, 8]) though the difference's does not
    # hold 0: tied (the project's rule), where the difference's interval alone would not be
    assert bootstrap_diff_ci([1.0, 2.0, 6.0], [5.5, 7.0, 8.0])[1] < 0
    assert verdict([1.0, 2.0, 6.0], [5.5, 7.0, 8.0], ("a", "b")) == "tied"
    assert verdict([8.0, 7.0, 5.5], [1.0, 2.0, 6.0], ("a", "b"), lower_is_better=False) \
        == "tied"


def test_welch_p_is_the_textbook_value():
    from zacl.experiments.stats import p_text, welch_p

    # t = -3 / sqrt(1/3 + 1/3) = -3.674 on 4 degrees of freedom: two-sided p = 0.0213
    assert welch_p([1.0, 2.0, 3.0], [4.0, 5.0, 6.0]) == pytest.approx(0.02131, abs=2e-5)
    assert welch_p([1.0], [2.0, 3.0]) is None and welch_p([1.0, 1.0], [2.0, 2.0]) is None
    assert p_text(0.02131) == "0.021" and p_text(1e-5) == "<0.001" and p_text(None) == "-"


TINY = ["num_envs=16", "epochs=1", "hidden=16", "iters_per_call=2", "env.horizon=10"]


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_compare_end_to_end_and_resume(tmp_path):
    out = str(tmp_path / "cmp")
    kw = dict(env="predator-prey", methods=["mappo", "ent=mappo,entropy_coef=0.05"],
              steps=320, seeds=2, points=1, br_mult=1.0, br_seeds=1, overrides=TINY,
              br_overrides=["epochs=1", "num_envs=16"], br_max_mult=1.0, progress=False,
              log=lambda *a: None)
    res = cmp.compare(out, **kw)
    assert [r["method"] for r in res["rows"]] == ["mappo", "ent"]
    for r in res["rows"]:
        assert r["steps"] == 320 and r["br_steps"] == 320 and len(r["max_br"]) == 2
        assert r["max_ci"][0] <= r["max_mean"] <= r["max_ci"][1]
    assert res["pairs"][0]["verdict"] in ("tied", "mappo better", "ent better")
    for f in ("compare.md", "compare.json", "compare.png", "compare-spec.json"):
        assert os.path.isfile(os.path.join(out, f))
    # the snapshot is a loadable run directory at its budget
    rec = json.load(open(os.path.join(out, "mappo", "at-320", "config.json")))
    assert rec["total_steps"] == 320
    # the same command again trains nothing and reports the same figures
    mtime = os.path.getmtime(os.path.join(out, "mappo", "at-320", "br-0", "exploit.json"))
    again = cmp.compare(out, **kw)
    assert again["rows"] == res["rows"]
    assert os.path.getmtime(os.path.join(out, "mappo", "at-320", "br-0",
                                         "exploit.json")) == mtime
    # a best response killed before its first checkpoint (only config.json) starts again
    br = os.path.join(out, "ent", "at-320", "br-0")
    os.remove(os.path.join(br, "exploit.json"))
    os.remove(os.path.join(br, "checkpoint.npz"))
    again = cmp.compare(out, **kw)
    assert os.path.isfile(os.path.join(br, "exploit.json"))
    assert [r["method"] for r in again["rows"]] == ["mappo", "ent"]
    # other options on the same directory: one clear refusal, before any training
    with pytest.raises(ConfigError, match="seeds"):
        cmp.compare(out, **{**kw, "seeds": 3})


def test_compare_checks_everything_before_training(tmp_path):
    out = tmp_path / "c"
    bad = [(dict(team="nosuch"), "--team"), (dict(seeds=1), "--seeds"),
           (dict(methods=["zacl", "zacl"]), "repeat"), (dict(points=9, steps=16000), "too few"),
           (dict(overrides=["p_exp=2"]), "p_exp"),
           # PSRO plans its generations over its whole budget: one point only
           (dict(methods=["zacl", "psro"], points=2), "use --points 1")]
    for kw, match in bad:
        args = dict(env="predator-prey", methods=["zacl", "mappo"], steps=16000, seeds=2,
                    points=1, progress=False, log=lambda *a: None)
        args.update(kw)
        with pytest.raises(ConfigError, match=match):
            cmp.compare(str(out), **args)
        assert not out.exists()


def _record(per_seed, still=False, steps=640):
    return {"per_seed": per_seed, "br_steps": steps, "still_improving": still,
            "frozen_policy": "latest policy"}


def test_strongest_takes_the_best_response_per_training_seed():
    from zacl.experiments.responses import difference, strongest

    s = strongest([_record([1.0, 9.0, 5.0]), _record([4.0, 2.0, 5.0], still=True)])
    assert s["max_br"] == [4.0, 9.0, 5.0] and s["mean_br"] == [2.5, 5.5, 5.0]
    assert s["max_mean"] == pytest.approx(6.0) and s["mean_mean"] == pytest.approx(13 / 3)
    assert s["max_ci"][0] <= 6.0 <= s["max_ci"][1]
    assert s["still_improving"] == 1 and s["br_seeds_done"] == 2 and s["br_steps"] == 640
    assert s["br_spread"] == pytest.approx((3 + 7 + 0) / 3)
    d = difference([1.0, 2.0, 3.0], [10.0, 11.0, 12.0], ("a", "b"))
    assert d["diff"] == pytest.approx(-9.0) and d["verdict"] == "a better"
    assert d["diff_ci"][1] < 0
    assert difference([1.0], [2.0, 3.0], ("a", "b")) is None  # one seed: no interval


def test_best_response_reads_a_finished_one_without_training(tmp_path):
    from zacl.experiments.responses import best_response, br_seed

    d = tmp_path / "br"
    d.mkdir()
    (d / "exploit.json").write_text(json.dumps(_record([3.0, 4.0])))
    logged = []
    # the frozen run does not even exist: nothing is loaded or trained
    res = best_response(str(tmp_path / "nosuch"), "prey", 640, str(d), br_seed(0, 1),
                        log=logged.append, what="training")
    assert res["per_seed"] == [3.0, 4.0] and not logged
    assert br_seed(7, 2) == 7 + 100_000 + 2 * 1000


def test_settled_best_responses():
    from zacl.experiments.responses import settled

    assert settled(_record([1.0], still=False, steps=640), 640, 2560)
    assert not settled(_record([1.0], still=True, steps=640), 640, 2560)  # trains on
    assert settled(_record([1.0], still=True, steps=2560), 640, 2560)  # at its cap
    assert not settled(_record([1.0], still=False, steps=320), 640, 2560)  # too short
    assert settled(_record([1.0], still=True, steps=640), 640)  # no cap: never trains on


def _tiny_frozen_run(path, extra=()):
    from zacl.config import TrainConfig, apply_overrides
    from zacl.train import Run, train

    cfg = apply_overrides(TrainConfig.for_env("predator-prey", "mappo"), [*TINY, *extra])
    train(Run(cfg, 2, 320, str(path)), progress=False, evaluate=False, log=lambda *a: None)
    return str(path)


def test_a_still_improving_best_response_trains_on_exactly_and_stale_settings_are_redone(
        tmp_path, monkeypatch):
    """A response flagged still improving trains on from its checkpoint, its budget doubled,
    up to max_steps, and equals one trained to that budget in one go; one trained with other
    settings than exploit would use now is moved aside and trained again."""
    from zacl.evaluation import exploit
    from zacl.experiments.responses import best_response
    from zacl.train import load_run, load_state

    frozen = _tiny_frozen_run(tmp_path / "run")
    over = ["epochs=1", "num_envs=16"]
    monkeypatch.setattr(exploit, "still_improving", lambda curve: True)
    logged = []
    a = best_response(frozen, "prey", 320, str(tmp_path / "a"), 7, overrides=over,
                      progress=False, log=logged.append, max_steps=1280)
    assert a["br_steps"] == 1280 and a["still_improving"]  # stopped at its cap
    assert sum("still improving after" in m for m in logged) == 2  # 320 -> 640 -> 1280
    assert a["config"]["minibatches"] == exploit.br_defaults("predator-prey").get(
        "minibatches", 2)
    b = best_response(frozen, "prey", 1280, str(tmp_path / "b"), 7, overrides=over,
                      progress=False, log=lambda *a: None)
    assert a["final_per_seed"] == b["per_seed"]  # training on is exact
    # each budget's record is kept, and per training seed the best evaluation counts
    early = [json.loads((tmp_path / "a" / f"exploit-{n}.json").read_text()) for n in (320, 640)]
    assert [e["br_steps"] for e in early] == [320, 640]
    assert a["per_seed"] == np.max([e["per_seed"] for e in early] + [b["per_seed"]],
                                   axis=0).tolist()
    pa, pb = (load_state(load_run(str(tmp_path / d)))[0].actor_params for d in "ab")
    assert all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(pa), jax.tree.leaves(pb),
                                                     strict=True))
    # read again: settled at its cap, nothing trained
    logged = []
    again = best_response(frozen, "prey", 320, str(tmp_path / "a"), 7, overrides=over,
                          progress=False, log=logged.append, max_steps=1280)
    assert again == a and not logged
    # a record kept without its checkpoint (a comparison restored from results/) and still
    # improving: trained again from the start to the next budget, its record kept
    (tmp_path / "e").mkdir()
    shutil.copy(tmp_path / "a" / "exploit-320.json", tmp_path / "e" / "exploit.json")
    (tmp_path / "e" / "exploit-160.json").write_text(json.dumps(dict(early[0], br_steps=160)))
    e = best_response(frozen, "prey", 320, str(tmp_path / "e"), 7, overrides=over,
                      progress=False, log=lambda *a: None, max_steps=640)
    assert e["br_steps"] == 640 and e["final_per_seed"] == early[1]["per_seed"]
    assert json.loads((tmp_path / "e" / "exploit-320.json").read_text()) == early[0]
    assert (tmp_path / "e" / "exploit-160.json").is_file()
    # it stopped improving: it is not trained on
    monkeypatch.setattr(exploit, "still_improving", lambda curve: False)
    c = best_response(frozen, "prey", 320, str(tmp_path / "c"), 7, overrides=over,
                      progress=False, log=lambda *a: None, max_steps=1280)
    assert c["br_steps"] == 320
    # other settings now (here a changed override; one the compiled program does not hold,
    # so the test compiles nothing more): moved aside, trained again
    logged = []
    d = best_response(frozen, "prey", 320, str(tmp_path / "c"), 7,
                      overrides=[*over, "checkpoint_every=7"], progress=False,
                      log=logged.append)
    assert d["config"]["checkpoint_every"] == 7 and c["config"]["checkpoint_every"] != 7
    assert any("other settings: checkpoint_every=" in m for m in logged), logged
    old = json.loads((tmp_path / "superseded-c" / "exploit.json").read_text())
    assert old == {k: v for k, v in c.items() if k not in ("final_per_seed", "per_seed_steps")}


def test_a_response_that_got_worse_by_training_on_keeps_its_earlier_better_figure(tmp_path):
    """FSP's br-mixture-1 at the paper's budget fell from 369.3 to 247.6 against training
    seed 0 between 30M and 60M steps: its 30M evaluation, a valid lower bound, counts."""
    from zacl.experiments.responses import load_record, strongest, with_earlier

    d = tmp_path / "br-mixture-1"
    d.mkdir()
    final = dict(_record([247.6, 443.5, 229.1], still=True, steps=60), frozen_sha256="f")
    (d / "exploit.json").write_text(json.dumps(final))
    (d / "exploit-30.json").write_text(json.dumps(
        dict(_record([369.3, 425.3, 370.3], still=True, steps=30), frozen_sha256="f")))
    # against other frozen policies, or at the final budget again: does not count
    (d / "exploit-15.json").write_text(json.dumps(
        dict(_record([999.0, 999.0, 999.0], still=True, steps=15), frozen_sha256="other")))
    (d / "exploit-60.json").write_text(json.dumps(
        dict(_record([999.0, 999.0, 999.0], still=True, steps=60), frozen_sha256="f")))
    rec = load_record(str(d))
    assert rec["per_seed"] == [369.3, 443.5, 370.3]
    assert rec["per_seed_steps"] == [30, 60, 30] and rec["final_per_seed"] == final["per_seed"]
    assert rec["br_steps"] == 60 and rec["still_improving"]  # the last budget's, as before
    assert with_earlier(rec, str(d)) == rec  # idempotent
    other = dict(_record([300.0, 400.0, 380.0], still=False, steps=60), per_seed_steps=[60] * 3)
    s = strongest([rec, other])
    assert s["max_br"] == [369.3, 443.5, 380.0]
    assert s["from_earlier"] == 1  # seed 0's; seed 2's earlier 370.3 is beaten by 380.0
    # made with other settings: does not count either
    (d / "exploit-20.json").write_text(json.dumps(dict(
        _record([999.0, 999.0, 999.0], still=True, steps=20), frozen_sha256="f",
        config={"lr": 1.0})))
    assert load_record(str(d)) == rec
    # with only the final record, nothing changes
    (d / "exploit-30.json").unlink()
    assert load_record(str(d))["per_seed"] == final["per_seed"]


def test_a_best_response_made_with_other_settings_is_moved_aside_not_lost(tmp_path):
    import dataclasses

    from zacl.evaluation.exploit import planned_br_config
    from zacl.experiments.responses import supersede_stale

    frozen = _tiny_frozen_run(tmp_path / "run")
    over = ["seed=7", "epochs=1"]
    want = planned_br_config(frozen, "prey", "auto", over)
    snap = tmp_path / "snap"
    cases = {"br-0": {"per_seed": [1.0]},  # made before records kept their settings
             "br-1": {"per_seed": [2.0], "config": dataclasses.asdict(want)},  # current
             "br-2": {"per_seed": [3.0], "config": dataclasses.asdict(
                 dataclasses.replace(want, lr=want.lr / 2))}}  # other settings
    for name, rec in cases.items():
        (snap / name).mkdir(parents=True)
        (snap / name / "exploit.json").write_text(json.dumps(rec))
    (snap / "br-3").mkdir()  # nothing trained there yet
    logged = []
    moved = {n: supersede_stale(frozen, "prey", str(snap / n), "auto", over, logged.append)
             for n in ("br-0", "br-1", "br-2", "br-3")}
    assert moved == {"br-0": True, "br-1": False, "br-2": True, "br-3": False}
    assert "no record of its settings" in logged[0] and "other settings: lr=" in logged[1]
    assert sorted(os.listdir(snap)) == ["br-1", "br-3", "superseded-br-0", "superseded-br-2"]
    kept = json.loads((snap / "superseded-br-2" / "exploit.json").read_text())
    assert kept == json.loads(json.dumps(cases["br-2"]))  # nothing is lost


def test_a_best_response_made_before_a_default_changed_is_kept_and_trained_on_as_made(
        tmp_path, monkeypatch):
    """A key in CHANGED_DEFAULTS (here, as if shuffle's default went from sort to feistel): a
    response made with the old default still counts under the new one, and trains on from
    its checkpoint with the setting it was made with; any other difference (or the other
    direction) still counts as other settings."""
    import dataclasses

    from zacl import config
    from zacl.config import TrainConfig
    from zacl.evaluation import exploit
    from zacl.evaluation.exploit import planned_br_config
    from zacl.experiments.responses import best_response, supersede_stale

    frozen = _tiny_frozen_run(tmp_path / "run", ["shuffle=sort"])  # made with the old one
    over = ["epochs=1", "num_envs=16"]
    monkeypatch.setattr(exploit, "still_improving", lambda curve: True)
    quiet = lambda *a: None  # noqa: E731
    made = best_response(frozen, "prey", 320, str(tmp_path / "a"), 7,
                         overrides=[*over, "shuffle=sort"], progress=False, log=quiet)
    new = planned_br_config(frozen, "prey", "auto", ["seed=7", *over, "shuffle=feistel"])
    old = TrainConfig.from_dict(made["config"])
    assert old.shuffle == "sort" and dataclasses.replace(old, shuffle="feistel") == new
    monkeypatch.setattr(config, "CHANGED_DEFAULTS", {})
    assert not config.same_settings(old, new)  # no changed default: other settings
    monkeypatch.setattr(config, "CHANGED_DEFAULTS", {"shuffle": ("sort", "feistel")})
    assert config.same_settings(old, new) and not config.same_settings(new, old)
    assert not config.same_settings(dataclasses.replace(old, lr=1.0), new)
    logged = []
    assert not supersede_stale(frozen, "prey", str(tmp_path / "a"), "auto",
                               ["seed=7", *over, "shuffle=feistel"], logged.append)
    on = best_response(frozen, "prey", 320, str(tmp_path / "a"), 7,
                       overrides=[*over, "shuffle=feistel"], progress=False,
                       log=logged.append, max_steps=640)
    assert on["br_steps"] == 640 and on["config"]["shuffle"] == "sort"  # as it was made
    assert not any("other settings" in m for m in logged), logged
    assert not (tmp_path / "superseded-a").exists()  # nothing moved aside
    # a training run of a comparison, the same way (compare._train_to resumes it as made)
    from zacl.train import load_run

    src = load_run(frozen).cfg
    planned = dataclasses.replace(src, shuffle="feistel")
    assert cmp._train_to(planned, 2, 640, frozen, False, quiet)["env_steps"] == 640
    assert load_run(frozen).cfg.shuffle == "sort"
    monkeypatch.setattr(config, "CHANGED_DEFAULTS", {})
    with pytest.raises(ConfigError, match="another config"):
        cmp._train_to(planned, 2, 960, frozen, False, quiet)


def test_a_job_whose_directory_another_process_holds_waits_until_the_others_are_done(tmp_path):
    """compare.in_turn: two comparisons sharing a method directory (the ablation families'
    default variant) never train it twice at once and never fail on its lock."""
    import threading

    from zacl.rundir import RunLock
    from zacl.train import RunDirError

    a, b, c = (str(tmp_path / n) for n in "abc")
    held = RunLock(a)
    held.__enter__()  # "another process" trains in a
    threading.Timer(0.3, held.__exit__, (None, None, None)).start()
    done, logged, raced = [], [], []

    def racy():  # its holder started between the check and the run, once
        if not raced:
            raced.append(1)
            raise RunDirError(f"{c} is in use by another zacl run (PID 1); wait for it")
        done.append("c")

    cmp.in_turn([(a, lambda: done.append("a")), (b, lambda: done.append("b")), (c, racy)],
                log=logged.append, poll_s=0.05)
    assert done == ["b", "a", "c"]
    assert any("in use by another process; waiting" in m for m in logged)
    assert logged[0] == f"put off, in use by another process: {a}, {c}"
    with pytest.raises(RunDirError, match="other trouble"):  # other errors are not swallowed
        cmp.in_turn([(b, lambda: (_ for _ in ()).throw(RunDirError("other trouble")))])


def test_the_frozen_policy_is_what_the_method_outputs():
    from zacl.evaluation.exploit import output_policy

    assert output_policy("psro") == output_policy("fsp") == "mixture"
    for scheme in ("selfplay", "pfsp", "rnad"):
        assert output_policy(scheme) == "latest"


@pytest.mark.slow  # trains PSRO and FSP and 2 best responses; run with -m slow
def test_compare_freezes_the_mixture_of_fsp_and_psro(tmp_path):
    out = str(tmp_path / "cmp")
    res = cmp.compare(out, env="predator-prey",
                      methods=["fsp", "psro=psro,psro_population=2,psro_eval_episodes=4"],
                      steps=640, seeds=2, points=1, br_mult=1.0, br_seeds=1,
                      overrides=TINY + ["groups=2", "snapshot_every=1"],
                      br_overrides=["epochs=1", "num_envs=16"], br_max_mult=1.0, progress=False,
                      log=lambda *a: None)
    frozen = {r["method"]: r["frozen_policy"] for r in res["rows"]}
    assert "mixture" in frozen["fsp"] and "fsp pool" in frozen["fsp"], frozen
    assert "Nash" in frozen["psro"], frozen
    assert "Nash" in open(os.path.join(out, "compare.md")).read()


# ---- zacl table1: budgets, the best-response protocol, both FSP policies -----------------

def _fake_run_dir(path, total_steps):
    os.makedirs(path)
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump({"total_steps": total_steps}, f)


@pytest.mark.parametrize("algo, made_for, asked, refused", [
    ("psro", 96_000, 192_000, True),  # PSRO plans its generations over its budget
    ("psro", 192_000, 96_000, True),
    ("zacl", 192_000, 96_000, True),  # a run cannot be shortened
])
def test_table1_never_reuses_a_run_made_for_another_budget(algo, made_for, asked, refused,
                                                           tmp_path):
    from zacl.config import TrainConfig
    from zacl.experiments.table1 import _plan_training

    d = str(tmp_path / algo)
    _fake_run_dir(d, made_for)
    with pytest.raises(ConfigError, match=f"trained for {made_for:,} env steps per seed, not "
                                          f"{asked:,}"):
        _plan_training(TrainConfig.for_env("predator-prey", algo), 1, asked, d)


def _config_only_run_dir(path, env, algo, seeds, steps, sets=()):
    """A run directory holding only the config.json that ``zacl train`` writes first."""
    from zacl.config import TrainConfig, apply_overrides
    from zacl.train import Run

    run = Run(apply_overrides(TrainConfig.for_env(env, algo), list(sets)), seeds, steps, path)
    os.makedirs(path)
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump(run.config_record(), f)


@pytest.mark.parametrize("made, asked, why", [
    (("predator-prey-sacl", 1, ()), ("predator-prey", 1, ()),
     "env predator-prey-sacl, not predator-prey"),
    (("predator-prey", 2, ()), ("predator-prey", 1, ()), "2 seed(s), not 1"),
    (("predator-prey", 1, ("p_exp=0.5",)), ("predator-prey", 1, ()), "other settings"),
])
def test_table1_never_reuses_a_run_made_with_another_env_seeds_or_settings(made, asked, why,
                                                                           tmp_path):
    from zacl.config import TrainConfig, apply_overrides
    from zacl.experiments.table1 import _plan_training

    d = str(tmp_path / "zacl")
    _config_only_run_dir(d, made[0], "zacl", made[1], 96_000, made[2])
    cfg = apply_overrides(TrainConfig.for_env(asked[0], "zacl"), list(asked[2]))
    with pytest.raises(ConfigError, match=re.escape(f"trained with {why}")):
        _plan_training(cfg, asked[1], 96_000, d)
    # the same options find it (a config without a checkpoint: resumed, i.e. trained anew)
    same = apply_overrides(TrainConfig.for_env(made[0], "zacl"), list(made[2]))
    state, _, run = _plan_training(same, made[1], 96_000, d)
    assert state == "resume" and run.cfg.env == made[0]


def test_table1_on_another_env_shows_no_paper_numbers(tmp_path, monkeypatch):
    from zacl.experiments.table1 import METHODS, _preflight, _write
    from zacl.viz import plots

    monkeypatch.setattr(plots, "plot_runs", lambda *a, **k: None)  # no runs trained here

    plans = {env: _preflight(str(tmp_path / env), METHODS[:2], env, "prey", 20_000, 1, 2.0,
                             1, None) for env in ("predator-prey", "predator-prey-sacl")}
    assert plans["predator-prey"][0]["paper"] == 96.1  # ZACL's in the paper's Table 1
    assert all(p["paper"] is None and p["paper_std"] is None
               for p in plans["predator-prey-sacl"])
    assert not (tmp_path / "predator-prey-sacl").exists()  # checked, nothing written
    row = {"key": "zacl", "method": "ZACL", "primary": True, "frozen_policy": "latest",
           "mean": 100.0, "ci": [90.0, 110.0], "samples": 20_000, "br_samples": 40_000,
           "still_improving": 0, "br_seeds": 1, "paper": None, "paper_std": None,
           "per_seed": [100.0]}
    for env, says in (("predator-prey-sacl", "The paper has no numbers for predator-prey-sacl."),
                      ("predator-prey", "Paper: 15M samples")):
        out = tmp_path / f"md-{env}"
        out.mkdir()
        _write(str(out), {"env": env, "team": "prey", "steps": 20_000, "br_mult": 2.0,
                          "br_seeds": 1, "seeds": 1, "rows": [row]})
        assert says in (out / "table1.md").read_text()


def test_table1_refuses_bad_best_response_options_before_training(tmp_path):
    from zacl.experiments.table1 import table1

    with pytest.raises(ConfigError, match="--br-seeds"):
        table1(str(tmp_path / "t"), steps=20_000, seeds=1, br_seeds=0, progress=False,
               log=lambda _: None)
    assert not (tmp_path / "t").exists()


@pytest.mark.slow  # trains 2 methods and 6 best responses; run with -m slow
def test_table1_end_to_end_strongest_of_several_best_responses(tmp_path):
    from zacl.experiments.table1 import table1

    out = str(tmp_path / "t1")
    kw = dict(steps=320, seeds=2, br_mult=1.0, br_max_mult=1.0, br_seeds=2,
              methods=["selfplay", "fsp"],
              overrides=TINY + ["groups=2", "snapshot_every=1"], progress=False,
              log=lambda *a: None)
    res = table1(out, **kw)
    rows = {(r["key"], r["policy"]): r for r in res["rows"]}
    assert set(rows) == {("selfplay", "latest"), ("fsp", "mixture"), ("fsp", "latest")}
    assert rows[("fsp", "mixture")]["primary"] and not rows[("fsp", "latest")]["primary"]
    for r in rows.values():
        per = np.array(r["per_br_seed"])
        assert per.shape == (2, 2)  # (BR seeds, training seeds)
        assert r["own_per_seed"] == per.max(axis=0).tolist()  # the strongest BR per seed
        # and with cross-play, the larger of that and the best other response
        assert r["per_seed"] == np.maximum(per.max(axis=0), r["cross_per_seed"]).tolist()
        assert r["ci"][0] <= r["mean"] <= r["ci"][1]
        assert r["br_samples"] >= r["samples"]  # br_mult 1: as many as the method's own
    assert "mixture" in rows[("fsp", "mixture")]["frozen_policy"]
    for pol in ("mixture", "latest"):
        for k in range(2):
            assert os.path.isfile(os.path.join(out, "fsp", f"br-{pol}-{k}", "exploit.json"))
    md = open(os.path.join(out, "table1.md")).read()
    assert "95% bootstrap" in md and "FSP (latest)" in md
    # the same command again trains nothing and gives the same table
    calls = []
    again = table1(out, **{**kw, "log": calls.append})
    assert [r["per_br_seed"] for r in again["rows"]] == [r["per_br_seed"] for r in res["rows"]]
    assert not any("best response" in c and "for" in c for c in calls), calls
    with pytest.raises(ConfigError, match="cannot be shortened"):
        table1(out, **{**kw, "steps": 160})


def _sweep_result(per_method: dict, br_seeds=3, done=3):
    from zacl.experiments.responses import strongest

    rows = [{"method": m, "steps": 1000, **strongest([_record(v)] * done)}
            for m, v in per_method.items()]
    return {"spec": {"methods": [f"{m}=zacl" for m in per_method], "br_seeds": br_seeds},
            "rows": rows}


def test_a_sweep_changes_a_default_only_beyond_noise():
    # the lowest setting, clearly below the default: picked
    res = _sweep_result({"default": [100.0, 102.0, 101.0], "b": [80.0, 81.0, 79.0],
                         "c": [120.0, 90.0, 110.0]})
    assert cmp.pick_setting(res, "default") == ("b", "lower than the default beyond noise")
    # lowest but within noise of the default: the default stays
    res = _sweep_result({"default": [100.0, 60.0, 101.0], "b": [80.0, 81.0, 79.0]})
    pick, why = cmp.pick_setting(res, "default")
    assert pick == "default" and "tied" in why
    # the lowest is tied (a wide interval), another is better beyond noise: that one (the
    # PSRO sweep: population 2 lowest but tied, 5 better than the default 3)
    res = _sweep_result({"default": [100.0, 102.0, 101.0], "wide": [40.0, 100.5, 60.0],
                         "b": [80.0, 81.0, 79.0]})
    pick, why = cmp.pick_setting(res, "default")
    assert pick == "b" and "wide is lower by mean but tied" in why
    # the default lowest; and best responses still missing: provisional
    res = _sweep_result({"default": [70.0, 71.0, 72.0], "b": [80.0, 81.0, 79.0]}, done=2)
    pick, why = cmp.pick_setting(res, "default")
    assert pick == "default" and "provisional: 0/2" in why


def _bench_module(name):
    """benchmarks/NAME.py as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        name, os.path.join(os.path.dirname(__file__), "..", "benchmarks", f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _keep_results():
    """benchmarks/keep_results.py as a module."""
    return _bench_module("keep_results")


def test_a_kept_table1_resumes_on_a_new_machine_without_training_again(tmp_path):
    """keep_results keeps zacl table1's records (METHOD/br-POLICY-R) and what its runs need to
    resume (config, checkpoint, curve, summary), skips the merged table's links into a
    lane's directory (benchmarks/table1.sh), and a restored table trains nothing again: not
    its methods, not their finished best responses; an interrupted best response continues
    from its kept checkpoint."""
    import shutil

    from zacl.experiments.table1 import table1

    keep = _keep_results()
    runs, kept = tmp_path / "runs", tmp_path / "kept"
    kw = dict(steps=320, seeds=2, br_mult=1.0, br_max_mult=1.0, br_seeds=2,
              methods=["selfplay"], overrides=TINY, progress=False)
    first_log = []
    first = table1(str(runs / "t-lane1"), **kw, log=first_log.append)
    trained_br = lambda m: "best response" in m and "for 320 env steps" in m  # noqa: E731
    assert sum(map(trained_br, first_log)) == 2
    (runs / "t").mkdir()
    os.symlink(runs / "t-lane1" / "selfplay", runs / "t" / "selfplay")
    shutil.copy(runs / "t-lane1" / "table1.json", runs / "t" / "table1.json")
    status = _bench_module("table1_status")
    lines, left = status.lane_status(str(runs / "t-lane1"), ["selfplay"], 320, 1.0, 2, 1.0)
    assert left == 0 and lines[0] == "  Self-play: training done", lines
    assert [ln.split(":")[1].split(",")[0] for ln in lines[1:3]] == [" done", " done"], lines
    # and what the table reports for it, from the same records
    row = first["rows"][0]
    assert len(lines) == 4 and lines[3].startswith("    table (its policy): strongest per "
                                                   "training seed "), lines
    assert f"mean {row['mean']:.1f} [{row['ci'][0]:.1f}, {row['ci'][1]:.1f}]" in lines[3], lines
    # a response still improving, under a larger --br-max-mult: it is to train on, and counts
    copy = tmp_path / "status-copy"
    shutil.copytree(runs / "t-lane1", copy)
    rec_path = copy / "selfplay" / "br-latest-0" / "exploit.json"
    rec = json.loads(rec_path.read_text())
    rec_path.write_text(json.dumps(dict(rec, still_improving=True)))
    lines, left = status.lane_status(str(copy), ["selfplay"], 320, 1.0, 2, 10.0)
    doubled = 2 * int(rec["br_steps"]) / 1e6  # (a budget is rounded up to whole iterations)
    assert left > 0 and lines[1].endswith(f"(still improving); to train on to {doubled:g}M"), \
        lines
    assert status.lane_status(str(copy), ["selfplay"], 320, 1.0, 2, 1.0)[1] == 0
    # a better evaluation at an earlier budget: shown, as the figure the table counts
    (copy / "selfplay" / "br-latest-0" / "exploit-160.json").write_text(json.dumps(dict(
        rec, br_steps=160, per_seed=[v + 10.0 for v in rec["per_seed"]])))
    line = status.lane_status(str(copy), ["selfplay"], 320, 1.0, 2, 1.0)[0][1]
    best = sum(rec["per_seed"]) / len(rec["per_seed"]) + 10.0
    assert line.endswith(f", best over its budgets {best:.1f}"), line
    # an earlier, weaker record in the runs: kept and restored with its response
    (runs / "t-lane1" / "selfplay" / "br-latest-0" / "exploit-160.json").write_text(
        json.dumps(dict(rec, br_steps=160, per_seed=[v - 10.0 for v in rec["per_seed"]])))
    # a table whose first method is still training: no table1.json yet, its run kept anyway
    shutil.copytree(runs / "t-lane1" / "selfplay", runs / "t-early" / "selfplay",
                    ignore=shutil.ignore_patterns("br-*", "summary.json"))
    keep.save(str(runs), str(kept), log=lambda *a: None)
    rel = sorted(os.path.relpath(os.path.join(t, f), kept) for t, _, fs in os.walk(kept)
                 for f in fs)
    assert "t-lane1/selfplay/br-latest-1/exploit.json" in rel
    assert "t-lane1/selfplay/br-latest-0/exploit-160.json" in rel
    assert "t-lane1/selfplay/metrics.jsonl" in rel and "t-lane1/table1.md" in rel
    assert not any(r.startswith("t/selfplay") for r in rel)  # the link is not copied
    for d in ("t-lane1/selfplay", "t-lane1/selfplay/br-latest-0"):
        for f in ("config.json", "checkpoint.npz", "metrics.jsonl", "summary.json"):
            assert f"{d}/{f}" in rel, (d, f)
    assert "t-early/selfplay/checkpoint.npz" in rel and "t-early/selfplay/config.json" in rel
    shutil.rmtree(runs)
    assert keep.restore(str(runs), str(kept), log=lambda *a: None) > 0
    assert (runs / "t-lane1" / "selfplay" / "br-latest-0" / "exploit-160.json").is_file()
    # best response 1 as if the machine had stopped before it finished: its checkpoint only
    br1 = runs / "t-lane1" / "selfplay" / "br-latest-1"
    for f in ("exploit.json", "summary.json", "restored"):
        os.unlink(br1 / f)
    logged = []
    again = table1(str(runs / "t-lane1"), **kw, log=logged.append)
    assert any("already trained, kept" in m for m in logged), logged  # not trained again
    resumed = [m for m in logged if trained_br(m)]
    assert len(resumed) == 1 and "2/2" in resumed[0], logged
    assert sum("(resumed)" in m for m in logged) == 1, logged  # from its kept checkpoint
    assert [r["per_br_seed"] for r in again["rows"]] == [r["per_br_seed"] for r in first["rows"]]
    # a better evaluation at an earlier budget: the table counts it, and says so
    br0 = runs / "t-lane1" / "selfplay" / "br-latest-0"
    rec = json.loads((br0 / "exploit.json").read_text())
    (br0 / "exploit-160.json").write_text(json.dumps(
        dict(rec, br_steps=160, per_seed=[v + 1000.0 for v in rec["per_seed"]])))
    third = table1(str(runs / "t-lane1"), **kw, log=lambda *a: None)
    assert third["rows"][0]["per_seed"] == [v + 1000.0 for v in rec["per_seed"]]
    assert third["rows"][0]["from_earlier"] == 2
    md = (runs / "t-lane1" / "table1.md").read_text()
    assert "2 of the table's per-training-seed figures are from an earlier budget" in md


def test_results_kept_in_the_repository_resume_a_comparison_on_a_new_machine(tmp_path):
    """benchmarks/keep_results.py: the kept records put back into an empty runs folder;
    a method whose best responses are all there trains nothing, a method missing one is
    trained again and keeps the restored records that faced the same policies, and a
    restored record that faced other policies is trained again."""
    import shutil

    keep = _keep_results()
    runs, kept = tmp_path / "runs", tmp_path / "kept"
    kw = dict(env="predator-prey", methods=["mappo", "ent=mappo,entropy_coef=0.05"],
              steps=320, seeds=2, points=1, br_mult=1.0, br_seeds=2, overrides=TINY,
              br_overrides=["epochs=1", "num_envs=16"], br_max_mult=1.0, progress=False)
    first = cmp.compare(str(runs / "c"), **kw, log=lambda *a: None)
    # a report written by older code (the lanes run from a fixed checkout) is written again
    # from the records before it is kept, unless asked not to
    (runs / "c" / "compare.md").write_text("stale\n")
    keep.save(str(runs), str(tmp_path / "as-is"), log=lambda *a: None, rerender=False)
    assert (tmp_path / "as-is" / "c" / "compare.md").read_text() == "stale\n"
    keep.save(str(runs), str(kept), log=lambda *a: None)
    assert (kept / "c" / "compare.md").read_text().startswith("# Exploitability")
    rel = sorted(os.path.relpath(os.path.join(t, f), kept) for t, _, fs in os.walk(kept)
                 for f in fs)
    assert "c/mappo/at-320/br-1/exploit.json" in rel and "c/compare.json" in rel
    assert "c/ent/at-320/metrics.jsonl" in rel and not any(r.endswith(".npz") for r in rel)
    rec = json.loads((kept / "c" / "ent" / "at-320" / "br-0" / "exploit.json").read_text())
    assert len(rec["frozen_sha256"]) == 64 and rec["platform"]["jax"] == jax.__version__

    # each method lost its br-1 record; mappo's br-0 faced other policies
    for m in ("mappo", "ent"):
        os.remove(kept / "c" / m / "at-320" / "br-1" / "exploit.json")
    path = kept / "c" / "mappo" / "at-320" / "br-0" / "exploit.json"
    rec = json.loads(path.read_text())
    path.write_text(json.dumps({**rec, "frozen_sha256": "0" * 64}))
    shutil.rmtree(runs)
    assert keep.restore(str(runs), str(kept), log=lambda *a: None) > 0
    logged = []
    again = cmp.compare(str(runs / "c"), **kw, log=logged.append)
    assert sum("training to" in m for m in logged) == 2  # both snapshots trained again
    assert sum("faced other frozen policies" in m for m in logged) == 1
    assert sum("best response" in m and "for 320 env steps" in m for m in logged) == 3
    assert again["rows"] == first["rows"]  # training here is bit-identical
    ent_br0 = runs / "c" / "ent" / "at-320" / "br-0"
    assert not (ent_br0 / "restored").exists()  # checked against its snapshot, then kept
    assert not (ent_br0 / "checkpoint.npz").exists()  # (not trained again)

    # everything kept: nothing is trained, nothing is lost
    keep.save(str(runs), str(kept), log=lambda *a: None)
    shutil.rmtree(runs)
    keep.restore(str(runs), str(kept), log=lambda *a: None)
    logged = []
    third = cmp.compare(str(runs / "c"), **kw, log=logged.append)
    assert not any("training" in m or "best response" in m for m in logged)
    assert third["rows"] == first["rows"]
    assert os.path.isfile(runs / "c" / "compare.png")
    # a better evaluation at an earlier budget counts in the report (and a kept copy)
    br0 = runs / "c" / "ent" / "at-320" / "br-0"
    rec = json.loads((br0 / "exploit.json").read_text())
    (br0 / "exploit-160.json").write_text(json.dumps(
        dict(rec, br_steps=160, per_seed=[v + 1000.0 for v in rec["per_seed"]])))
    row = next(r for r in cmp.collect(str(runs / "c"))["rows"] if r["method"] == "ent")
    assert row["per_br_seed"][0] == [v + 1000.0 for v in rec["per_seed"]]
    assert row["max_br"] == row["per_br_seed"][0] and row["from_earlier"] == 2


@pytest.mark.parametrize("population, groups", [(2, 2), (3, 4), (5, 5)])
def test_a_best_response_to_any_psro_population_gets_groups_that_divide_its_envs(population,
                                                                                   groups):
    """A PSRO population of 2 froze 3 slots, and min(groups 5, 3 slots) = 3 groups does not
    divide 100 envs: the sweep's best response failed after training. The response now takes
    the largest divisor of its envs up to that (the populations that worked keep theirs)."""
    from zacl.config import TrainConfig, apply_overrides
    from zacl.evaluation.exploit import br_config, frozen_capacity
    from zacl.train import Run

    src = apply_overrides(TrainConfig.for_env("predator-prey", "psro"),
                          [f"psro_population={population}"])
    run = Run(src, 1, 1_008_000, "")
    cap = frozen_capacity(run.trainer, 1, "mixture")
    cfg = br_config(src, cap)
    assert cfg.groups == groups and cfg.num_envs % cfg.groups == 0
    assert br_config(src, cap, ["groups=1"]).groups == 1  # an explicit --set still rules
    Run(cfg, 1, 2_016_000, "", frozen=(1, cap))  # builds: the config is usable


def test_compare_checks_the_best_responses_config_before_training(tmp_path):
    """A best-response option that cannot work fails before any training, naming the
    method, and leaves the directory untouched."""
    out = tmp_path / "c"
    with pytest.raises(ConfigError, match="method psro's best responses: .*groups"):
        cmp.compare(str(out), methods=["psro"], steps=400_000, seeds=2, points=1,
                    br_overrides=["groups=3"], progress=False, log=lambda *a: None)
    assert not out.exists()


def test_keep_results_copies_atomically_mirrors_runs_and_restores_whole_runs(tmp_path):
    """keep_results on a table1's run directories: each kept file written through a
    temporary one renamed over it; the kept copy of a run mirrors it (a file the run no
    longer has is removed from the copy); a restore skips a run that is live in the runs
    folder, copies a kept run's checkpoint last and never a temporary file; and a folder
    of runs that are not table1's methods is not taken for a table."""
    import json

    keep = _keep_results()
    runs, kept = tmp_path / "runs", tmp_path / "kept"

    def make_run(d, algo="selfplay", **files):
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"config": {"algo": algo}}))
        for name, data in files.items():
            (d / name.replace("_", ".")).write_bytes(data)

    make_run(runs / "t" / "selfplay", checkpoint_npz=b"new", metrics_jsonl=b"{}\n")
    (kept / "t" / "selfplay").mkdir(parents=True)
    (kept / "t" / "selfplay" / "checkpoint.npz").write_bytes(b"old")
    (kept / "t" / "selfplay" / "summary.json").write_text("{}")  # of a run cleared since
    (kept / "t" / "selfplay" / "exploit-5.json").write_text("{}")  # (so was its record)
    assert keep.save(str(runs), str(kept), log=lambda *a: None) == 3
    assert (kept / "t" / "selfplay" / "checkpoint.npz").read_bytes() == b"new"
    assert sorted(p.name for p in (kept / "t" / "selfplay").iterdir()) == [
        "checkpoint.npz", "config.json", "metrics.jsonl"]
    assert not list(kept.rglob("*.keep.tmp"))
    (kept / "t" / "selfplay" / "checkpoint.npz.keep.tmp").write_bytes(b"half")
    fresh = tmp_path / "fresh"
    order = []
    real_copy = keep._copy_atomic
    keep._copy_atomic = lambda a, b: (order.append(os.path.basename(b)), real_copy(a, b))
    try:
        assert keep.restore(str(fresh), str(kept), log=lambda *a: None) == 3
    finally:
        keep._copy_atomic = real_copy
    assert order[-1] == "checkpoint.npz", order
    assert sorted(p.name for p in (fresh / "t" / "selfplay").iterdir()) == [
        "checkpoint.npz", "config.json", "metrics.jsonl"]
    # live here: a run with a checkpoint of its own gets nothing from the kept copy
    (fresh / "t" / "selfplay" / "metrics.jsonl").unlink()
    assert keep.restore(str(fresh), str(kept), log=lambda *a: None) == 0
    # but for a best response's earlier record it lacks (benchmarks/earlier_from_git.py)
    (kept / "t" / "selfplay" / "exploit-7.json").write_text("{}")
    assert keep.restore(str(fresh), str(kept), log=lambda *a: None) == 1
    assert (fresh / "t" / "selfplay" / "exploit-7.json").is_file()
    assert not (fresh / "t" / "selfplay" / "metrics.jsonl").exists()
    # benchmarks/hns_claim.py's layout (zacl, mappo, ...) is not a table: nothing kept
    make_run(runs / "claim" / "zacl", algo="zacl", checkpoint_npz=b"x")
    make_run(runs / "claim" / "mappo", algo="mappo", checkpoint_npz=b"x")
    (runs / "lane.log").write_text("a log beside the comparisons\n")
    assert keep.comparisons(str(runs)) == ["t"]


def test_table1_cross_plays_every_response_against_every_frozen_policy(tmp_path):
    """zacl table1's cross-play (zacl.experiments.crossplay): per training seed the larger of
    the row's own strongest response and the best of every response of the table against
    it, the best chosen by screening and re-evaluated on fresh keys (replayed here); cached;
    each response first replayed against its own policy with its evaluation's keys must
    give its record (a tampered record: cross-play is left out and the table says why).
    benchmarks/cross_br.py gives the same own figures from the same directories."""
    from zacl.evaluation.exploit import frozen_policy
    from zacl.experiments.crossplay import Responders, final_key
    from zacl.experiments.responses import strongest
    from zacl.experiments.table1 import CROSS_FILE, table1
    from zacl.train import load_run, load_state

    out = tmp_path / "t"
    kw = dict(steps=320, seeds=2, br_mult=1.0, br_max_mult=1.0, br_seeds=1, methods=["fsp"],
              overrides=TINY + ["groups=2", "snapshot_every=1"], progress=False)
    logs = []
    res = table1(str(out), **kw, log=logs.append)
    assert any(m.startswith("cross-play: 2 best responses against 2") for m in logs), logs
    rows = {r["policy"]: r for r in res["rows"]}
    assert set(rows) == {"mixture", "latest"}
    for pol, r in rows.items():
        rec = json.loads((out / "fsp" / f"br-{pol}-0" / "exploit.json").read_text())
        assert r["own_per_seed"] == strongest([rec])["max_br"]
        assert r["per_seed"] == [max(a, b) for a, b in zip(r["own_per_seed"],
                                                           r["cross_per_seed"], strict=True)]
        assert r["mean"] == pytest.approx(np.mean(r["per_seed"]))
    # the selection, replayed: the top 3 of the screening re-evaluated as one batch on the
    # final keys, the best of them reported
    kept = json.loads((out / CROSS_FILE).read_text())
    # the responders in the table's order: each row's responses (one each here)
    resp = Responders([os.path.join(t[0], f"br-{t[1]}-0") for t in kept["targets"]])
    run = load_run(str(out / "fsp"))
    ts, _ = load_state(run)
    for (_dir, pol, _own), c in zip(kept["targets"], kept["result"], strict=True):
        params, weights, _ = frozen_policy(run, ts, 1, pol)
        for s, got in enumerate(c["per_seed"]):
            scr = np.array(got["screen"])
            assert len(scr) == 4  # 2 responses x 2 seeds
            want_top = [resp.names[i] for i in np.argsort(-scr, kind="stable")[:3]]
            assert got["top"] == want_top
            assert min(scr[[resp.names.index(n) for n in got["top"]]]) == \
                sorted(scr)[-3]  # the strongest three, not the weakest
            fp = jax.tree.map(lambda x, s=s: x[s], params)
            final = resp.play(final_key(s), fp, np.asarray(weights[s]),
                              [resp.names.index(n) for n in got["top"]], 1000).mean(axis=1)
            assert final.tolist() == pytest.approx(got["final"], rel=1e-5)
            assert got["cross"] == max(got["final"])
            assert got["by"] == got["top"][int(np.argmax(got["final"]))]
            assert rows[pol]["cross_by"][s] == got["by"]
    md = (out / "table1.md").read_text()
    assert "own responses only" in md and "cross-play's best" in md
    assert md.count("| FSP") == 2 and "fsp/br-" in md
    # run again: nothing trained, nothing played again, the same table
    again_log = []
    again = table1(str(out), **kw, log=again_log.append)
    assert not any("cross-play" in m for m in again_log), again_log
    assert [r["per_seed"] for r in again["rows"]] == [r["per_seed"] for r in res["rows"]]
    # the benchmark over the same directory: the same own figures
    cross = _bench_module("cross_br")
    assert cross.main([str(out), "--out", str(tmp_path / "x"), "--screen", "8", "--top",
                       "1"]) == 0
    got = json.loads((tmp_path / "x" / "cross.json").read_text())
    assert {p["policy"]: p["own"] for p in got["policies"]} == \
        {p: r["own_per_seed"] for p, r in rows.items()}
    # a record that does not match its response: no cross-play, and the table says why
    rec_path = out / "fsp" / "br-latest-0" / "exploit.json"
    rec = json.loads(rec_path.read_text())
    rec["per_seed"][1] += 5.0
    rec_path.write_text(json.dumps(rec))
    bad_log = []
    bad = table1(str(out), **kw, log=bad_log.append)
    assert any("cross-play not done: CrossPlayError" in m and "its record says" in m
               for m in bad_log), bad_log
    assert all("own_mean" not in r for r in bad["rows"])
    assert "was not done: CrossPlayError" in (out / "table1.md").read_text()
