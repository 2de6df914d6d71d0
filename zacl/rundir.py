"""What keeps a run directory whole: one process at a time, atomic files, checkpoints tied
to their config, valid JSON logs and an up-front memory check.

- :class:`RunLock`: an exclusive ``flock`` on ``OUT/.lock`` for the lifetime of a run. The
  kernel drops it when the process dies, so a ``kill -9`` never leaves a stale lock; a
  second process (a new run or ``--resume``) is refused with one line naming the holder.
- :func:`fingerprint` / :func:`fingerprint_diff`: what a checkpoint was trained with (the
  resolved config, seeds, frozen team, env parameters and this module's checkpoint format),
  stored in its meta and compared on resume, so a checkpoint never resumes under a config it
  was not trained with, even where every shape agrees.
- :func:`json_record`: a log record as strict JSON (a non-finite number becomes ``null``).
- :func:`check_memory`: the run's estimated peak memory against what the machine has.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os

#: the layout of a checkpoint's meta; bumped when its meaning changes
CHECKPOINT_FORMAT = 2
LOCK_FILE = ".lock"
#: config keys that only steer the host loop or its evaluations (not the parameters): editing
#: them in a run's config.json is allowed
HOST_KEYS = ("checkpoint_every", "checkpoint_minutes", "buffer_snapshot_every",
             "phase_eval_episodes")


class RunDirError(ValueError):
    """The output directory cannot be used (holds another run, is in use, is not a zacl run,
    cannot be written)."""


class RunLock:
    """``with RunLock(out):`` holds an exclusive advisory lock on ``out`` (created if needed).

    Raises :class:`RunDirError` when another process holds it, or ``out`` cannot be created.
    On systems without ``fcntl`` the lock is a no-op.
    """

    def __init__(self, out: str):
        self.out = out
        self.fd = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # not POSIX: no locking
            return self
        try:
            os.makedirs(self.out, exist_ok=True)
            self.fd = os.open(os.path.join(self.out, LOCK_FILE), os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise RunDirError(f"--out: cannot write to {self.out} ({e.strerror or e})") from None
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                os.close(self.fd)  # a filesystem without flock: run unlocked
                self.fd = None
                return self
            pid = holder(self.out)
            os.close(self.fd)
            self.fd = None
            who = f"PID {pid}" if pid else "another process"
            raise RunDirError(f"{self.out} is in use by another zacl run ({who}); wait for it "
                              "to finish or stop it first") from None
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            import fcntl

            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, 0)
                fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None
        return False


def holder(out: str) -> int | None:
    """The PID written into ``out``'s lock file, or None."""
    try:
        with open(os.path.join(out, LOCK_FILE)) as f:
            return int(f.read().strip() or 0) or None
    except (OSError, ValueError):
        return None


def is_locked(out: str) -> bool:
    """Whether another process holds ``out``'s lock now."""
    try:
        import fcntl
    except ImportError:
        return False
    try:
        fd = os.open(os.path.join(out, LOCK_FILE), os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # shared: never blocks a starting owner
    except OSError as e:
        return e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES)
    finally:
        os.close(fd)
    return False


def clean_temp_files(out: str) -> int:
    """Remove what an interrupted write left behind in ``out`` (``.ckpt-*.npz`` of
    :func:`zacl.checkpoint.save`, ``*.tmp`` of :func:`write_atomic`); returns how many."""
    from zacl import checkpoint

    n = checkpoint.clean_temp_files(out)
    for name in os.listdir(out):
        if name.endswith(".tmp") and os.path.isfile(os.path.join(out, name)):
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(out, name))
                n += 1
    return n


def write_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader sees the old file or the new, never half."""
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# ---- fingerprints -------------------------------------------------------------------------
def _plain(x):
    """JSON's view of ``x`` (tuples are lists), so a fingerprint compares equal after a
    round trip through a checkpoint's meta."""
    return json.loads(json.dumps(x))


def fingerprint(record: dict) -> dict:
    """What a checkpoint was trained with, from a run's config record
    (:meth:`zacl.train.Run.config_record`): every key that changes what is computed."""
    cfg = {k: v for k, v in record["config"].items() if k not in HOST_KEYS}
    return _plain({"format": CHECKPOINT_FORMAT, "config": cfg, "seeds": record["seeds"],
                   "frozen": record["frozen"], "env_params": record["env_params"],
                   "steps_per_iteration": record["steps_per_iteration"]})


def fingerprint_diff(stored: dict, now: dict) -> list[str]:
    """The keys in which a checkpoint's fingerprint ``stored`` and the run's ``now`` differ,
    as option names (``lr``, ``env.catch_reward``, ``seeds``). A key the checkpoint does not
    have (added to zacl since) is not a difference: it takes its default, which reproduces
    the old behaviour. Nor is a host-only key (:data:`HOST_KEYS`) that an older zacl
    still wrote into the fingerprint."""
    diff = []
    for k in stored:
        if k in ("config", "env_params"):
            prefix = "" if k == "config" else "env."
            old, new = stored[k] or {}, now.get(k) or {}
            diff += [f"{prefix}{n}" for n in old
                     if old[n] != new.get(n) and not (k == "config" and n in HOST_KEYS)]
        elif stored[k] != now.get(k):
            diff.append(k)
    return diff


# ---- logs ---------------------------------------------------------------------------------
def json_record(rec: dict) -> str:
    """One log record as strict JSON: NaN and infinities become ``null``."""
    def fix(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: fix(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [fix(v) for v in x]
        return x

    return json.dumps(fix(rec), allow_nan=False)


# ---- memory -------------------------------------------------------------------------------
def available_memory() -> int | None:
    """Bytes this process may still allocate: the smaller of the machine's available memory
    and the cgroup's limit less its usage; None where neither can be read."""
    found = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        if limit != "max":
            with open("/sys/fs/cgroup/memory.current") as f:
                found.append(int(limit) - int(f.read().strip()))
    except (OSError, ValueError):
        pass
    return min(found) if found else None


def gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB"
