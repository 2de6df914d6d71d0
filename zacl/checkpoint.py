"""Checkpoints as plain ``.npz`` files (no pickle), written atomically.

A checkpoint stores the leaves of a pytree under their key paths. Loading needs a template
of the same structure (built from the run's saved config), which also checks every shape
and dtype, so a checkpoint from another configuration is refused instead of misread.

Every way a file can fail to load (missing, truncated, damaged, foreign, from another
configuration) raises :class:`CheckpointError` with a one-line message naming the file; a
failed write raises :class:`CheckpointWriteError` and leaves the previous checkpoint as it
was.
"""

from __future__ import annotations

import json
import os
import re
import struct
import tempfile
import zipfile
import zlib

import jax
import numpy as np

#: the temporary files :func:`save` writes next to a checkpoint before renaming them
_TMP_PREFIX, _TMP_SUFFIX = ".ckpt-", ".npz"
_TMP_NAME = re.compile(r"\.ckpt-[a-z0-9_]+\.npz")
#: what a broken archive or entry raises while it is read (numpy, zipfile, zlib, struct);
#: zipfile raises RuntimeError (NotImplementedError) for a flipped compression method
_READ_ERRORS = (ValueError, EOFError, OSError, RuntimeError, zipfile.BadZipFile, zlib.error,
                struct.error)


class CheckpointError(ValueError):
    """A checkpoint that cannot be read, or does not fit the template; the message is one
    line naming the file (a ``ValueError``, so callers catching that keep working)."""


class CheckpointWriteError(OSError):
    """Writing a checkpoint failed (disk full, no permission); the temporary file is gone
    and the checkpoint that was there before is unchanged."""

    def __init__(self, path: str, cause: OSError):
        super().__init__(cause.errno, cause.strerror or str(cause) or type(cause).__name__,
                         path)

    def __str__(self) -> str:
        return f"{self.filename}: checkpoint not written ({self.strerror})"


def _flatten(tree):
    flat, treedef = jax.tree_util.tree_flatten_with_path(tree)
    def arr(x):
        return x if isinstance(x, jax.ShapeDtypeStruct) else np.asarray(x)

    return [(jax.tree_util.keystr(p), arr(x)) for p, x in flat], treedef


def save(path: str, tree, meta: dict | None = None) -> None:
    """Write ``tree`` (and a JSON ``meta`` dict) to ``path`` atomically.

    The archive goes to a temporary file in the same directory, is synced, then renamed
    over ``path``: a crash or a full disk never leaves a half-written checkpoint. A failed
    write removes the temporary file and raises :class:`CheckpointWriteError`.
    """
    items, _ = _flatten(jax.device_get(tree))
    arrays = {f"leaf{i:05d}": x for i, (_, x) in enumerate(items)}
    arrays["__paths__"] = np.array([p for p, _ in items])
    arrays["__meta__"] = np.array(json.dumps(meta or {}))
    d = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(dir=d, prefix=_TMP_PREFIX, suffix=_TMP_SUFFIX)
    except OSError as e:
        raise CheckpointWriteError(path, e) from e
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        _remove(tmp)
        if isinstance(e, OSError):
            raise CheckpointWriteError(path, e) from e
        raise


def _remove(path: str) -> bool:
    """Delete ``path`` if it is there; whether it was."""
    try:
        os.unlink(path)
    except FileNotFoundError:
        return False
    return True


def clean_temp_files(directory: str) -> int:
    """Remove the temporary files :func:`save` left in ``directory`` when its process was
    killed mid-write; returns how many it removed. Call it only while no save into
    ``directory`` is running (the file being written would go too)."""
    try:
        names = os.listdir(directory)
    except FileNotFoundError:
        return 0
    removed = 0
    for name in names:
        full = os.path.join(directory, name)
        if _TMP_NAME.fullmatch(name) and os.path.isfile(full) and not os.path.islink(full):
            removed += _remove(full)
    return removed


def _reason(e: BaseException) -> str:
    """The text of ``e`` fit for a user. numpy takes any file it does not recognise for
    pickled data and suggests ``allow_pickle``: zacl never writes pickles, so that advice
    is replaced by what it means."""
    text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return "unrecognised file format" if "pickle" in text.lower() else text


def _is_empty(path: str) -> bool:
    """Whether ``path`` is a file of zero bytes (said plainly, not as numpy's EOFError)."""
    try:
        return os.path.getsize(path) == 0
    except OSError:
        return False


def _starts_like_zip(path: str) -> bool:
    """Whether ``path`` begins as a zip archive (a damaged .npz rather than a foreign file)."""
    try:
        with open(path, "rb") as f:
            return f.read(4) == b"PK\x03\x04"
    except OSError:
        return False


