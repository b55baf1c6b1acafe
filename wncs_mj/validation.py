"""The checks that frozen configs run in ``__post_init__``, and the checks every command
runs on its output paths, plant argument and sizes before work starts: one place for each
kind.

Each raises :class:`wncs_mj.errors.ConfigError` with a one-line message naming the value
and what is accepted.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from wncs_mj.errors import ConfigError


def check_choice(name: str, value: Any, accepted: Iterable[Any]) -> None:
    """``value`` must be one of ``accepted``."""
    accepted = tuple(accepted)
    if value not in accepted:
        raise ConfigError(f"{name}={value!r}: accepted are {', '.join(map(str, accepted))}")


def check_int(name: str, value: Any, low: int = 1, optional: bool = False) -> None:
    """``value`` must be an integer (not a bool) >= ``low`` (or None with ``optional``)."""
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ConfigError(f"{name}={value!r}: accepted an integer >= {low}{' or None' if optional else ''}")


def check_nonempty_tuple(name: str, value: Any) -> None:
    """``value`` must be a non-empty tuple."""
    if not isinstance(value, tuple) or not value:
        raise ConfigError(f"{name}={value!r}: accepted a non-empty tuple")


def check_finite(name: str, value: Any, low: float | None = None,
                 high: float | None = None, low_open: bool = False, high_open: bool = False) -> float:
    """``value`` must be a finite real number, >= ``low`` (> with ``low_open``) and <= ``high``
    (< with ``high_open``); returns it as a float."""
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        bounds = ""
        if low is not None:
            bounds += f" {'>' if low_open else '>='} {low}"
        if high is not None:
            bounds += f"{' and' if low is not None else ''} {'<' if high_open else '<='} {high}"
        raise ConfigError(f"{name}={value!r}: accepted a finite number{bounds}")
    return float(value)


# ------------------------------------------------------------------ command inputs
# The checks every command runs on its paths and sizes before any work starts, so a
# bad --out, --json, --record, --plant or a run too large for the machine is refused in
# one line instead of failing after minutes of work.


def _nearest_existing(path: Path) -> Path:
    """``path`` or its closest ancestor that exists."""
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _writable_dir(flag: str, path: Path, folder: Path) -> None:
    """ConfigError unless a file can be created in ``folder`` (probed, then removed)."""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {str(path)!r}: folder {str(folder)!r} is not writable: "
                          f"accepted a path in a writable folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".wncs-write-probe-", dir=folder)
    except OSError as exc:
        raise ConfigError(f"{flag} {str(path)!r}: folder {str(folder)!r} is not writable "
                          f"({exc.strerror or exc}): accepted a path in a writable folder") from None
    os.close(fd)
    os.unlink(probe)


def check_output_path(flag: str, path: str | os.PathLike[str], *, directory: bool = False,
                      suffix: str | tuple[str, ...] | None = None, create_parents: bool = True) -> Path:
    """Refuse an output location that cannot be written; return it as a Path.

    Args:
        flag: the option's name for the message (``--out``).
        path: the file (or, with ``directory``, the folder) the command will write.
        directory: the output is a folder (created if missing) rather than a file.
        suffix: the file name must end in this (e.g. ``.npz``), or in one of these.
        create_parents: missing parent folders will be created; when False the parent
            must already exist.

    Raises:
        ConfigError: a name on the path is longer than the file system accepts
            (``NAME_MAX``; the temporary files beside it fit whenever it does), the path
            is a folder where a file is wanted (or a file where a folder is), a parent on
            the way is a file, the suffix is wrong, the parent is
            missing (without ``create_parents``), or the nearest existing folder is not
            writable (probed by creating and removing a file there).

    Nothing is created: missing folders are left for the command to make.
    """
    p = Path(path)
    suffixes = (suffix,) if isinstance(suffix, str) else suffix
    if suffixes is not None and not directory and p.suffix not in suffixes:
        raise ConfigError(f"{flag} {str(p)!r}: accepted a file name ending in {' or '.join(suffixes)}")
    from wncs_mj.atomic import name_max

    limit = name_max(p if directory else (p.parent if str(p.parent) else Path(".")))
    for part in p.parts:
        if len(part.encode("utf-8", "surrogateescape")) > limit:
            raise ConfigError(f"{flag}: the name {part[:40]!r}... is {len(part.encode('utf-8', 'surrogateescape'))} "
                              f"bytes long: accepted names of at most {limit} bytes on this file system")
    if os.path.lexists(p):
        if directory and not p.is_dir():
            raise ConfigError(f"{flag} {str(p)!r} is a file: accepted a folder (existing or new)")
        if not directory and p.is_dir():
            raise ConfigError(f"{flag} {str(p)!r} is a folder: accepted a file path"
                              + (f" ending in {suffix}" if suffix else ""))
    start = p if directory else (p.parent if str(p.parent) else Path("."))
    existing = _nearest_existing(start)
    if not existing.is_dir():
        raise ConfigError(f"{flag} {str(p)!r}: {str(existing)!r} is a file, not a folder: "
                          f"accepted a path whose parents are folders")
    if not create_parents and existing != start:
        raise ConfigError(f"{flag} {str(p)!r}: folder {str(start)!r} does not exist: "
                          f"accepted a path in an existing folder")
    _writable_dir(flag, p, existing)
    return p


def check_plant_spec(flag: str, spec: str) -> None:
    """Refuse a folder given as a plant (a registered name or an MJCF file is accepted)."""
    if isinstance(spec, (str, os.PathLike)) and str(spec) and Path(spec).is_dir():
        raise ConfigError(f"{flag} {str(spec)!r} is a folder: accepted a registered plant name "
                          f"(wncs plants) or the path of an MJCF .xml file")


def available_memory_bytes() -> int:
    """Memory the machine can give this process now: ``MemAvailable`` of /proc/meminfo,
    else free pages from ``os.sysconf``; also capped by a cgroup memory limit if one is set."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = 1 << 62
    for cg in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(cg).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            avail = min(avail, int(text))
    return int(avail)


