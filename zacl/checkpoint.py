"""Checkpoints as plain ``.npz`` files (no pickle), written atomically.

A checkpoint stores the leaves of a pytree under their key paths. Loading needs a template
of the same structure (built from the run's saved config), which also checks every shape
and dtype, so a checkpoint from another configuration is refused instead of misread.
"""

from __future__ import annotations

import json
import os
import tempfile

import jax
import numpy as np


def _flatten(tree):
    flat, treedef = jax.tree_util.tree_flatten_with_path(tree)
    def arr(x):
        return x if isinstance(x, jax.ShapeDtypeStruct) else np.asarray(x)

    return [(jax.tree_util.keystr(p), arr(x)) for p, x in flat], treedef


def save(path: str, tree, meta: dict | None = None) -> None:
    """Write ``tree`` (and a JSON ``meta`` dict) to ``path`` atomically."""
    items, _ = _flatten(jax.device_get(tree))
    arrays = {f"leaf{i:05d}": x for i, (_, x) in enumerate(items)}
    arrays["__paths__"] = np.array([p for p, _ in items])
    arrays["__meta__"] = np.array(json.dumps(meta or {}))
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".ckpt-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load(path: str, template, optional: tuple[str, ...] = ()):
    """Read a checkpoint into the structure of ``template``; returns ``(tree, meta)``.

    Leaves of ``template`` whose key path ends in one of ``optional`` (e.g. ``".born"``)
    may be missing from the file (written by an older version): they are filled with
    zeros of the template's shape and dtype.
    """
    with np.load(path, allow_pickle=False) as z:
        paths = list(z["__paths__"])
        meta = json.loads(str(z["__meta__"]))
        stored = {p: z[f"leaf{i:05d}"] for i, p in enumerate(paths)}
    items, treedef = _flatten(template)
    want_paths = [p for p, _ in items]
    missing = [p for p in want_paths if p not in stored]
    may_miss = [p for p in missing if optional and p.endswith(optional)]
    if missing != may_miss or [p for p in want_paths if p in stored] != paths:
        raise ValueError(f"{path}: checkpoint structure does not match this configuration")
    leaves = []
    for p, want in items:
        got = stored.get(p)
        if got is None:
            got = np.zeros(want.shape, want.dtype)
        if want.shape != got.shape or want.dtype != got.dtype:
            raise ValueError(f"{path}: {p} is {got.dtype}{got.shape}, expected "
                             f"{want.dtype}{want.shape}")
        leaves.append(got)
    return jax.tree_util.tree_unflatten(treedef, leaves), meta
