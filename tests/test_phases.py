"""The hide-and-seek phase detector on hand-built log records."""

import pytest

from zacl.evaluation.phases import PHASES, PhaseDetector


def _rec(step, hider, prep_move=0.0, sealed=0.0, seen_high=0.0, ramp_move=0.0, locked=0.0):
    return {"env_steps": step, "hider_return": hider, "seeker_return": -hider,
            "ep/box_max_move_prep": prep_move, "ep/ramp_max_move_prep": ramp_move,
            "ep/door_sealed_prep": sealed, "ep/seen_from_height": seen_high,
            "ep/ramp_locked_by_hiders_prep": locked}


def _feed(det, recs):
    return [det.update(r) for r in recs]


def test_the_four_phases_in_order_with_their_steps():
    det = PhaseDetector(window=2)
    recs = ([_rec(s, -20) for s in (1, 2, 3)]  # seekers win, objects idle
            + [_rec(s, 30, prep_move=2.0, sealed=0.9) for s in (4, 5, 6)]  # fort
            + [_rec(s, -10, prep_move=2.0, sealed=0.9, seen_high=0.6) for s in (7, 8, 9)]
            + [_rec(s, 25, prep_move=2.0, sealed=0.9, ramp_move=1.5, locked=0.8)
               for s in (10, 11, 12)])
    out = _feed(det, recs)
    # window 2: a phase is marked when the two-record average first meets its condition
    assert [o["phase/current"] for o in out] == [0, 1, 1, 1, 2, 2, 3, 3, 3, 4, 4, 4]
    assert det.reached == {"running_and_chasing": 2, "fort_building": 5, "ramp_use": 7,
                           "ramp_defense": 10}
    assert out[-1]["phase/ramp_use_step"] == 7 and len(PHASES) == 4


def test_no_phase_skips_the_one_before():
    det = PhaseDetector(window=2)
    # doors sealed and hiders winning from the start: not running-and-chasing first
    out = _feed(det, [_rec(s, 30, prep_move=2.0, sealed=1.0) for s in range(1, 6)])
    assert out[-1]["phase/current"] == 0 and det.reached == {}


def test_ramp_use_needs_the_seeker_return_to_rise_again():
    det = PhaseDetector(window=1)
    _feed(det, [_rec(1, -20), _rec(2, -20), _rec(3, 30, 2.0, 0.9), _rec(4, 30, 2.0, 0.9)])
    assert det.current == 2
    # seen from height, but the seeker keeps losing as much as before
    _feed(det, [_rec(s, 30, 2.0, 0.9, seen_high=0.8) for s in (5, 6, 7)])
    assert det.current == 2


def test_phase_input_reads_the_evaluation_episodes():
    from zacl.train import _phase_input

    rec = {"env_steps": 10, "hider_return": 5.0, "ep/seen_frac": 0.1,
           "eval/hider_return": -3.0, "eval/ep/seen_frac": 0.9}
    assert _phase_input(rec, False) is rec
    assert _phase_input(rec, True) == {"env_steps": 10, "hider_return": -3.0,
                                       "ep/seen_frac": 0.9}
    old = {"env_steps": 5, "hider_return": 1.0}  # logged before the option was on
    assert _phase_input(old, True) is old


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_training_logs_phases_from_default_distribution_episodes(tmp_path):
    """A tiny ZACL run on hide-and-seek with ``phase_eval_episodes``: every log record
    carries the evaluation episodes' statistics (from rho_0, whatever the curriculum
    plays), and the phase detector reads those."""
    import json

    from zacl.config import TrainConfig, apply_overrides
    from zacl.train import Run, train

    cfg = apply_overrides(TrainConfig.for_env("hide-and-seek", "zacl"), [
        "network=mlp", "hidden=16", "num_envs=4", "minibatches=1", "epochs=1",
        "iters_per_call=1", "phase_eval_episodes=6", "capacity=64"])
    run = Run(cfg, 2, 2 * 4 * 80, str(tmp_path / "hns"))
    train(run, progress=False, evaluate=False, log=lambda *a: None)
    recs = [json.loads(x) for x in open(run.path("metrics.jsonl"))]
    assert len(recs) == 2
    for rec in recs:
        h, s = rec["eval/hider_return"], rec["eval/seeker_return"]
        live = (run.env.horizon - run.env.prep_steps) * run.env.cfg.reward_scale
        assert h == -s and abs(h) <= live  # zero-sum; nothing during preparation
        assert 0.0 <= rec["eval/ep/seen_frac"] <= 1.0
        assert 0.0 <= rec["eval/ep/door_sealed_prep"] <= 1.0
        assert rec["eval/ep/seeker_max_height"] >= 0.0
        assert "phase/current" in rec
        per = rec["per_seed"]["eval/hider_return"]  # per seed too, their mean is the record's
        assert len(per) == 2 and abs(sum(per) / 2 - h) < 1e-6
    # its own episodes, not the training episodes' numbers
    assert any(rec["eval/ep/seen_frac"] != rec["ep/seen_frac"] for rec in recs)


@pytest.mark.slow  # out of CI for its 20-minute budget; run with -m slow
def test_ramp_use_logs_success_from_default_distribution(tmp_path):
    """Evaluation episodes run for any env with ``phase_eval_episodes > 0``: on Ramp-Use
    (no phase detector) the log carries ``eval/ep/success``, the success rate from rho_0,
    which a curriculum's training success rate is not."""
    import json

    from zacl.config import TrainConfig, apply_overrides
    from zacl.train import Run, train

    cfg = apply_overrides(TrainConfig.for_env("hide-and-seek-ramp-use", "zacl"), [
        "network=mlp", "hidden=16", "num_envs=4", "minibatches=1", "epochs=1",
        "iters_per_call=1", "phase_eval_episodes=5", "capacity=64"])
    assert TrainConfig.for_env("hide-and-seek-ramp-use", "zacl").phase_eval_episodes == 64
    run = Run(cfg, 1, 2 * 4 * 60, str(tmp_path / "ramp"))
    train(run, progress=False, evaluate=False, log=lambda *a: None)
    recs = [json.loads(x) for x in open(run.path("metrics.jsonl"))]
    assert len(recs) == 2
    for rec in recs:
        succ = rec["eval/ep/success"]
        assert succ * 5 == round(succ * 5) and 0.0 <= succ <= 1.0  # a fraction of 5 episodes
        seeker = rec["eval/seeker_return"]
        assert (seeker > 0) == (succ > 0)  # the seeker scores only on steps it sees
        assert not any(k.startswith("phase/") for k in rec)
