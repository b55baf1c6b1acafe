"""One-line notices a command prints where the numbers alone would mislead a first-time
reader: every simulation of a plant diverged at the settings run, or a learned method was
evaluated from an unfinished (interrupted) checkpoint.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping, MutableSet
from pathlib import Path
from typing import Any, TextIO

__all__ = ["all_diverged_notice", "unfinished_checkpoints", "unfinished_checkpoint_line",
           "say_unfinished"]


def unfinished_checkpoints(methods: Iterable[str], checkpoints: Path) -> dict[str, dict[str, Any]]:
    """The learned ``methods`` whose checkpoint under ``checkpoints`` (a plant's folder of
    ``<method>/`` checkpoints) records ``finished: false`` (an interrupted ``wncs train``):
    method -> {"checkpoint": folder, "epochs_run", "best_epoch"}. A method without a
    checkpoint there is left out (evaluating it refuses on its own)."""
    from wncs_mj.control.registry import checkpoint_dir, learned
    from wncs_mj.koopman.checkpoint import META_FILE, read_meta

    out: dict[str, dict[str, Any]] = {}
    for m in learned(tuple(methods)):
        ckpt = checkpoint_dir(Path(checkpoints), m)
        if not (Path(ckpt) / META_FILE).is_file():
            continue
        meta = read_meta(ckpt)
        if meta.get("finished") is False:
            out[m] = {"checkpoint": str(ckpt), "epochs_run": meta.get("epochs_run"),
                      "best_epoch": meta.get("best_epoch")}
    return out


def unfinished_checkpoint_line(label: str, info: Mapping[str, Any]) -> str:
    """The line said for an unfinished checkpoint (``label``: the method, or
    ``plant/method``; ``info``: an entry of :func:`unfinished_checkpoints`)."""
    return (f"{label}: checkpoint {info['checkpoint']} is unfinished (finished: false, epoch "
            f"{info['epochs_run']}, best epoch {info['best_epoch']}): evaluated as it stands")


def say_unfinished(unfinished: Mapping[str, Mapping[str, Any]], said: MutableSet[str] | None = None,
                   file: TextIO | None = None) -> None:
    """Print :func:`unfinished_checkpoint_line` for each entry (label -> info) to ``file``
    (default stderr), once per checkpoint folder: folders already in ``said`` are skipped,
    and the ones printed are added to it."""
    for label, info in unfinished.items():
        if said is not None:
            if info["checkpoint"] in said:
                continue
            said.add(str(info["checkpoint"]))
        print(unfinished_checkpoint_line(label, info), file=file if file is not None else sys.stderr)


def all_diverged_notice(rows: Iterable[Mapping[str, Any]], clip: str | None = None) -> list[str]:
    """One line per plant none of whose runs stabilised a single simulation.

    Args:
        rows: one per (run, method): ``plant``, ``method`` and ``stabilised_fraction``
            (in [0, 1]; a row without it is skipped), as in ``wncs sweep``'s
            ``results.csv`` or ``wncs evaluate``'s metrics.
        clip: the ``--clip`` the runs used, where they all share one; with ``range`` on a
            plant whose transmission folds inside its control range (its monotone branch
            is narrower), the line names ``--clip monotone``.

    Returns:
        The lines (empty when some simulation of every plant stabilised).
    """
    by_plant: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        try:
            float(row["stabilised_fraction"])
        except (KeyError, TypeError, ValueError):
            continue
        by_plant.setdefault(str(row["plant"]), []).append(row)
    lines = []
    for plant, prows in by_plant.items():
        if any(float(r["stabilised_fraction"]) > 0 for r in prows):
            continue
        methods = ", ".join(dict.fromkeys(str(r["method"]) for r in prows))
        line = (f"note: {plant}: no simulation stabilised in any of the {len(prows)} run(s) "
                f"({methods}): these settings make it diverge")
        if clip == "range" and _folds(plant):
            line += (" (with --clip range, the default, the controllers command past the fold of "
                     "its transmission; --clip monotone keeps them on its monotone branch)")
        lines.append(line)
    return lines


def _folds(plant_name: str) -> bool:
    """Whether the plant's transmission is monotone on a narrower range than its controls."""
    import numpy as np

    from wncs_mj.errors import WncsError
    from wncs_mj.plants import load_plant

    try:
        p = load_plant(plant_name, nthread=1)
    except WncsError:
        return False
    return bool(np.any(np.asarray(p.monotone_control_high) < np.asarray(p.control_high))
                or np.any(np.asarray(p.monotone_control_low) > np.asarray(p.control_low)))