def _damaged(path: str, e: BaseException) -> CheckpointError:
    """The error for an archive that opened but whose content is broken."""
    if "crc" in str(e).lower():
        return CheckpointError(f"{path}: damaged (CRC check failed)")
    if isinstance(e, zlib.error):
        return CheckpointError(f"{path}: damaged (corrupt compressed data)")
    if isinstance(e, zipfile.BadZipFile) and "not a zip file" in str(e):
        return CheckpointError(f"{path}: damaged or truncated (its zip directory is missing)")
    return CheckpointError(f"{path}: damaged or truncated ({_reason(e)})")


def _open(path: str) -> np.lib.npyio.NpzFile:
    """``np.load`` of ``path`` (no pickles), every failure a :class:`CheckpointError`."""
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such file") from None
    except OSError as e:
        raise CheckpointError(f"{path}: cannot read ({e.strerror or _reason(e)})") from None
    except _READ_ERRORS as e:
        if _is_empty(path):
            raise CheckpointError(f"{path}: empty file (not a zacl checkpoint)") from None
        if _starts_like_zip(path):
            raise _damaged(path, e) from None
        raise CheckpointError(f"{path}: not a zacl checkpoint (not a readable .npz file: "
                              f"{_reason(e)})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise CheckpointError(f"{path}: not a zacl checkpoint (a single .npy array, not an "
                              ".npz archive)")
    return z


def _entry(path: str, z, name: str) -> np.ndarray:
    """Entry ``name`` of the open archive ``z``; a missing or unreadable one is a
    :class:`CheckpointError`."""
    if name not in z.files:
        what = "not a zacl checkpoint" if name.startswith("__") else "damaged"
        raise CheckpointError(f"{path}: {what} (no {name} entry)")
    try:
        value = z[name]
    except _READ_ERRORS as e:
        raise _damaged(path, e) from None
    if not isinstance(value, np.ndarray):  # numpy hands back raw bytes without .npy magic
        raise CheckpointError(f"{path}: damaged ({name} is not an array)")
    return value


def _paths_and_meta(path: str, z) -> tuple[list[str], dict]:
    """The key paths and the meta dict of the open archive ``z``, checked."""
    paths = _entry(path, z, "__paths__")
    if paths.ndim != 1 or (paths.size and paths.dtype.kind != "U"):
        raise CheckpointError(f"{path}: not a zacl checkpoint (__paths__ is not a list of "
                              "key paths)")
    meta_text = _entry(path, z, "__meta__")
    if meta_text.ndim != 0 or meta_text.dtype.kind != "U":
        raise CheckpointError(f"{path}: not a zacl checkpoint (__meta__ is not a JSON text)")
    try:
        meta = json.loads(str(meta_text))
    except ValueError as e:
        raise CheckpointError(f"{path}: damaged (meta data is not valid JSON: {e})") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: not a zacl checkpoint (meta data is not a JSON "
                              "object)")
    return [str(p) for p in paths], meta


def _read(path: str) -> tuple[list[str], dict, dict]:
    """The key paths stored in the checkpoint at ``path`` (in file order), its leaves by
    key path, and its meta dict."""
    z = _open(path)
    with z:
        paths, meta = _paths_and_meta(path, z)
        stored = {p: _entry(path, z, f"leaf{i:05d}") for i, p in enumerate(paths)}
    return paths, stored, meta


def read_meta(path: str) -> dict:
    """Only the meta dict of the checkpoint at ``path`` (e.g. its iteration), without
    reading the arrays; failures raise :class:`CheckpointError` as in :func:`load`."""
    z = _open(path)
    with z:
        return _paths_and_meta(path, z)[1]


def load(path: str, template, optional: tuple[str, ...] = ()):
    """Read a checkpoint into the structure of ``template``; returns ``(tree, meta)``.

    Leaves of ``template`` whose key path ends in one of ``optional`` (e.g. ``".born"``)
    may be missing from the file (written by an older version): they are filled with
    zeros of the template's shape and dtype. Any failure, from a missing or damaged file
    to a structure, shape or dtype that does not match, raises :class:`CheckpointError`.
    """
    paths, stored, meta = _read(path)
    items, treedef = _flatten(template)
    want_paths = [p for p, _ in items]
    missing = [p for p in want_paths if p not in stored]
    may_miss = [p for p in missing if optional and p.endswith(optional)]
    if missing != may_miss or [p for p in want_paths if p in stored] != paths:
        raise CheckpointError(f"{path}: checkpoint structure does not match this "
                              "configuration")
    leaves = []
    for p, want in items:
        got = stored.get(p)
        if got is None:
            got = np.zeros(want.shape, want.dtype)
        if want.shape != got.shape or want.dtype != got.dtype:
            raise CheckpointError(f"{path}: {p} is {got.dtype}{got.shape}, expected "
                                  f"{want.dtype}{want.shape}")
        leaves.append(got)
    return jax.tree_util.tree_unflatten(treedef, leaves), meta
