"""zacl ablate: the paper's ablation families as comparisons, and the verdict on each of the
paper's claims."""

from __future__ import annotations

import json

import pytest

from zacl import cli
from zacl.config import TrainConfig, apply_overrides, validate
from zacl.experiments.ablate import FAMILIES, claims
from zacl.experiments.compare import parse_method


@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_variant_is_a_valid_zacl_config(family):
    names = []
    for spec in FAMILIES[family][1]:
        name, algo, sets = parse_method(spec)
        validate(apply_overrides(TrainConfig(algo=algo), sets))
        names.append(name)
    for claim in FAMILIES[family][2]:  # every claim names two variants of the family
        assert set(claim[:2]) <= set(names)


def _result(diffs):
    """A compare result with one pair per (a, b, diff, lo, hi, verdict)."""
    return {"pairs": [{"steps": 100, "a": a, "b": b, "diff": d, "diff_ci": [lo, hi],
                       "welch_p": 0.5, "verdict": v} for a, b, d, lo, hi, v in diffs]}


def test_claims_read_lower_exploitability_as_better():
    res = _result([("variance", "td", -5.0, -9.0, -1.0, "variance better"),  # holds
                   ("gae", "variance", 1.0, -2.0, 4.0, "tied")])
    got = {c["claim"]: c for c in claims("metric", res)}
    assert got["variance above td"]["status"] == "holds"
    assert got["variance above gae"]["status"] == "tied"
    # the pair came as gae - variance; the claim reads variance - gae
    assert got["variance above gae"]["diff"] == -1.0
    assert got["variance above gae"]["diff_ci"] == [-4.0, 2.0]
    res = _result([("p0_7", "p0_9", 3.0, 1.0, 5.0, "p0_9 better"),
                   ("p0_1", "p0_7", 2.0, -1.0, 5.0, "tied")])
    got = {c["claim"]: c["status"] for c in claims("p_exp", res)}
    assert got["p0_7 at least as good as p0_9"] == "reversed"
    assert got["p0_7 above p0_1"] == "tied"
    assert got["p0_9 above p0_1"] == "not measured yet"


def test_a_claim_is_tied_while_the_intervals_overlap_even_if_the_difference_is_apart():
    from zacl.experiments.responses import difference

    # every bootstrap interval of a mean of 3 seeds is [min, max]: [1, 6] and [5.5, 8]
    # overlap, though the difference's interval lies below 0
    d = difference([1.0, 2.0, 6.0], [5.5, 7.0, 8.0], ("variance", "td"))
    assert d["diff_ci"][1] < 0 and d["verdict"] == "tied" and 0.05 < d["welch_p"] < 0.2
    got = claims("metric", {"pairs": [{"steps": 100, "a": "variance", "b": "td", **d}]})
    assert got[0]["status"] == "tied" and got[0]["welch_p"] == d["welch_p"]
    d = difference([1.0, 2.0, 3.0], [5.5, 7.0, 8.0], ("variance", "td"))  # apart
    got = claims("metric", {"pairs": [{"steps": 100, "a": "variance", "b": "td", **d}]})
    assert got[0]["status"] == "holds"


def test_unknown_family_is_one_line(tmp_path, capsys):
    rc = cli.main(["ablate", "colour", "predator-prey", "--out", str(tmp_path / "a")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "FAMILY" in err and "sampler" in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_ablate_runs_a_family_end_to_end(tmp_path, capsys):
    small = ["num_envs=8", "rollout_len=16", "epochs=1", "minibatches=2", "hidden=16",
             "capacity=64", "max_insert=16", "env.horizon=12"]
    out = tmp_path / "abl"
    args = ["ablate", "p_exp", "predator-prey", "--out", str(out), "--steps", "512",
            "--seeds", "2", "--points", "1", "--br-seeds", "1", "--br-mult", "1",
            "--br-max-mult", "1",
            "--no-progress", *[x for s in small for x in ("--set", s)],
            *[x for s in small if not s.startswith("capacity") and not s.startswith("max_")
              for x in ("--br-set", s)]]
    assert cli.main(args) == 0, capsys.readouterr().err
    rec = json.loads((out / "ablate.json").read_text())
    assert rec["variants"] == ["p0_1", "p0_7", "p0_9"]
    assert all(c["status"] in ("holds", "holds (tied)", "tied", "reversed")
               for c in rec["claims"])
    assert (out / "ablate.md").read_text().startswith("# Ablation `p_exp`")


SMALL = ["num_envs=8", "rollout_len=16", "epochs=1", "minibatches=2", "hidden=16",
         "capacity=64", "max_insert=16", "env.horizon=12", "delta=0.3"]


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_from_copies_the_learner_and_a_buffer_of_the_same_shape(tmp_path):
    import jax
    import numpy as np

    from zacl.config import ConfigError
    from zacl.experiments.compare import start_from
    from zacl.train import Run, load_run, load_state, train

    src = tmp_path / "src"
    train(Run(apply_overrides(TrainConfig(algo="zacl"), SMALL), 2, 256, str(src)),
          progress=False, evaluate=False)
    src_ts, _ = load_state(load_run(str(src)))
    for sets, buffer_copied in ((["p_exp=0.1"], True), (["sampler=gmm"], False)):
        cfg = apply_overrides(TrainConfig(algo="zacl"), SMALL + sets)
        run = Run(cfg, 2, 256, str(tmp_path / "new"),
                  init_hook=start_from(str(src), cfg, 2))
        ts = run.init_state()
        for f in ("actor_params", "critic_params", "actor_opt", "vnorm"):
            for a, b in zip(jax.tree.leaves(getattr(ts, f)), jax.tree.leaves(getattr(src_ts, f)),
                            strict=True):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert int(np.asarray(ts.iteration).max()) == 0  # the budget counts from here
        size = np.asarray(ts.buffer.valid if not isinstance(ts.buffer, dict)
                          else ts.buffer["window"].valid).sum()
        assert (size == np.asarray(src_ts.buffer.valid).sum()) == buffer_copied
    bigger = apply_overrides(TrainConfig(algo="zacl"), SMALL + ["hidden=32"])
    with pytest.raises(ConfigError, match="--from"):
        start_from(str(src), bigger, 2)
    with pytest.raises(ConfigError, match="seed"):
        start_from(str(src), bigger, 3)
