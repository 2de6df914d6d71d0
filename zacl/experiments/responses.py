"""Best responses against frozen teams, and their summary: shared by compare, ablate, table1.

Every comparison in zacl measures a frozen team the same way: ``R`` independent best
responses (MAPPO, seeds ``seed + 100000 + r * 1000``) each evaluated per training seed, and
per training seed the strongest of them counts (exploitability is a maximum over
responses; a weak one only bounds it from below). :func:`best_response` trains, resumes or
reads one of them; :func:`strongest` summarises several; :func:`difference` compares two
methods' strongest-response figures over training seeds.

A response trained on to a larger budget keeps its earlier records
(``exploit-STEPS.json``), and per training seed its best evaluation over its budgets
counts (:func:`with_earlier`): every evaluation is a lower bound on the exploitability, and
training on can make a response worse (FSP's ``br-mixture-1`` at the paper's budget went
from 369.3 to 247.6 against training seed 0 between 30M and 60M steps). Like the maximum
over responses, the maximum over budgets is of evaluations of 1000 episodes each, so it is
biased up by their noise (a few units of return here); cross-play's fresh re-evaluation
(:mod:`zacl.experiments.crossplay`) is of the final budget only, whose checkpoint is kept.
"""

from __future__ import annotations

import json
import os
import shutil

import numpy as np

from zacl.experiments.stats import bootstrap_ci, bootstrap_diff_ci, verdict, welch_p

BR_SEED_OFFSET = 100_000
BR_SEED_STRIDE = 1000  # best response r of a run uses seed  cfg.seed + offset + r * stride
#: how far a still-improving best response trains on by default, as a multiple of the frozen
#: run's training steps (``--br-max-mult``; benchmarks/br_tuning.py)
DEFAULT_BR_MAX_MULT = 4.0
#: a file next to an ``exploit.json`` copied back from an archive of results
#: (``benchmarks/keep_results.py``): the record is checked against its snapshot once there
RESTORED_FILE = "restored"


def br_seed(run_seed: int, r: int) -> int:
    """The seed of best response ``r`` against a run trained with seed ``run_seed``."""
    return run_seed + BR_SEED_OFFSET + r * BR_SEED_STRIDE


def best_response(frozen_dir: str, team: str, steps: int, out: str, seed: int,
                  policy: str = "auto", overrides=(), progress: bool = True, log=print,
                  what: str = "", max_steps: int | None = None) -> dict:
    """One best response to ``team`` of the run in ``frozen_dir``, in ``out``: read when
    finished, continued from its checkpoint when interrupted, else trained from scratch (a
    directory killed before its first checkpoint is started again). ``what`` is logged
    before any training.

    ``max_steps`` (> ``steps``): a response still improving at the end of its ``steps``
    (``exploit.json``'s ``still_improving``) is trained on from its checkpoint, its budget
    doubled each time, until it stops improving or reaches ``max_steps``; training on is
    exact, so the result is the response trained to its final budget in one go.

    A finished response counts only if it was trained with the config :func:`exploit` would
    use now (the env's best-response defaults may have changed since): otherwise it is
    moved to ``superseded-br-*`` beside ``out`` and trained again. A record restored from an
    archive (:data:`RESTORED_FILE`) is kept when ``frozen_dir`` holds no checkpoint, or one
    whose frozen policies have the record's digest; otherwise it is trained again."""
    from zacl.evaluation.exploit import exploit

    over = [f"seed={seed}", *overrides]
    cap = max(steps, max_steps or steps)
    rec = _kept(frozen_dir, team, out, policy, over, log)
    while True:
        ckpt = os.path.isfile(os.path.join(out, "checkpoint.npz"))
        if rec is None:
            if os.path.isdir(out) and not ckpt:
                _clear(out)  # killed before its first checkpoint: start again
            target = steps
            if what:
                log(what)
        else:
            done = int(rec["br_steps"])
            if settled(rec, steps, cap) or not os.path.isfile(
                    os.path.join(frozen_dir, "checkpoint.npz")):
                return with_earlier(rec, out)  # (no snapshot: it cannot be trained on here)
            target = steps if done < steps else min(cap, 2 * done)
            if not ckpt:  # a record kept without its checkpoint: train it from the start,
                _clear(out, done)  # the record kept as an earlier one
            log(f"{out}: " + (f"trained for {done:,} steps, {steps:,} asked" if done < steps
                              else f"still improving after {done:,} steps") +
                f"; training on to {target:,}")
        rec = exploit(frozen_dir, team, target, out, policy=policy, overrides=over,
                      progress=progress, log=log, resume=True)


