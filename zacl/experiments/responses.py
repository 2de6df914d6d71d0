"""Best responses against frozen teams, and their summary: shared by compare, ablate, table1.

Every comparison in zacl measures a frozen team the same way: ``R`` independent best
responses (MAPPO, seeds ``seed + 100000 + r * 1000``) each evaluated per training seed, and
per training seed the strongest of them counts (exploitability is a maximum over
responses; a weak one only bounds it from below). :func:`best_response` trains, resumes or
reads one of them; :func:`strongest` summarises several; :func:`difference` compares two
methods' strongest-response figures over training seeds.
"""

from __future__ import annotations

import json
import os
import shutil

import numpy as np

from zacl.experiments.stats import bootstrap_ci, bootstrap_diff_ci, verdict

BR_SEED_OFFSET = 100_000
BR_SEED_STRIDE = 1000  # best response r of a run uses seed  cfg.seed + offset + r * stride
#: a file next to an ``exploit.json`` copied back from an archive of results
#: (``benchmarks/keep_results.py``): the record is checked against its snapshot once there
RESTORED_FILE = "restored"


def br_seed(run_seed: int, r: int) -> int:
    """The seed of best response ``r`` against a run trained with seed ``run_seed``."""
    return run_seed + BR_SEED_OFFSET + r * BR_SEED_STRIDE


def best_response(frozen_dir: str, team: str, steps: int, out: str, seed: int,
                  policy: str = "auto", overrides=(), progress: bool = True, log=print,
                  what: str = "") -> dict:
    """One best response to ``team`` of the run in ``frozen_dir``, in ``out``: read when
    finished, continued from its checkpoint when interrupted, else trained from scratch (a
    directory killed before its first checkpoint is started again). ``what`` is logged
    before any training. A finished record restored from an archive (:data:`RESTORED_FILE`)
    is kept when ``frozen_dir`` holds no checkpoint, or one whose frozen policies have the
    record's digest; otherwise it is trained again."""
    from zacl.evaluation.exploit import EXPLOIT_FILE, exploit

    path = os.path.join(out, EXPLOIT_FILE)
    if os.path.isfile(path):
        with open(path) as f:
            rec = json.load(f)
        marker = os.path.join(out, RESTORED_FILE)
        if not os.path.isfile(marker) or not os.path.isfile(
                os.path.join(frozen_dir, "checkpoint.npz")):
            return rec
        # restored from an archive next to a snapshot trained again here: keep the record
        # only if it faced these very policies
        from zacl.evaluation.exploit import run_frozen_digest

        if rec.get("frozen_sha256") == run_frozen_digest(frozen_dir, team, policy):
            os.unlink(marker)
            return rec
        log(f"{out}: the restored best response faced other frozen policies than "
            f"{frozen_dir} holds (training is not bit-identical here); training it again")
        shutil.rmtree(out)
    if os.path.isdir(out) and not os.path.isfile(os.path.join(out, "checkpoint.npz")):
        shutil.rmtree(out)  # killed before its first checkpoint: start again
    if what:
        log(what)
    return exploit(frozen_dir, team, steps, out, policy=policy,
                   overrides=[f"seed={seed}", *overrides], progress=progress, log=log,
                   resume=True)


def strongest(brs: list[dict]) -> dict:
    """Summary of best responses to one frozen policy (each an ``exploit.json`` record):
    per training seed the strongest response (``max_br``) and the mean one (``mean_br``),
    their means over training seeds with 95% bootstrap intervals, how many responses were
    still improving, and the mean gap between the strongest and the weakest."""
    per = np.array([b["per_seed"] for b in brs])  # (BR seeds, training seeds)
    top, mean_br = per.max(axis=0), per.mean(axis=0)
    return {
        "br_steps": int(brs[0]["br_steps"]), "br_seeds_done": len(brs),
        "frozen_policy": brs[0].get("frozen_policy", ""), "per_br_seed": per.tolist(),
        "max_br": top.tolist(), "mean_br": mean_br.tolist(),
        "max_mean": float(top.mean()), "max_ci": list(bootstrap_ci(top)),
        "max_std": float(top.std()),
        "mean_mean": float(mean_br.mean()), "mean_ci": list(bootstrap_ci(mean_br)),
        "still_improving": sum(bool(b["still_improving"]) for b in brs),
        "br_spread": float(np.mean(top - per.min(axis=0))),
    }


def difference(a, b, names: tuple[str, str]) -> dict | None:
    """``mean(a) - mean(b)`` of two methods' per-training-seed figures, its 95% bootstrap
    interval and the verdict ("tied" when it holds 0); None with fewer than 2 seeds a side."""
    if len(a) < 2 or len(b) < 2:
        return None
    return {"diff": float(np.mean(a) - np.mean(b)), "diff_ci": list(bootstrap_diff_ci(a, b)),
            "verdict": verdict(a, b, names)}


__all__ = ["BR_SEED_OFFSET", "BR_SEED_STRIDE", "RESTORED_FILE", "best_response", "br_seed",
           "difference", "strongest"]
