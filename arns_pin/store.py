"""The run folder: atomic files, ``metrics.json`` after every run, a writer lock, resume.

Layout of a run folder ``DIR``::

    DIR/metrics.json    {"scenario", "source", "fingerprint", "runs": {RUN: metrics},
                         "failed": {RUN: {"variant", "seed", "error"}}, "complete": bool}
    DIR/RUN.npz         one run's log (:class:`~arns_pin.sim.SimResult`)
    DIR/tasks.json      the tasks of the last ``run`` (identification, training, runs): their
                        process, start and end [s since the epoch], CPU [s], peak memory [MiB]
    DIR/.arns-pin.lock  held (``flock``) by the process writing the folder

Every file is written to a temporary name in ``DIR`` and renamed, so a reader (or a crash, or a
Ctrl-C) never sees half a file. ``metrics.json`` is rewritten after each run finishes, so the
finished runs survive an interruption and ``--resume`` redoes only the missing ones, and only
when the scenario's fingerprint is unchanged.

The identification data and trained ELMs are not in the run folder: they live in the per-user
training cache (:func:`training_cache_dir`, below), shared by every folder and campaign task.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import pickle
import socket
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .exceptions import OutputLocked, UsageError

__all__ = ["CacheEntry", "RunFolder", "atomic_path", "atomic_write_bytes", "atomic_write_json",
           "cache_entries", "cache_limit", "check_output_folder", "evict", "read_entry",
           "training_cache_dir", "user_cache_root", "write_entry"]

LOCK_NAME = ".arns-pin.lock"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp makes files private (0600); results are ordinary files, readable as the umask allows.
_FILE_MODE = 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_path(final: Path, suffix: str = ".tmp") -> Iterator[str]:
    """A temporary path in ``final``'s folder, renamed to ``final`` if the block succeeds (the
    rename is the commit: a reader, a crash or a Ctrl-C never sees half a file)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=suffix, dir=final.parent)
    os.close(fd)
    os.chmod(tmp, _FILE_MODE)
    try:
        yield tmp
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode("utf-8"))


def check_output_folder(path: str | os.PathLike) -> Path:
    """Create the folder if needed and prove it writable; one clear :class:`UsageError` if not."""
    out = Path(path)
    try:
        if out.exists() and not out.is_dir():
            raise UsageError(f"--out {out}: is a file, not a folder")
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = exc.strerror or str(exc)
        if exc.errno == errno.ENOTDIR:
            reason = "a parent of it is a file"
        raise UsageError(f"--out {out}: cannot write there ({reason})") from None
    return out


