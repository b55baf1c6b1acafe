"""One-line notices a command prints where the numbers alone would mislead a first-time
reader: every simulation of a plant diverged at the settings run, or a learned method was
evaluated from an unfinished (interrupted) checkpoint, or with an error model fitted under
other loop settings than the run's.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Mapping, MutableSet
from pathlib import Path
from typing import Any, TextIO

__all__ = ["all_diverged_notice", "error_model_mismatches", "error_model_mismatch_line", "say_mismatches",
           "unfinished_checkpoints", "unfinished_checkpoint_line", "say_unfinished"]


def unfinished_checkpoints(methods: Iterable[str], checkpoints: Path) -> dict[str, dict[str, Any]]:
    """The learned ``methods`` whose checkpoint under ``checkpoints`` (a plant's folder of
    ``<method>/`` checkpoints) records ``finished: false`` (an interrupted ``wncs train``):
    method -> {"checkpoint": folder, "epochs_run", "best_epoch"}. A method without a
    checkpoint there is left out (evaluating it refuses on its own)."""
    from wncs_mj.control.registry import checkpoint_dir, learned

    out: dict[str, dict[str, Any]] = {}
    methods = learned(tuple(methods))
    if not methods:  # an oracle-only run: no checkpoint to read, and no torch import for it
        return out
    from wncs_mj.koopman.checkpoint import META_FILE, read_meta

    for m in methods:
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


def _say_once(entries: Mapping[str, Mapping[str, Any]], line: Callable[[str, Mapping[str, Any]], str],
              key: str, said: MutableSet[str] | None, file: TextIO | None) -> None:
    """Print ``line(label, info)`` for each entry to ``file`` (default stderr), once per
    ``info[key]``: keys already in ``said`` are skipped, and the ones printed are added."""
    for label, info in entries.items():
        if said is not None:
            if str(info[key]) in said:
                continue
            said.add(str(info[key]))
        print(line(label, info), file=file if file is not None else sys.stderr)


def say_unfinished(unfinished: Mapping[str, Mapping[str, Any]], said: MutableSet[str] | None = None,
                   file: TextIO | None = None) -> None:
    """Print :func:`unfinished_checkpoint_line` for each entry (label -> info) to ``file``
    (default stderr), once per checkpoint folder: folders already in ``said`` are skipped,
    and the ones printed are added to it."""
    _say_once(unfinished, unfinished_checkpoint_line, "checkpoint", said, file)


def error_model_mismatches(methods: Iterable[str], checkpoints: Path, plant: Any,
                           settings: Any) -> dict[str, dict[str, Any]]:
    """The learned ``methods`` whose error model (under ``checkpoints``, a plant's folder of
    ``<method>/`` checkpoints) was fitted under other loop settings than ``settings`` (an
    :class:`~wncs_mj.loop.EvaluationConfig`, read for
    :data:`~wncs_mj.koopman.kinds.ERROR_MODEL_SETTINGS`: clip, decode, feedforward):
    method -> {"error_model": file, "fitted_under", "evaluated_under"}, each holding only
    the settings that differ. E_hat is then the error of plans other than the loop's, and
    the scheduler's bound is off by that. Two clips whose bounds coincide on ``plant`` (every
    monotone transmission) do not differ; a method without an error model is left out.
    ``plant``: a :class:`~wncs_mj.plants.Plant` or its name, loaded only where two clip
    names differ (oracle-only runs import no torch here)."""
    from wncs_mj.control.registry import checkpoint_dir, learned

    if not learned(tuple(methods)):
        return {}
    import numpy as np

    from wncs_mj.control.base import clip_limits
    from wncs_mj.control.koopman_lqr import error_model_settings
    from wncs_mj.koopman.checkpoint import ERROR_MODEL_FILE
    from wncs_mj.koopman.kinds import ERROR_MODEL_SETTINGS
    from wncs_mj.plants import load_plant

    def same(key: str, fitted: str, evaluated: str) -> bool:
        nonlocal plant
        if key == "clip" and fitted != evaluated:
            if isinstance(plant, str):
                plant = load_plant(plant)
            return all(np.array_equal(a, b) for a, b in zip(clip_limits(plant, fitted), clip_limits(plant, evaluated)))
        return fitted == evaluated

    out: dict[str, dict[str, Any]] = {}
    for m in learned(tuple(methods)):
        ckpt = checkpoint_dir(Path(checkpoints), m)
        fitted = error_model_settings(ckpt)
        differ = [k for k in ERROR_MODEL_SETTINGS
                  if k in fitted and not same(k, fitted[k], str(getattr(settings, k)))]
        if differ:
            out[m] = {"error_model": str(Path(ckpt) / ERROR_MODEL_FILE),
                      "fitted_under": {k: fitted[k] for k in differ},
                      "evaluated_under": {k: str(getattr(settings, k)) for k in differ}}
    return out


def error_model_mismatch_line(label: str, info: Mapping[str, Any]) -> str:
    """The line said for an entry of :func:`error_model_mismatches`, with the refit command."""
    fitted = ", ".join(f"--{k} {v}" for k, v in info["fitted_under"].items())
    evaluated = " ".join(f"--{k} {v}" for k, v in info["evaluated_under"].items())
    return (f"{label}: error model {info['error_model']} was fitted under {fitted}, evaluated under "
            f"{evaluated.replace(' --', ', --')}: refit with `wncs fit-error --checkpoint "
            f"{Path(info['error_model']).parent} {evaluated}`")


def say_mismatches(mismatched: Mapping[str, Mapping[str, Any]], said: MutableSet[str] | None = None,
                   file: TextIO | None = None) -> None:
    """Print :func:`error_model_mismatch_line` for each entry, once per (file, settings)
    where ``said`` is given (as :func:`say_unfinished`)."""
    keyed = {label: {**info, "said_as": f"{info['error_model']} {info['evaluated_under']}"}
             for label, info in mismatched.items()}
    _say_once(keyed, error_model_mismatch_line, "said_as", said, file)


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
