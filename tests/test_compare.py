"""`zacl compare`: method specs, budget points, bootstrap intervals, and a tiny real run."""

from __future__ import annotations

import json
import os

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
    with pytest.raises(ConfigError, match="psro"):
        cmp.parse_method("psro")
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


TINY = ["num_envs=16", "epochs=1", "hidden=16", "iters_per_call=2", "env.horizon=10"]


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_compare_end_to_end_and_resume(tmp_path):
    out = str(tmp_path / "cmp")
    kw = dict(env="predator-prey", methods=["mappo", "ent=mappo,entropy_coef=0.05"],
              steps=320, seeds=2, points=1, br_mult=1.0, br_seeds=1, overrides=TINY,
              br_overrides=["epochs=1", "num_envs=16"], progress=False, log=lambda *a: None)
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
           (dict(overrides=["p_exp=2"]), "p_exp")]
    for kw, match in bad:
        args = dict(env="predator-prey", methods=["zacl", "mappo"], steps=16000, seeds=2,
                    points=1, progress=False, log=lambda *a: None)
        args.update(kw)
        with pytest.raises(ConfigError, match=match):
            cmp.compare(str(out), **args)
        assert not out.exists()