def _clear(out: str, done: int | None = None) -> None:
    """Empty the best-response directory ``out`` for training from the start, keeping its
    earlier records, and its record (of ``done`` steps) as one of them."""
    from zacl.evaluation.exploit import EARLIER_FILE, EARLIER_RE, EXPLOIT_FILE

    if done is not None:
        os.replace(os.path.join(out, EXPLOIT_FILE),
                   os.path.join(out, EARLIER_FILE.format(steps=done)))
    for n in os.listdir(out):
        if not EARLIER_RE.fullmatch(n):
            path = os.path.join(out, n)
            shutil.rmtree(path) if os.path.isdir(path) else os.unlink(path)


def earlier_records(out: str) -> list[dict]:
    """The records the best response in ``out`` had at smaller budgets (its
    ``exploit-STEPS.json``), fewest steps first."""
    from zacl.evaluation.exploit import EARLIER_RE

    if not os.path.isdir(out):
        return []
    found = sorted((int(m.group(1)), n) for n in os.listdir(out)
                   if (m := EARLIER_RE.fullmatch(n)))
    recs = []
    for _, n in found:
        with open(os.path.join(out, n)) as f:
            recs.append(json.load(f))
    return recs


def with_earlier(rec: dict, out: str) -> dict:
    """``rec``, the record of the best response in ``out``, with per training seed its best
    evaluation over every budget it was trained to (``per_seed``; see the module
    docstring). Also ``final_per_seed`` (the record's own figures) and ``per_seed_steps``
    (the budget each figure is from; the final one on a tie). Only earlier records against
    the same frozen policies (``frozen_sha256``), settings (``config``) and training seeds
    count."""
    rec = {**rec, "per_seed": list(rec.get("final_per_seed", rec["per_seed"]))}  # (idempotent)
    steps = int(rec["br_steps"])
    earlier = [r for r in earlier_records(out) if int(r["br_steps"]) < steps
               and r.get("frozen_sha256") == rec.get("frozen_sha256")
               and r.get("config") == rec.get("config")
               and len(r["per_seed"]) == len(rec["per_seed"])]
    recs = [rec, *reversed(earlier)]  # newest first: argmax keeps the final one on a tie
    per = np.array([r["per_seed"] for r in recs], np.float64)
    k = per.argmax(axis=0)
    return {**rec, "per_seed": per.max(axis=0).tolist(),
            "final_per_seed": list(rec["per_seed"]),
            "per_seed_steps": [int(recs[i]["br_steps"]) for i in k]}


def load_record(out: str) -> dict:
    """The record of the finished best response in ``out`` with its earlier budgets'
    evaluations (:func:`with_earlier`)."""
    from zacl.evaluation.exploit import EXPLOIT_FILE

    with open(os.path.join(out, EXPLOIT_FILE)) as f:
        return with_earlier(json.load(f), out)


def trained_on_text(spec: dict) -> str:
    """The reports' words for training on (``spec``: a comparison's or table's options with
    ``br_mult`` and ``br_max_mult``), or "" when it is off."""
    m = spec.get("br_max_mult")
    return "" if m is None or m <= spec["br_mult"] else \
        f", trained on while still improving, budget doubled each time, up to {m:g}x"


def settled(rec: dict, steps: int, max_steps: int | None = None) -> bool:
    """Whether a finished record needs no more training: it has ``steps`` and either stopped
    improving or reached ``max_steps``."""
    done = int(rec["br_steps"])
    return done >= steps and (not rec["still_improving"] or done >= max(steps, max_steps or 0))


def saved_config(out: str) -> dict | None:
    """The config a best response in ``out`` was trained with (its record's, else its
    ``config.json``'s), or None when neither says."""
    from zacl.evaluation.exploit import EXPLOIT_FILE
    from zacl.train import CONFIG_FILE

    for name, key in ((EXPLOIT_FILE, "config"), (CONFIG_FILE, "config")):
        path = os.path.join(out, name)
        if os.path.isfile(path):
            with open(path) as f:
                cfg = json.load(f).get(key)
            if cfg is not None:
                return cfg
    return None


def supersede_stale(frozen_dir: str, team: str, out: str, policy: str = "auto",
                    overrides=(), log=print) -> bool:
    """Move the best response in ``out`` (finished or not) to ``superseded-br-*`` beside it
    when it was trained with other settings than :func:`zacl.evaluation.exploit.exploit`
    would use against ``frozen_dir`` now (``overrides`` as :func:`best_response` passes
    them, the seed included), or says nothing of its settings; True when it did."""
    from zacl.config import TrainConfig, same_settings
    from zacl.evaluation.exploit import EXPLOIT_FILE, planned_br_config

    saved = saved_config(out)
    if saved is None and not os.path.isfile(os.path.join(out, EXPLOIT_FILE)):
        return False  # nothing trained there yet
    want = planned_br_config(frozen_dir, team, policy, list(overrides))
    have = None if saved is None else TrainConfig.from_dict(saved)
    if have is not None and same_settings(have, want):
        return False  # (a run made before a default changed keeps its setting)
    why = "no record of its settings" if have is None else "other settings: " + ", ".join(
        f"{k}={getattr(have, k)!r} (now {getattr(want, k)!r})"
        for k in TrainConfig.__dataclass_fields__ if getattr(have, k) != getattr(want, k))
    from zacl.rundir import RunLock
    from zacl.train import RunDirError

    old = os.path.join(os.path.dirname(out), "superseded-" + os.path.basename(out))
    try:
        with RunLock(out):  # two comparisons sharing a directory may both get here
            if saved_config(out) != saved or (saved is None and not os.path.isfile(
                    os.path.join(out, EXPLOIT_FILE))):
                return True  # the other one moved it meanwhile
            shutil.rmtree(old, ignore_errors=True)
            os.replace(out, old)
    except RunDirError:
        return False  # another process holds it: that one decides
    log(f"{out}: trained with {why}; moved to {old}, training it again")
    return True


