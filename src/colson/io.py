"""Atomic file writes (a crash or kill mid-write never leaves a truncated result, figure or checkpoint behind)
and a folder lock (two processes never write one run folder)."""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import re
import tempfile
from pathlib import Path


def current_umask() -> int:
    """The process's umask, read without changing it where the system tells it (Linux's /proc/self/status; the
    os.umask set-and-restore fallback briefly changes it for every thread)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write to a temporary file in the target's folder (`.NAME.XXXXXXXX.tmp`, see `remove_temp_files`), fsync,
    then rename over the target and fsync the folder, so that the rename outlives a power cut too. The file gets
    the mode a plain open() would give it, 0o666 less the umask (mkstemp makes its temp files 0o600)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~current_umask())
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)
    return path


def fsync_dir(folder: str | os.PathLike) -> None:
    """Make the renames in `folder` durable (where its filesystem can sync a folder)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    except OSError:  # e.g. EINVAL on filesystems without folder fsync; the renames themselves stand
        pass
    finally:
        os.close(fd)


def remove_temp_files(folder: str | os.PathLike, names) -> list[Path]:
    """Delete the temp files that `atomic_write_bytes` left for these file names when a kill stopped it before
    its rename. Only the folder's writer (the holder of its `folder_lock`) may call it.

    Returns:
        The deleted paths.
    """
    folder = Path(folder)
    # mkstemp's random part is 8 characters of [a-z0-9_], never a dot
    pattern = re.compile("(?:" + "|".join(rf"\.{re.escape(n)}\.[a-z0-9_]+\.tmp" for n in names) + ")")
    removed = []
    if folder.is_dir():
        for f in folder.iterdir():
            if pattern.fullmatch(f.name) and f.is_file():
                f.unlink(missing_ok=True)
                removed.append(f)
    return removed


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def json_text(obj, indent: int = 2, _level: int = 0) -> str:
    """JSON indented by `indent`, except that a list of scalars stays on one line: a result's per-case columns
    read as 500 values a line instead of 500 lines."""
    pad, inner = " " * (indent * _level), " " * (indent * (_level + 1))
    if isinstance(obj, dict) and obj:
        items = [f"{inner}{json.dumps(str(k))}: {json_text(v, indent, _level + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(obj, (list, tuple)) and obj and any(isinstance(v, (dict, list, tuple)) for v in obj):
        items = [f"{inner}{json_text(v, indent, _level + 1)}" for v in obj]
        return "[\n" + ",\n".join(items) + f"\n{pad}]"
    return json.dumps(obj)


def atomic_write_json(path: str | os.PathLike, obj) -> Path:
    return atomic_write_text(path, json_text(obj) + "\n")


def atomic_savefig(fig, path: str | os.PathLike, **savefig_kwargs) -> Path:
    """A matplotlib figure, rendered in memory in the format of the path's suffix, then written atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format=Path(path).suffix.lstrip(".").lower(), **savefig_kwargs)
    return atomic_write_bytes(path, buffer.getvalue())


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike):
    """Hold an exclusive lock on `folder` (its .lock file) for the duration, or fail at once if another process
    holds it. The kernel drops the lock when its holder dies, SIGKILL included, so no stale lock is left behind.
    """
    path = Path(folder) / ".lock"
    with open(path, "a+") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "unknown"
            raise RuntimeError(f"{folder} is in use by another process (pid {holder}); wait for it or stop it")
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
