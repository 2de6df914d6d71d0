"""Learning-curve and Table 1 figures from hand-written run directories."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")
from PIL import Image  # noqa: E402  (matplotlib depends on Pillow)

from zacl.viz import plot_runs, plot_table1, read_metrics  # noqa: E402


def make_run(path, seeds=1, algo="zacl", teams=("predator", "prey"), curriculum=True,
             iters=12, phases=False, extra=None):
    """Write a fake ``zacl train`` run directory (config.json + metrics.jsonl)."""
    path.mkdir(parents=True, exist_ok=True)
    spi = 8000
    cfg = {"config": {"algo": algo, "env": "predator-prey", "curriculum": curriculum},
           "seeds": seeds, "total_steps": iters * 10 * spi, "steps_per_iteration": spi}
    (path / "config.json").write_text(json.dumps(cfg))
    rng = np.random.default_rng(seeds)
    lines = []
    for k in range(1, iters + 1):
        it = 10 * k
        ret = 50 + 10 * k + rng.normal(0, 5, seeds)
        rec = {"iteration": it, "env_steps": it * spi, "wall_s": 2.0 * k, "sps": 1e4,
               f"{teams[0]}_return": float(ret.mean()), f"{teams[1]}_return": float(-ret.mean()),
               "per_seed": {f"{teams[0]}_return": ret.tolist(),
                            f"{teams[1]}_return": (-ret).tolist()}}
        if curriculum:
            size = np.minimum(100 * k + rng.integers(0, 30, seeds), 1000).astype(float)
            rec.update({"buffer_size": float(size.mean()), "buffer_mean_score": 1.0 + 0.5 * k,
                        "from_buffer_frac": 0.7})
            if k > 2:  # absent in the first records
                rec["buffer/default_mean_score"] = 0.5 + 0.3 * k
            rec["per_seed"]["buffer_size"] = size.tolist()
        if phases:
            rec["phase/current"] = min(k // 3, 4)
            rec["phase/running_step"] = 3 * 10 * spi if k >= 3 else -1
            rec["phase/fort_step"] = 6 * 10 * spi if k >= 6 else -1
            rec["ep/box_moves"] = float(k % 5)
            rec["ep/seeker_max_height"] = 0.1 * k
            rec["eval/ep/seeker_max_height"] = 0.05 * k  # phase evaluation episodes
        rec.update(extra or {})
        lines.append(json.dumps(rec))
    (path / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    return path


def make_exploit(path, team="prey", br_team="predator", still=False):
    path.mkdir(parents=True, exist_ok=True)
    curve = [[s, 20.0 + 30 * (1 - np.exp(-s / 2e5))] for s in np.linspace(0, 1e6, 15)]
    data = {"team": team, "br_team": br_team, "br_return_mean": 49.0, "br_return_std": 3.5,
            "still_improving": still, "curve": curve}
    (path / "exploit.json").write_text(json.dumps(data))
    return path / "exploit.json"


def check_png(path, min_w=500, min_h=300):
    assert path.is_file()
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG"
        w, h = im.size
        assert w >= min_w and h >= min_h, (w, h)
        assert w <= 4000 and h <= 4000, (w, h)
        arr = np.asarray(im.convert("RGB"))
    assert arr.std() > 5  # not a blank canvas
    return w, h


def test_plot_runs_seed_counts_and_exploit(tmp_path):
    a = make_run(tmp_path / "zacl_a", seeds=3)
    b = make_run(tmp_path / "sp_b", seeds=1, algo="sp", curriculum=False)
    make_exploit(a / "exploit_prey")
    out = tmp_path / "out" / "runs.png"
    assert plot_runs([str(a), str(b)], str(out)) == str(out)
    check_png(out)


def test_plot_runs_explicit_exploit_and_labels(tmp_path, capsys):
    a = make_run(tmp_path / "a", seeds=2)
    ex = make_exploit(tmp_path / "elsewhere", still=True)
    out = tmp_path / "runs.png"
    plot_runs([str(a)], str(out), labels=["ZACL (ours)"], exploit=[str(ex)])
    check_png(out)
    captured = capsys.readouterr()
    assert captured.out == ""


def test_plot_runs_hide_and_seek_phases(tmp_path):
    a = make_run(tmp_path / "hs", seeds=2, teams=("hider", "seeker"), phases=True)
    out = tmp_path / "hs.png"
    plot_runs(str(a), str(out))
    check_png(out, min_w=900, min_h=600)


def test_constant_episode_statistics_are_named_not_drawn(tmp_path):
    from zacl.viz.plots import _Run, episode_panels

    a = make_run(tmp_path / "a", teams=("hider", "seeker"), phases=True,
                 extra={"ep/box_locks": 0.0, "ep/hiders_in_room_frac": 1.0})
    b = make_run(tmp_path / "b", teams=("hider", "seeker"), phases=True,
                 extra={"ep/box_locks": 0.0, "ep/hiders_in_room_frac": 0.5})
    runs = [_Run(str(a), None), _Run(str(b), None)]
    drawn, constant = episode_panels(runs)
    assert constant == {"ep/box_locks": 0.0}  # 1.0 in one run, 0.5 in the other: drawn
    assert drawn == ["ep/box_moves", "ep/seeker_max_height", "ep/hiders_in_room_frac"]
    # an evaluation value that differs keeps the panel
    c = make_run(tmp_path / "c", teams=("hider", "seeker"), phases=True,
                 extra={"ep/box_locks": 0.0, "eval/ep/box_locks": 1.0})
    assert "ep/box_locks" in episode_panels([_Run(str(c), None)])[0]
    # one record says nothing about constancy: drawn
    d = make_run(tmp_path / "d", teams=("hider", "seeker"), phases=True, iters=1,
                 extra={"ep/box_locks": 0.0})
    assert "ep/box_locks" in episode_panels([_Run(str(d), None)])[0]
    out = tmp_path / "p.png"
    plot_runs([str(a), str(b)], str(out))
    check_png(out, min_w=900, min_h=600)


def test_missing_metrics_names_the_file(tmp_path):
    run = tmp_path / "norun"
    run.mkdir()
    with pytest.raises(ValueError, match=r"norun/metrics\.jsonl does not exist"):
        plot_runs([str(run)], str(tmp_path / "x.png"))
    assert not (tmp_path / "x.png").exists()


def test_empty_metrics_names_the_file(tmp_path):
    run = make_run(tmp_path / "empty")
    (run / "metrics.jsonl").write_text("\n")
    with pytest.raises(ValueError, match=r"empty/metrics\.jsonl is empty"):
        plot_runs([str(run)], str(tmp_path / "x.png"))


def test_malformed_metrics(tmp_path):
    run = make_run(tmp_path / "bad", iters=3)
    lines = (run / "metrics.jsonl").read_text().splitlines()
    # a truncated last line (a run still being written) is skipped ...
    (run / "metrics.jsonl").write_text("\n".join(lines) + "\n" + lines[0][:20])
    assert len(read_metrics(str(run / "metrics.jsonl"))) == 3
    # ... but garbage in the middle is an error naming file and line
    (run / "metrics.jsonl").write_text("\n".join([lines[0], "{oops", lines[1]]))
    with pytest.raises(ValueError, match=r"bad/metrics\.jsonl, line 2"):
        read_metrics(str(run / "metrics.jsonl"))


def test_wrong_labels_and_bad_exploit(tmp_path):
    a = make_run(tmp_path / "a")
    with pytest.raises(ValueError, match="labels"):
        plot_runs([str(a)], str(tmp_path / "x.png"), labels=["a", "b"])
    bad = tmp_path / "exploit.json"
    bad.write_text(json.dumps({"team": "prey"}))
    with pytest.raises(ValueError, match="exploit.json: .*'br_team'"):
        plot_runs([str(a)], str(tmp_path / "x.png"), exploit=[str(bad)])


def test_missing_matplotlib_says_how_to_install(tmp_path, monkeypatch):
    a = make_run(tmp_path / "a")
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(ImportError, match=r"pip install matplotlib \(from a zacl checkout: "
                       r"pip install '\.\[plot\]'\)"):
        plot_runs([str(a)], str(tmp_path / "x.png"))


def test_plot_table1(tmp_path):
    rows = [
        {"method": "zacl", "mean": 12.0, "std": 2.0, "paper": 10.5, "samples": 15_000_000},
        {"method": "sp", "mean": 30.0, "std": 4.0, "paper": 28.0, "samples": 15_000_000},
        {"method": "fsp", "mean": 25.0, "std": 1.0, "paper": None, "samples": "15M",
         "own": 21.0},  # cross-play raised it from 21 (its own responses)
    ]
    out = tmp_path / "table1.png"
    assert plot_table1(rows, str(out)) == str(out)
    check_png(out, min_w=450)
    with pytest.raises(ValueError, match="at least one row"):
        plot_table1([], str(out))
    with pytest.raises(ValueError, match="lacks"):
        plot_table1([{"method": "x"}], str(out))