def format_bytes(n: float) -> str:
    """``n`` bytes in B, kB, MB, GB, TB (decimal), 3 significant digits."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000.0
    return f"{n:.3g} PB"  # pragma: no cover


def check_fits_in_memory(what: str, n_bytes: float, available: int | None = None) -> None:
    """Refuse a run whose arrays (``n_bytes``, estimated from their shapes) exceed the
    memory available now (:func:`available_memory_bytes`), naming both numbers."""
    limit = available_memory_bytes() if available is None else int(available)
    if not math.isfinite(n_bytes) or n_bytes > limit:
        raise ConfigError(f"{what} would need about {format_bytes(n_bytes)} of memory, more than the "
                          f"{format_bytes(limit)} available: accepted sizes whose arrays fit")


def dataset_bytes(trajectories: int, steps: int, state_dim: int, control_dim: int) -> int:
    """Bytes of a collected dataset: float64 states (N, T+1, D) and actions (N, T, D')."""
    return 8 * int(trajectories) * ((int(steps) + 1) * state_dim + int(steps) * control_dim)


# ------------------------------------------------------------------ arrays
# Per-simulation inputs of the vectorised wireless layer: one check of shape and values
# each, naming the first bad entry.


def _describe_bounds(low: float | None, high: float | None, high_open: bool, finite: bool) -> str:
    what = "finite numbers" if finite else "numbers or +-inf (not NaN)"
    if low is not None:
        what += f" >= {low}"
    if high is not None:
        what += f"{' and' if low is not None else ''} {'<' if high_open else '<='} {high}"
    return what


def check_float_array(name: str, value: Any, shape: tuple[int, ...], *, broadcast: bool = False,
                      low: float | None = None, high: float | None = None, high_open: bool = False,
                      finite: bool = True, allow_nan: bool = False) -> np.ndarray:
    """``value`` as a float array of ``shape`` (a read-only broadcast view with
    ``broadcast``, which also accepts a scalar or any broadcastable shape); its entries
    finite (with ``finite=False``: also +-inf; with ``allow_nan`` NaN passes too, for the
    caller to judge), >= ``low`` and <= ``high`` (< with ``high_open``). The message
    names the first bad entry and its index."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}={value!r}: accepted an array of numbers of shape {shape}") from None
    if broadcast:
        try:
            arr = np.broadcast_to(arr, shape)
        except ValueError:
            raise ConfigError(f"{name} has shape {arr.shape}; accepted: a scalar or an array "
                              f"broadcastable to {shape}") from None
    elif arr.shape != shape:
        raise ConfigError(f"{name} has shape {arr.shape}; accepted: {shape}")
    bad = np.zeros(arr.shape, dtype=bool) if allow_nan else np.isnan(arr)
    if finite:
        bad |= np.isinf(arr)
    if low is not None:
        bad |= arr < low
    if high is not None:
        bad |= (arr >= high) if high_open else (arr > high)
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ConfigError(f"{name}[{', '.join(map(str, idx))}]={float(arr[idx])!r}: accepted "
                          f"{_describe_bounds(low, high, high_open, finite)}")
    return arr


def check_bool_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` must be a bool array of ``shape`` (no casting: 0/1 integers are refused)."""
    arr = np.asarray(value)
    if arr.shape != shape or arr.dtype != np.bool_:
        raise ConfigError(f"{name} has shape {arr.shape} dtype {arr.dtype}; accepted: a bool array of shape {shape}")
    return arr
