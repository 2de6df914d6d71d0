"""Buffer snapshots at log points and the density picture drawn from them (paper Fig. 4)."""

from __future__ import annotations

import numpy as np
import pytest
from test_train import fast_cfg

from zacl import cli
from zacl.envs import make
from zacl.train import Run, train
from zacl.viz.density import DensityError, plot_density, snapshots

SPI = 8 * 16


@pytest.fixture(scope="module")
def snap_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("density") / "run"
    cfg = fast_cfg(extra=["buffer_snapshot_every=3"])
    train(Run(cfg, 2, 7 * SPI, str(out)), progress=False, evaluate=False)
    return out


def test_snapshots_hold_positions_and_scores_of_stored_states(snap_run):
    files = snapshots(str(snap_run))
    assert [f.rsplit("-", 1)[1] for f in files] == ["00000003.npz", "00000006.npz"]
    env = make("predator-prey", horizon=12)
    with np.load(files[-1]) as z:
        assert list(z["names"]) == list(env.entity_names())
        assert int(z["env_steps"]) == 6 * SPI
        for s in range(2):
            pos, score = z[f"pos_{s}"], z[f"score_{s}"]
            assert pos.shape[1:] == (len(env.entity_names()), 2) and len(pos) == len(score)
            assert 0 < len(pos) <= 64  # the stored states only (capacity 64)
            assert np.isfinite(score).all()
            lo, hi = env.arena_bounds()
            assert (pos >= lo - 0.5).all() and (pos <= hi + 0.5).all()


def test_density_figure_and_its_errors(snap_run, tmp_path, capsys):
    out = plot_density(str(snap_run), out=str(tmp_path / "d.png"), points=2, rho0_draws=500)
    assert (tmp_path / "d.png").stat().st_size > 10_000 and out.endswith("d.png")
    with pytest.raises(DensityError, match="prey 0"):
        plot_density(str(snap_run), entity="nobody")
    assert cli.main(["density", str(snap_run), "--entity", "predator 1", "--out",
                     str(tmp_path / "p.png")]) == 0
    mappo = tmp_path / "mappo"
    train(Run(fast_cfg("mappo"), 1, 2 * SPI, str(mappo)), progress=False, evaluate=False)
    assert cli.main(["density", str(mappo)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no buffer snapshots" in err and len(err.splitlines()) == 1


def test_hide_and_seek_places_its_entities():
    import jax

    env = make("hide-and-seek")
    names = env.entity_names()
    assert names == ("hider 0", "hider 1", "seeker 0", "box 0", "ramp 0")
    pos = np.asarray(env.entity_positions(env.sample_initial_state(jax.random.PRNGKey(0))))
    lo, hi = env.arena_bounds()
    assert pos.shape == (5, 2) and (pos > lo).all() and (pos < hi).all()
