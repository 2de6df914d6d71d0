"""examples/api.py runs as it is shown (with tiny settings), so that it cannot rot."""

from __future__ import annotations

import os
import runpy

import pytest

EXAMPLE = os.path.join(os.path.dirname(__file__), os.pardir, "examples", "api.py")


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_api_example_runs(tmp_path, capsys):
    main = runpy.run_path(EXAMPLE, run_name="zacl_api_example")["main"]
    result = main(out=str(tmp_path), steps=1600, overrides=("num_envs=10", "hidden=16"),
                  episodes=20)
    out = capsys.readouterr().out
    assert "trained predators vs trained prey:" in out
    assert "trained predators vs untrained prey:" in out
    assert "best-response predators vs the frozen prey:" in out
    for name in ("config.json", "metrics.jsonl", "checkpoint.npz", "summary.json"):
        assert (tmp_path / "zacl" / name).is_file(), name
    assert (tmp_path / "exploit" / "exploit.json").is_file()
    assert result["exploit"]["br_team"] == "predator"
    curve = result["curve"]
    rows = curve.to_dict("records") if hasattr(curve, "to_dict") else curve
    assert rows and rows[-1]["env_steps"] == 1600  # 2 iterations of 10 envs x 80 steps
    assert set(rows[0]) == {"env_steps", "predator_return", "prey_return", "buffer_size"}
