"""A disk cache for the deterministic results a run computes before its first step.

``wncs evaluate`` spent most of its start-up on work whose result depends only on its
inputs: python-control's discrete LQR (importing python-control alone costs ~1.5 s here,
matplotlib and scipy.signal with it) and the oracle's prediction-error fit (~1 s of
rollouts and a cvxpy solve). :func:`cached_json` keeps such a result under a key made of
everything it depends on (its inputs' bytes, the versions of the libraries that compute it
and the sha256 of our source files that do), so a second run with the same inputs reads
the stored bits instead: the same numbers, bit for bit, as computing them.

Where: ``$WNCS_CACHE_DIR`` if set (``off``, ``0`` or empty there: no cache), else
``$XDG_CACHE_HOME/wncs-mj``, else ``~/.cache/wncs-mj``. Files are written atomically
(:func:`wncs_mj.atomic.atomic_write_text`); an unreadable or unwritable cache is no error,
only a computation (the cache is a speed-up, never a source of truth). Delete the folder to
clear it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import os
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

CACHE_ENV = "WNCS_CACHE_DIR"
"""Environment variable naming the cache folder (``off``/``0``/empty: no cache)."""

CACHE_FORMAT = 1
"""Bump when a stored entry's layout changes (older entries are then not read)."""


def cache_root() -> Path | None:
    """The cache folder (module docstring), or None when the cache is off."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "none") else Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "wncs-mj"


@functools.lru_cache(maxsize=None)
def library_version(name: str) -> str:
    """The installed version of distribution ``name`` without importing it ("absent" if none)."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "absent"


@functools.lru_cache(maxsize=None)
def source_sha256(*modules: str) -> str:
    """sha256 over the source files of our ``modules`` (dotted names under ``wncs_mj``),
    read without importing them: a change to the code that computes a result changes its key."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for name in modules:
        path = root / (name.replace(".", "/") + ".py")
        h.update(name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def array_digest(*arrays: Any) -> str:
    """sha256 over the float64 bytes, shapes and order of ``arrays``."""
    h = hashlib.sha256()
    for a in arrays:
        arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(repr(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def cached_json(kind: str, key: Mapping[str, Any], compute: Callable[[], Any], *,
                libraries: Sequence[str] = (), modules: Sequence[str] = ()) -> Any:
    """``compute()``'s JSON-able result, from the cache when an entry of ``kind`` exists for
    ``key`` plus the ``libraries``' versions and the ``modules``' source (see the module
    docstring), else computed and stored. Floats survive exactly (JSON writes their repr);
    NaN and inf are written as JSON's NaN/Infinity extensions and read back."""
    root = cache_root()
    if root is None:
        return compute()
    full = {"format": CACHE_FORMAT, "kind": kind, "key": dict(key),
            "libraries": {name: library_version(name) for name in libraries},
            "source": source_sha256(*modules) if modules else ""}
    digest = hashlib.sha256(json.dumps(full, sort_keys=True, default=str).encode()).hexdigest()
    path = root / kind / f"{digest}.json"
    try:
        return json.loads(path.read_text())["value"]
    except (OSError, ValueError, KeyError, TypeError):
        pass
    value = compute()
    try:
        text = json.dumps({"entry": full, "value": value})
    except (TypeError, ValueError):
        return value  # not JSON-able: computed each time, never stored half
    try:
        from wncs_mj.atomic import atomic_write_text

        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
    except OSError:
        pass  # a read-only or full cache costs the computation next time, nothing else
    return value


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """python-control's ``dlqr(A, B, Q, R)`` -> (K, P, closed-loop eigenvalues), through
    :func:`cached_json` (python-control is imported only when the entry is computed).
    Raises what ``control.dlqr`` raises (a failure is not cached)."""
    def compute() -> dict[str, Any]:
        import control

        K, P, eig = control.dlqr(A, B, Q, R)
        eig = np.asarray(eig, dtype=np.complex128)
        return {"K": np.asarray(K, dtype=np.float64).tolist(), "P": np.asarray(P, dtype=np.float64).tolist(),
                "eig_re": eig.real.tolist(), "eig_im": eig.imag.tolist()}

    out = cached_json("dlqr", {"inputs": array_digest(A, B, Q, R)}, compute,
                      libraries=("control", "scipy", "numpy", "slycot"))
    K = np.asarray(out["K"], dtype=np.float64).reshape(np.shape(B)[1], np.shape(A)[0])
    P = np.asarray(out["P"], dtype=np.float64).reshape(np.shape(A))
    return K, P, np.asarray(out["eig_re"]) + 1j * np.asarray(out["eig_im"])


__all__ = ["CACHE_ENV", "cache_root", "cached_json", "array_digest", "dlqr", "library_version", "source_sha256"]