class RunFolder:
    """The output folder of one scenario, held by this process while it writes.

    Args:
        path: The folder (created and checked).
        header: ``scenario``, ``source`` and ``fingerprint`` of the scenario written.
    """

    def __init__(self, path: str | os.PathLike, header: dict[str, Any]):
        self.path = check_output_folder(path)
        self.header = dict(header)
        self.runs: dict[str, dict] = {}
        self.failed: dict[str, dict] = {}
        self._lock_file = None

    # -- the lock -------------------------------------------------------------------------------
    @contextlib.contextmanager
    def locked(self) -> Iterator[RunFolder]:
        """Hold the folder's lock; a second writer gets :class:`OutputLocked` naming this one."""
        lock_path = self.path / LOCK_NAME
        f = open(lock_path, "a+", encoding="utf-8")  # noqa: SIM115 - held for the with block
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            f.close()
            raise OutputLocked(
                f"--out {self.path}: another arns-pin run is writing there ({holder}); wait for "
                "it or choose another --out"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} on {socket.gethostname()} since "
                f"{time.strftime('%Y-%m-%d %H:%M:%S')}")
        f.flush()
        self._lock_file = f
        try:
            yield self
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
            self._lock_file = None

    # -- what is there ----------------------------------------------------------------------------
    def previous(self) -> dict | None:
        """The folder's ``metrics.json``, or ``None`` if there is none (or it is unreadable)."""
        try:
            with open(self.path / "metrics.json", encoding="utf-8") as f:
                data = json.load(f)
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    def finished_runs(self, fingerprint: str) -> dict[str, dict]:
        """Runs of the same scenario already complete on disk (metrics and a loadable file)."""
        previous = self.previous()
        if previous is None:
            return {}
        if previous.get("fingerprint") != fingerprint:
            raise UsageError(
                f"--resume: {self.path} holds results of another scenario (or of this one "
                "before it changed): start a new --out, or run without --resume to replace them"
            )
        runs = previous.get("runs", {})
        return {name: m for name, m in runs.items() if (self.path / f"{name}.npz").is_file()}

    def clear_foreign(self) -> None:
        """Remove the run files a previous ``metrics.json`` of this folder lists."""
        previous = self.previous() or {}
        for name in list(previous.get("runs", {})) + list(previous.get("failed", {})):
            with contextlib.suppress(OSError):
                (self.path / f"{name}.npz").unlink()
        for name in ("metrics.json", "tasks.json"):
            with contextlib.suppress(OSError):
                (self.path / name).unlink()

    # -- writing --------------------------------------------------------------------------------
    @staticmethod
    def save_run_file(folder: Path, name: str, result) -> None:
        """Write ``folder/name.npz`` atomically (the rename is the commit); safe in a worker."""
        with atomic_path(folder / f"{name}.npz", suffix=".npz") as tmp:
            result.save(tmp)

    def record(self, name: str, metrics: dict | None, failure: dict | None = None) -> None:
        """Add a finished (or failed) run and rewrite ``metrics.json``."""
        if failure is None:
            self.runs[name] = metrics or {}
            self.failed.pop(name, None)
        else:
            self.failed[name] = failure
        self.write_metrics(complete=False)

    def write_tasks(self, records: list[dict[str, Any]]) -> None:
        """Write ``tasks.json``: one record per task of the last run (what took the time)."""
        atomic_write_json(self.path / "tasks.json", {**self.header, "tasks": records})

    def write_metrics(self, *, complete: bool, order: list[str] | None = None) -> dict:
        runs = self.runs
        if order is not None:
            runs = {n: self.runs[n] for n in order if n in self.runs}
        data = {**self.header, "runs": runs, "failed": self.failed, "complete": complete}
        atomic_write_json(self.path / "metrics.json", data)
        return data


# -- the per-user cache (issue 24) ---------------------------------------------------------------
#
#   $ARNS_PIN_CACHE (else $XDG_CACHE_HOME/arns-pin, else ~/.cache/arns-pin)
#       native/      the compiled kernels (arns_pin.native)
#       training/    identification data and trained ELMs (arns_pin.identification), one file
#                    an entry: the SHA-256 of the payload, then the pickled payload
#                    ($ARNS_PIN_TRAINING_CACHE puts it elsewhere)
#
# Training entries are shared by every run folder and campaign task of this user (and host, or
# of every host if $ARNS_PIN_CACHE is on a shared file system). The folder is kept under
# $ARNS_PIN_CACHE_LIMIT (default 2G): after each write, the least recently used entries (a read
# touches an entry's mtime) are removed until the rest fit. Writers rename whole files into
# place; the eviction runs under training/.lock, so two writers never evict each other's
# half-counted entries.

