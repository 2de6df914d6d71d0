"""It learns: 3M steps of ZACL on predator-prey (slow; run with ``pytest -m slow``)."""

from __future__ import annotations

import json

import pytest

from zacl.config import TrainConfig
from zacl.train import Run, train


@pytest.mark.slow
def test_zacl_learns_predator_prey(tmp_path):
    run = Run(TrainConfig(algo="zacl"), 1, 3_000_000, str(tmp_path / "zacl"))
    summary = train(run, progress=False, evaluate=True)
    ev = summary["eval"]
    trained_pred = ev["trained_vs_random"]["team0_return_mean"]
    random_both = ev["random_vs_random"]["team0_return_mean"]
    trained_prey = ev["random_vs_trained"]["team0_return_mean"]
    print(json.dumps({"trained_vs_random": trained_pred, "random_vs_random": random_both,
                      "random_vs_trained": trained_prey}))
    # trained predators catch a random prey far more than random predators do
    assert trained_pred > 2.0 * random_both
    # the trained prey is caught by random predators far less than a random prey is
    assert trained_prey < 0.5 * random_both
    # the curriculum's buffer holds states of higher score than fresh default states
    last = [json.loads(x) for x in (tmp_path / "zacl" / "metrics.jsonl").read_text().splitlines()]
    tail = last[-5:]
    buf = sum(r["buffer_mean_score"] for r in tail) / len(tail)
    fresh = sum(r["buffer/default_mean_score"] for r in tail) / len(tail)
    print(json.dumps({"buffer_mean_score": buf, "default_mean_score": fresh}))
    assert buf > fresh
