"""Keep the results of long comparisons in the repository, and put them back on a new machine.

The long experiments (``benchmarks/ablations.sh``, ``benchmarks/sweeps.sh``) run for more
hours than one session has, in run directories outside the repository (``/work/runs``),
and a session may be handed a new machine on which those directories are gone. What took
the time is the best responses (over 90% of a comparison's steps); the training runs are
cheap to redo and deterministic. So this keeps, per comparison, only the small text files
that carry its results:

- its reports (the top-level ``*.json``, ``*.md`` and ``*.png``);
- every finished best response's record (``METHOD/at-STEPS/br-R/exploit.json``;
  ``zacl table1``'s ``METHOD/br-POLICY-R/exploit.json``), with its records at earlier
  budgets when it was trained on (``exploit-STEPS.json`` beside it);
- per method, the training curve of its last snapshot (``METHOD/at-STEPS/metrics.jsonl``;
  ``zacl table1``'s ``METHOD/metrics.jsonl``);
- for ``zacl table1`` only, what every training run and best response needs to resume or
  to count as finished (``config.json``, ``checkpoint.npz``, ``metrics.jsonl``,
  ``summary.json`` of ``METHOD/`` and ``METHOD/br-POLICY-R/``, once it has a checkpoint).
  At the paper's budget training is hours of both cores and a best response half an
  hour (PSRO-3x's nearly two), so a new machine continues every run where the last one
  stopped instead of training it again (a few MB per run; see results/README.md).

``save`` first renders each comparison's reports again from its best-response records with
this checkout's code (the long experiments run from a fixed older checkout, whose reports
may follow an older rule: ``zacl ablate``'s verdicts took the overlap rule on 2026-12-17;
``--no-render`` copies them as they are), then copies them from RUNS into ``results/``
(commit that folder); ``restore`` copies
them back into RUNS where nothing is there yet, never overwriting, and marks every
restored record. Running the comparison again then skips the methods whose best
responses are all there, and trains the others again; a restored record is kept only when
the snapshot trained again here has the very frozen policies its best response faced
(``exploit.json``'s ``frozen_sha256``), else it is trained again
(:func:`zacl.experiments.responses.best_response`).

    python benchmarks/keep_results.py save [--runs /work/runs] [--into results] [--no-render]
    python benchmarks/keep_results.py restore [--runs /work/runs] [--into results]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys

from zacl.evaluation.exploit import EARLIER_RE, EXPLOIT_FILE
from zacl.experiments.responses import RESTORED_FILE
from zacl.train import CKPT_FILE, CONFIG_FILE, METRICS_FILE, SUMMARY_FILE

REPORT_EXT = (".json", ".md", ".png")
TABLE1_FILE = "table1.json"
#: what a ``zacl table1`` run or best response needs to resume (or to count as finished)
RUN_STATE_FILES = (CONFIG_FILE, SUMMARY_FILE, CKPT_FILE, METRICS_FILE)  # in copy order
#: the files of a table1 run directory that the kept copy mirrors (see :func:`save`)
MIRRORED = (EXPLOIT_FILE, *RUN_STATE_FILES)


def kept_files(comparison: str) -> list[str]:
    """The paths, relative to ``comparison``, that :func:`save` keeps."""
    out = [n for n in sorted(os.listdir(comparison))
           if n.endswith(REPORT_EXT) and os.path.isfile(os.path.join(comparison, n))]
    table = _is_table1(comparison)
    for method in sorted(os.listdir(comparison)):
        mdir = os.path.join(comparison, method)
        if not os.path.isdir(mdir):
            continue
        if table:
            # table1's layout: METHOD/ (the training run) and METHOD/br-POLICY-R/ (its best
            # responses). A link is benchmarks/table1.sh's merged table pointing into a
            # lane's directory, which keeps that run itself.
            if os.path.islink(mdir):
                continue
            for br in sorted(os.listdir(mdir)):
                if br.startswith("br-") and os.path.isdir(os.path.join(mdir, br)):
                    out += _run_files(comparison, os.path.join(method, br))
            out += _run_files(comparison, method)
            continue
        snaps = sorted((int(d[3:]), d) for d in os.listdir(mdir)
                       if d.startswith("at-") and d[3:].isdigit())
        for _, d in snaps:
            for br in sorted(os.listdir(os.path.join(mdir, d))):
                path = os.path.join(mdir, d, br, EXPLOIT_FILE)
                if br.startswith("br-") and os.path.isfile(path) and _with_settings(path):
                    out += [os.path.join(method, d, br, n)
                            for n in (*_earlier(os.path.dirname(path)), EXPLOIT_FILE)]
        with_curve = [d for _, d in snaps if os.path.isfile(os.path.join(mdir, d,
                                                                         "metrics.jsonl"))]
        if with_curve:
            out.append(os.path.join(method, with_curve[-1], "metrics.jsonl"))
    return out


def _run_files(comparison: str, rel: str) -> list[str]:
    """What :func:`save` keeps of the ``zacl table1`` run (or best response) in
    ``comparison/rel``, relative to ``comparison``, in the order to copy it: its record
    (``exploit.json``), and once it has a checkpoint what it needs to resume or to count as
    finished (config, summary, checkpoint, curve). Kept for ``zacl table1`` only, where
    training at the paper's budget is hours of work that a new machine would otherwise do
    again.

    The order makes a copy taken while the run writes consistent: a record or a summary
    is written after the final checkpoint, so copied before the checkpoint it never
    describes a later state than the copy has; the curve is copied after the checkpoint,
    so it is never behind it (a curve ahead of its checkpoint is cut back on resume)."""
    d = os.path.join(comparison, rel)
    out = []
    rec = os.path.join(d, EXPLOIT_FILE)
    if os.path.isfile(rec) and _with_settings(rec):
        out += [*_earlier(d), EXPLOIT_FILE]
    if os.path.isfile(os.path.join(d, CKPT_FILE)) and os.path.isfile(os.path.join(d,
                                                                                 CONFIG_FILE)):
        out += [n for n in RUN_STATE_FILES if os.path.isfile(os.path.join(d, n))]
    elif os.path.isfile(os.path.join(d, METRICS_FILE)):
        out.append(METRICS_FILE)
    return [os.path.join(rel, n) for n in out]


def _earlier(d: str) -> list[str]:
    """The names of the records at earlier budgets of the best response in ``d``."""
    return sorted(n for n in os.listdir(d) if EARLIER_RE.fullmatch(n))


def _with_settings(path: str) -> bool:
    """Whether a record says what it was trained with (made since 2026-12-17); older ones
    used superseded best-response settings and are not kept (``zacl compare`` moves them
    aside when it next runs)."""
    with open(path) as f:
        return "config" in json.load(f)


def _is_table1(path: str) -> bool:
    """Whether ``path`` is a ``zacl table1`` directory: its table is written after its first
    method's best responses, so before that one is known by its runs: every run directory
    in it (a subdirectory with a config.json) is named after a table1 method and trained
    with that method's algo (``benchmarks/hns_claim.py``'s ``zacl``, ``mappo``, ...
    directories are not a table)."""
    from zacl.experiments.table1 import METHODS

    if not os.path.isdir(path) or os.path.isfile(os.path.join(path, "compare-spec.json")):
        return False
    if os.path.isfile(os.path.join(path, TABLE1_FILE)):
        return True
    algo = {m[0]: m[2] for m in METHODS}
    runs = [n for n in os.listdir(path) if os.path.isfile(os.path.join(path, n, CONFIG_FILE))]
    if not runs:
        return False
    for n in runs:
        if n not in algo:
            return False
        try:
            with open(os.path.join(path, n, CONFIG_FILE)) as f:
                if json.load(f)["config"]["algo"] != algo[n]:
                    return False
        except (OSError, ValueError, KeyError, TypeError):
            return False
    return True


def comparisons(root: str) -> list[str]:
    """The comparison directories directly under ``root``: each has a compare-spec.json
    (``zacl compare``, ``zacl ablate``), or a table1.json or a method's run (``zacl
    table1``)."""
    if not os.path.isdir(root):
        return []
    return [n for n in sorted(os.listdir(root))
            if os.path.isfile(os.path.join(root, n, "compare-spec.json"))
            or _is_table1(os.path.join(root, n))]


def render(path: str, name: str) -> None:
    """Write the reports of the comparison in ``path`` again from its best-response records:
    ``ablate.md`` and the rest for an ablation family (``abl-FAMILY``), ``compare.md`` and
    the rest for any other comparison."""
    if _is_table1(path):
        return  # its report needs the whole run (zacl table1 writes it after every method)
    if name.startswith("abl-"):
        from zacl.experiments.ablate import FAMILIES, report

        if name[4:] in FAMILIES:
            report(path, name[4:])
            return
    from zacl.experiments.compare import collect

    collect(path)


#: ends in .tmp, so a run directory's own clean-up (zacl.rundir.clean_temp_files) removes one
#: a stopped restore left there
_TMP_SUFFIX = ".keep.tmp"


def _copy_atomic(src: str, dst: str) -> None:
    """Copy ``src`` to ``dst`` through a temporary file renamed over it, so a session
    stopped mid-copy leaves the old file or the new one, never half a checkpoint."""
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    tmp = dst + _TMP_SUFFIX
    shutil.copy2(src, tmp)
    os.replace(tmp, dst)


def save(runs: str, into: str, log=print, rerender: bool = True) -> int:
    """Copy what :func:`kept_files` names from every comparison in ``runs`` into ``into``.

    For a table1 the kept copy of each run directory that exists in ``runs`` mirrors it:
    a record or state file the run no longer has (its directory was cleared and trained
    again) is removed from the copy too, so a restore never mixes two runs. Directories
    gone from ``runs`` are left as kept (a fresh ``runs`` never empties ``into``)."""
    n = 0
    for name in comparisons(runs):
        src = os.path.join(runs, name)
        if rerender:
            render(src, name)
        files = kept_files(src)
        for rel in files:
            _copy_atomic(os.path.join(src, rel), os.path.join(into, name, rel))
        n += len(files)
        removed = _mirror(src, os.path.join(into, name), files) if _is_table1(src) else 0
        log(f"{name}: {len(files)} files kept in {os.path.join(into, name)}" +
            (f", {removed} stale ones removed" if removed else ""))
    return n


def _mirror(src: str, dst: str, files: list[str]) -> int:
    """Remove from ``dst`` the :data:`MIRRORED` files (and earlier records) of each run
    directory that ``src`` has (a subdirectory with a config.json) but ``files`` does not
    name; how many."""
    keep, removed = set(files), 0
    for top, _, names in os.walk(dst):
        rel_dir = os.path.relpath(top, dst)
        if rel_dir == "." or not os.path.isfile(os.path.join(src, rel_dir, CONFIG_FILE)):
            continue
        for f in names:
            if (f in MIRRORED or EARLIER_RE.fullmatch(f)) and \
                    os.path.join(rel_dir, f) not in keep:
                os.unlink(os.path.join(top, f))
                removed += 1
    return removed


def restore(runs: str, into: str, log=print) -> int:
    """Copy the kept files back into ``runs`` where they are missing, never overwriting.

    A run directory kept with its checkpoint is restored whole or not at all: not where
    ``runs`` already has a checkpoint for it (that run is live here, and newer; only the
    best response's earlier records it lacks are copied there), and with
    the checkpoint copied last, so a stopped restore leaves no checkpoint without the rest
    and the next restore completes it. Every restored record is marked
    (:data:`RESTORED_FILE`, written before the record) so that it is checked against the
    snapshot it will be used with."""
    n = 0
    for name in comparisons(into):
        src_root = os.path.join(into, name)
        done = 0
        for top, _, files in os.walk(src_root):
            rel_dir = os.path.relpath(top, src_root)
            dst_dir = os.path.normpath(os.path.join(runs, name, rel_dir))
            # live here: its own files are newer than the kept ones, but for its earlier
            # records, which it may lack (benchmarks/earlier_from_git.py put them back)
            live = CKPT_FILE in files and os.path.isfile(os.path.join(dst_dir, CKPT_FILE))
            for f in sorted(files, key=lambda f: f == CKPT_FILE):  # the checkpoint last
                if f.endswith(_TMP_SUFFIX) or (live and not EARLIER_RE.fullmatch(f)):
                    continue  # a copy a stopped save left behind, or a live run's file
                dst = os.path.join(dst_dir, f)
                if os.path.exists(dst):
                    continue
                if f == EXPLOIT_FILE:
                    os.makedirs(dst_dir, exist_ok=True)
                    open(os.path.join(dst_dir, RESTORED_FILE), "w").close()
                _copy_atomic(os.path.join(top, f), dst)
                done += 1
        if done:
            log(f"{name}: {done} files restored into {os.path.join(runs, name)}")
        n += done
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("action", choices=("save", "restore"))
    ap.add_argument("--runs", default="/work/runs", help="where the comparisons run")
    ap.add_argument("--into", default=os.path.join(os.path.dirname(os.path.dirname(
        os.path.abspath(__file__))), "results"), help="the kept copy (default: results/)")
    ap.add_argument("--no-render", action="store_true",
                    help="save: copy the reports as they are, without writing them again "
                    "from the best-response records first")
    a = ap.parse_args(argv)
    if a.action == "save":
        save(a.runs, a.into, rerender=not a.no_render)
    else:
        restore(a.runs, a.into)
    return 0


if __name__ == "__main__":
    sys.exit(main())