#: Default size limit of the training cache [bytes].
DEFAULT_CACHE_LIMIT = 2 * 1024**3
_UNITS = {"": 1, "K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}


def user_cache_root() -> Path:
    """The per-user cache: ``$ARNS_PIN_CACHE``, else ``$XDG_CACHE_HOME/arns-pin`` (``~/.cache``
    without it)."""
    if os.environ.get("ARNS_PIN_CACHE"):
        return Path(os.environ["ARNS_PIN_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "arns-pin"


def training_cache_dir() -> Path:
    """The training cache's folder (identification data and trained ELMs):
    ``$ARNS_PIN_TRAINING_CACHE``, else ``training`` in :func:`user_cache_root`. The trained ELMs
    do not depend on the host (the compiled kernels do): a campaign's hosts may share this one
    folder on a shared file system while each builds its kernels in its own cache."""
    if os.environ.get("ARNS_PIN_TRAINING_CACHE"):
        return Path(os.environ["ARNS_PIN_TRAINING_CACHE"])
    return user_cache_root() / "training"


def cache_limit() -> int:
    """``$ARNS_PIN_CACHE_LIMIT`` [bytes] (``500M``, ``2G``, a number of bytes; ``0``: no entry
    is kept past its run), default :data:`DEFAULT_CACHE_LIMIT`."""
    text = os.environ.get("ARNS_PIN_CACHE_LIMIT", "").strip().upper().removesuffix("B")
    if not text:
        return DEFAULT_CACHE_LIMIT
    unit = text[-1] if text[-1] in _UNITS else ""
    try:
        value = float(text[: len(text) - len(unit)])
    except ValueError:
        value = -1.0
    if not value >= 0:
        raise UsageError(f"ARNS_PIN_CACHE_LIMIT={os.environ['ARNS_PIN_CACHE_LIMIT']!r}: expected "
                         "a size such as 500M or 2G")
    return int(value * _UNITS[unit])


@dataclass(frozen=True)
class CacheEntry:
    """One file of the training cache: its path, size [bytes] and last use [s since epoch]."""

    path: Path
    size: int
    used: float


def cache_entries(folder: Path) -> list[CacheEntry]:
    """The entries of ``folder`` (not the lock, not a writer's temporary file), least recently
    used first."""
    entries = []
    for path in folder.glob("*.pkl"):
        with contextlib.suppress(OSError):  # removed meanwhile by another process
            stat = path.stat()
            entries.append(CacheEntry(path, stat.st_size, stat.st_mtime))
    return sorted(entries, key=lambda e: (e.used, e.path.name))


def read_entry(path: Path | None) -> tuple[Any | None, str]:
    """``(object, "")`` from the cache file ``path``, or ``(None, why)``: ``""`` if absent,
    else what is wrong with it (truncated, checksum, unpickling). A hit marks it used."""
    if path is None:
        return None, ""
    try:
        blob = path.read_bytes()
    except OSError:
        return None, ""
    digest, payload = blob[:32], blob[32:]
    if len(blob) <= 32:
        return None, f"truncated ({len(blob)} bytes)"
    if hashlib.sha256(payload).digest() != digest:
        return None, "checksum mismatch (truncated or corrupt)"
    try:
        obj = pickle.loads(payload)  # our own file, its checksum verified
    except Exception as error:  # noqa: BLE001 - an unreadable cache entry is rebuilt
        return None, f"cannot be read ({type(error).__name__})"
    with contextlib.suppress(OSError):
        os.utime(path)  # least recently used: a read is a use
    return obj, ""


def write_entry(path: Path | None, obj: Any, limit: int | None = None) -> None:
    """Write ``obj`` to ``path`` (checksum, then pickle; atomic rename), then evict the least
    recently used entries of its folder beyond ``limit`` [bytes] (default :func:`cache_limit`).
    A cache that cannot be written only costs time: no error."""
    if path is None:
        return
    payload = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, hashlib.sha256(payload).digest() + payload)
        evict(path.parent, cache_limit() if limit is None else limit, keep=path)


def evict(folder: Path, limit: int, keep: Path | None = None) -> list[Path]:
    """Remove the least recently used entries of ``folder`` until the rest fit in ``limit``
    [bytes] (never ``keep``, the entry just written); the removed paths. Under the folder's
    lock: concurrent writers evict one at a time."""
    removed = []
    with open(folder / ".lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        entries = cache_entries(folder)
        total = sum(e.size for e in entries)
        for entry in entries:
            if total <= limit:
                break
            if keep is not None and entry.path == keep:
                continue
            with contextlib.suppress(FileNotFoundError):
                entry.path.unlink()
                removed.append(entry.path)
            total -= entry.size
    return removed