def _kept(frozen_dir: str, team: str, out: str, policy: str, overrides: list[str],
          log) -> dict | None:
    """The finished record in ``out`` if it still counts (see :func:`best_response`), else
    None, with ``out`` cleared or moved aside as needed."""
    from zacl.evaluation.exploit import EXPLOIT_FILE, run_frozen_digest
    from zacl.train import CONFIG_FILE

    path = os.path.join(out, EXPLOIT_FILE)
    if not os.path.isdir(out):
        return None
    rec = None
    if os.path.isfile(path):
        with open(path) as f:
            rec = json.load(f)
    if not os.path.isfile(os.path.join(frozen_dir, CONFIG_FILE)):
        return rec  # the snapshot is not here (results restored from an archive): as kept
    if supersede_stale(frozen_dir, team, out, policy, overrides, log) or rec is None:
        return None
    marker = os.path.join(out, RESTORED_FILE)
    if not os.path.isfile(marker) or not os.path.isfile(
            os.path.join(frozen_dir, "checkpoint.npz")):
        return rec
    # restored from an archive next to a snapshot trained again here: keep the record only
    # if it faced these very policies
    if rec.get("frozen_sha256") == run_frozen_digest(frozen_dir, team, policy):
        os.unlink(marker)
        return rec
    log(f"{out}: the restored best response faced other frozen policies than {frozen_dir} "
        "holds (training is not bit-identical here); training it again")
    shutil.rmtree(out)
    return None


def strongest(brs: list[dict]) -> dict:
    """Summary of best responses to one frozen policy (each an ``exploit.json`` record):
    per training seed the strongest response (``max_br``) and the mean one (``mean_br``),
    their means over training seeds with 95% bootstrap intervals, how many responses were
    still improving, the mean gap between the strongest and the weakest, and for how many
    training seeds the strongest figure is from an earlier budget than its response's last
    (``from_earlier``, :func:`with_earlier`)."""
    per = np.array([b["per_seed"] for b in brs])  # (BR seeds, training seeds)
    top, mean_br = per.max(axis=0), per.mean(axis=0)
    return {
        "br_steps": max(int(b["br_steps"]) for b in brs),
        "br_steps_min": min(int(b["br_steps"]) for b in brs), "br_seeds_done": len(brs),
        "frozen_policy": brs[0].get("frozen_policy", ""), "per_br_seed": per.tolist(),
        "max_br": top.tolist(), "mean_br": mean_br.tolist(),
        "max_mean": float(top.mean()), "max_ci": list(bootstrap_ci(top)),
        "max_std": float(top.std()),
        "mean_mean": float(mean_br.mean()), "mean_ci": list(bootstrap_ci(mean_br)),
        "still_improving": sum(bool(b["still_improving"]) for b in brs),
        "br_spread": float(np.mean(top - per.min(axis=0))),
        "from_earlier": sum(_from_earlier(brs[k], s) for s, k in enumerate(per.argmax(axis=0))),
    }


def _from_earlier(rec: dict, s: int) -> bool:
    """Whether ``rec``'s figure against training seed ``s`` is from an earlier budget."""
    steps = rec.get("per_seed_steps")
    return steps is not None and int(steps[s]) < int(rec["br_steps"])


def difference(a, b, names: tuple[str, str]) -> dict | None:
    """``mean(a) - mean(b)`` of two methods' per-training-seed figures, its 95% bootstrap
    interval, Welch's p and the verdict ("tied" when the two means' 95% intervals
    overlap, ``stats.verdict``); None with fewer than 2 seeds a side."""
    if len(a) < 2 or len(b) < 2:
        return None
    return {"diff": float(np.mean(a) - np.mean(b)), "diff_ci": list(bootstrap_diff_ci(a, b)),
            "welch_p": welch_p(a, b), "verdict": verdict(a, b, names)}


__all__ = ["BR_SEED_OFFSET", "BR_SEED_STRIDE", "DEFAULT_BR_MAX_MULT", "RESTORED_FILE",
           "best_response", "br_seed", "difference", "earlier_records", "load_record",
           "saved_config", "settled", "strongest", "supersede_stale", "trained_on_text",
           "with_earlier"]
