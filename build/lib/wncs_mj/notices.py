"""One-line notices a command prints after its results, where the numbers alone would
mislead a first-time reader (every simulation of a plant diverged at the settings run).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["all_diverged_notice"]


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
