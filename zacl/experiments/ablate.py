"""The paper's ablation families (Figs. 6, 7, 8, 10), each a :func:`zacl.experiments.compare`
of ZACL variants, and whether the paper's ordering holds.

``ablate(out, family, env, ...)`` trains every variant of ``family`` with the same seeds
and budget, measures the exploitability of the frozen team by several strong best
responses at ``points`` budgets (all of :mod:`zacl.experiments.compare`, resumable the same
way), and writes, besides compare's files,

- ``OUT/ablate.json``: the family, its variants and per claim of the paper (e.g. "variance
  above td") the difference of the strongest-BR exploitability at the last point, its 95%
  bootstrap interval, Welch's p and the verdict ("tied" when the two variants' 95%
  intervals overlap, ``stats.verdict``);
- ``OUT/ablate.md``: the same as a table, under compare's report;
- ``OUT/ablate.png``: exploitability along training, mean and 95% band per variant.

Lower exploitability is better: "A above B" in the paper's figures (higher reward of the
trained team) reads here as A's best responses gaining less.
"""

from __future__ import annotations

import json
import os
import shutil

from zacl.experiments.compare import collect, compare, parse_method
from zacl.experiments.responses import DEFAULT_BR_MAX_MULT
from zacl.experiments.stats import p_text

#: family -> (paper figure, variants as ``NAME=zacl,key=value`` specs, the paper's claims
#: as (better, worse) pairs; ``("a", "b", "at least")``: a at least as good as b)
FAMILIES = {
    "metric": ("Fig. 6", ["variance=zacl", "td=zacl,score=td", "gae=zacl,score=gae"],
               [("variance", "td"), ("variance", "gae")]),
    "sampler": ("Fig. 7", ["buffer=zacl", "gmm=zacl,sampler=gmm",
                           "goalgan=zacl,sampler=goalgan", "uniform=zacl,sampler=uniform"],
                [("buffer", "gmm"), ("buffer", "goalgan"), ("buffer", "uniform"),
                 ("gmm", "uniform"), ("goalgan", "uniform")]),
    "rescore": ("Fig. 8", ["latest=zacl", "running_average=zacl,rescore=running_average",
                           "stale=zacl,rescore=stale"],
                [("latest", "stale"), ("running_average", "stale")]),
    "p_exp": ("Fig. 10", ["p0_1=zacl,p_exp=0.1", "p0_7=zacl", "p0_9=zacl,p_exp=0.9"],
              [("p0_7", "p0_9", "at least"), ("p0_7", "p0_1"), ("p0_9", "p0_1")]),
}
ABLATE_FILE = "ablate.json"


def claims(family: str, result: dict) -> list[dict]:
    """Per claim of the paper about ``family``: what compare's ``result`` says at the last
    point where both variants have been measured."""
    out = []
    for claim in FAMILIES[family][2]:
        better, worse = claim[:2]
        at_least = len(claim) > 2
        pairs = [p for p in result["pairs"] if {p["a"], p["b"]} == {better, worse}]
        if not pairs:
            out.append({"claim": _text(claim), "status": "not measured yet"})
            continue
        p = max(pairs, key=lambda q: q["steps"])
        sign = 1.0 if p["a"] == better else -1.0  # as better - worse
        lo, hi = sorted(sign * x for x in p["diff_ci"])
        diff = sign * p["diff"]
        # the verdict decides (stats.verdict: tied when the two intervals overlap)
        if p["verdict"] == f"{better} better":
            status = "holds"
        elif p["verdict"] == f"{worse} better":
            status = "reversed"
        else:
            status = "holds (tied)" if at_least else "tied"
        out.append({"claim": _text(claim), "steps": p["steps"], "diff": diff,
                    "diff_ci": [lo, hi], "welch_p": p.get("welch_p"),
                    "verdict": p["verdict"], "status": status})
    return out


def _text(claim) -> str:
    return f"{claim[0]} at least as good as {claim[1]}" if len(claim) > 2 else \
        f"{claim[0]} above {claim[1]}"


def report(out: str, family: str) -> dict:
    """Write ``ablate.json``, ``ablate.md`` and ``ablate.png`` from what ``out`` holds."""
    result = collect(out)
    fig, variants, _ = FAMILIES[family]
    rec = {"family": family, "figure": fig, "variants": [parse_method(v)[0] for v in variants],
           "claims": claims(family, result)}
    tmp = os.path.join(out, ABLATE_FILE + ".tmp")
    with open(tmp, "w") as f:
        json.dump(rec, f, indent=2)
    os.replace(tmp, os.path.join(out, ABLATE_FILE))
    lines = [f"# Ablation `{family}` (paper {fig}) on {result['spec']['env']}", "",
             "Exploitability of the frozen team (strongest of the best responses; lower is "
             "better) at the last measured point. A claim holds when the two variants' 95% "
             "bootstrap intervals lie apart with the better one lower, is reversed when "
             "they lie apart the other way, and is tied when they overlap. The difference "
             "(better - worse), its interval and Welch's p are given beside it.", "",
             "| paper's claim | env steps | difference | 95% CI | Welch p | status |",
             "|---|---|---|---|---|---|"]
    for c in rec["claims"]:
        if "steps" not in c:
            lines.append(f"| {c['claim']} | - | - | - | - | {c['status']} |")
        else:
            lines.append(f"| {c['claim']} | {c['steps']:,} | {c['diff']:.1f} | "
                         f"[{c['diff_ci'][0]:.1f}, {c['diff_ci'][1]:.1f}] | "
                         f"{p_text(c.get('welch_p'))} | {c['status']} |")
    with open(os.path.join(out, "compare.md")) as f:
        lines += ["", f.read()]
    with open(os.path.join(out, "ablate.md"), "w") as f:
        f.write("\n".join(lines))
    if os.path.isfile(os.path.join(out, "compare.png")):
        shutil.copyfile(os.path.join(out, "compare.png"), os.path.join(out, "ablate.png"))
    return rec


def ablate(out: str, family: str, env: str = "predator-prey", steps: int = 2_000_000,
           seeds: int = 3, points: int = 3, br_mult: float = 2.0, br_seeds: int = 3,
           team: str = "prey", overrides=(), br_overrides=(), progress: bool = True,
           log=print, start: str | None = None,
           br_max_mult: float = DEFAULT_BR_MAX_MULT) -> dict:
    """Run (or resume) the ``family`` ablation in ``out``; see the module docstring.
    ``start``: a run directory every variant starts from (``--from``; the paper runs its
    hide-and-seek ablations from a checkpoint after fort-building)."""
    if family not in FAMILIES:
        from zacl.config import ConfigError

        raise ConfigError("FAMILY", f"unknown ablation family {family!r} (choose from "
                          f"{', '.join(FAMILIES)})")
    compare(out, env, FAMILIES[family][1], steps=steps, seeds=seeds, points=points,
            br_mult=br_mult, br_seeds=br_seeds, team=team, overrides=overrides,
            br_overrides=br_overrides, progress=progress, log=log,
            after_round=lambda: report(out, family), start=start, br_max_mult=br_max_mult)
    return report(out, family)


def format_report(out: str) -> str:
    with open(os.path.join(out, "ablate.md")) as f:
        return f.read()


__all__ = ["FAMILIES", "ablate", "claims", "format_report", "report"]
