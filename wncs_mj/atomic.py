"""Atomic file writes: the one place every dataset, checkpoint, CSV, figure and JSON goes
through, so an interrupted run never leaves a half-written file; and the lock that keeps
two runs from writing one folder at once."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

from wncs_mj.errors import WncsError


TMP_EXTRA_CHARS = 14
"""Characters a temporary file's name adds to the target's: ``.`` + name + ``.`` +
mkstemp's 8 random characters + ``.tmp``."""


def name_max(folder: str | os.PathLike[str]) -> int:
    """The longest file name (bytes) the file system holding ``folder`` (or its nearest
    existing parent) accepts: ``os.pathconf(..., "PC_NAME_MAX")``, 255 where unknown."""
    p = Path(folder)
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return int(os.pathconf(p, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def temporary_prefix(path: str | os.PathLike[str]) -> str:
    """mkstemp's prefix for ``path``'s temporary file: ``.<name>.``, the name shortened
    (at its start, UTF-8-safe) so the whole temporary name fits the file system's
    :func:`name_max` whenever ``path``'s own name does."""
    path = Path(path)
    room = name_max(path.parent) - TMP_EXTRA_CHARS
    name = path.name
    while len(name.encode("utf-8", "surrogateescape")) > max(room, 1):
        name = name[1:]
    return f".{name}."


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder, fsync, then
    ``os.replace``; the file gets the usual permissions (umask), not mkstemp's 0600. The
    temporary name fits the file system's name limit whenever ``path``'s does."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=temporary_prefix(path), suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_csv(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]],
                     columns: Sequence[str] | None = None, fmt: Callable[[Any], Any] | None = None) -> None:
    """Write ``rows`` (dicts with the same keys, in order) as CSV via :func:`atomic_write_text`;
    ``columns`` the header (default the first row's keys; needed for no rows), ``fmt`` applied
    to every value.

    Raises:
        ValueError: no rows and no ``columns``, or a row whose keys differ from the columns.
    """
    import csv
    import io

    if columns is None:
        if not rows:
            raise ValueError(f"{path}: no rows to write")
        columns = list(rows[0].keys())
    columns = list(columns)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        if list(row.keys()) != columns:
            raise ValueError(f"{path}: row keys {list(row)} differ from columns {columns}")
        writer.writerow({k: fmt(v) for k, v in row.items()} if fmt is not None else row)
    atomic_write_text(path, buf.getvalue())


class LockHeld(WncsError, BlockingIOError):
    """Another process holds the lock (:func:`exclusive_lock`)."""


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike[str], what: str) -> Iterator[Path]:
    """Hold an exclusive ``fcntl.flock`` on ``path`` (created, holding our pid) for the
    ``with`` block; the file is removed on exit, and the kernel drops the lock if the
    process dies, so a killed run never blocks the next.

    Raises:
        LockHeld: another process holds it; the message names ``what``, the file and
            that process's pid.
    """
    import fcntl

    path = Path(path)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.read(fd, 32).decode("ascii", "replace").strip() or "?"
            finally:
                os.close(fd)
            raise LockHeld(f"{what}: another process (pid {holder}) holds {str(path)!r}: accepted "
                           f"once it has finished, or another folder") from None
        try:  # the holder before us may have removed the file after we opened it
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield path
    finally:
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        os.close(fd)


@contextlib.contextmanager
def replaced_when_complete(final: str | os.PathLike[str]) -> Iterator[Path]:
    """For a file written piece by piece (a rerun recording): yield a temporary path in
    ``final``'s folder (``.partial-<pid>-<name>``) to write, renamed over ``final`` when the
    ``with`` block ends normally, removed if it raises; so a complete earlier ``final``
    stays until the new one is complete, and an interrupted write leaves nothing."""
    final = Path(final)
    tmp = final.parent / f".partial-{os.getpid()}-{final.name}"
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


def output_lock(target: str | os.PathLike[str], what: str) -> contextlib.AbstractContextManager[Path]:
    """:func:`exclusive_lock` on ``.<name>.lock`` beside an output file ``target`` (the
    name shortened as :func:`temporary_prefix` does, so it fits wherever ``target`` does):
    two commands writing one file at once are refused in one line (:class:`LockHeld`)."""
    target = Path(target)
    return exclusive_lock(target.parent / f"{temporary_prefix(target)}lock", what)

