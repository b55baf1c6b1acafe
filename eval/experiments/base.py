"""Machinery shared by the experiment modules: results, atomic files, config hashes,
cached closed-loop evaluations and figure helpers.

An experiment module defines ``NAME`` (the paper's figure/table label), ``TITLE``,
a frozen ``Config`` dataclass and ``run(config, out_dir, progress) -> ExperimentResult``.
:func:`run_experiment` wraps ``run`` so finished work whose configuration (and the
checkpoints it reads) is unchanged is loaded instead of recomputed.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Iterable, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wncs_mj.atomic import atomic_write_bytes, atomic_write_csv, atomic_write_text  # noqa: F401  (re-exported)
from wncs_mj.validation import check_choice, check_finite, check_int, check_nonempty_tuple  # noqa: F401  (re-exported)

from wncs_mj.control.registry import checkpoint_dir, learned, plant_checkpoints  # noqa: E402
from wncs_mj.control.registry import missing_checkpoints as registry_missing  # noqa: E402
from wncs_mj.errors import CheckpointError, ConfigError  # noqa: E402
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, resolve_checkpoints, run_evaluation  # noqa: E402
from wncs_mj.loop.metrics import per_simulation  # noqa: E402
from wncs_mj.plugins import plugin_identity  # noqa: E402

RESULT_SUFFIX = ".result.json"
RESULT_FORMAT = 3
"""Bump when the stored result's layout changes (forces recomputation)."""

Row = dict[str, Any]


@dataclass
class ExperimentResult:
    """What one experiment measured, as stored beside its CSV files.

    Attributes:
        name: the experiment's name (= the paper's label).
        title: one line saying what it shows.
        config: the experiment's configuration as JSON-ready data.
        config_hash: sha256 over ``config`` and the fingerprint of what it reads.
        tables: table name -> rows (each a flat dict); every table is one CSV.
        files: file role -> file name relative to the output folder ("csv:<table>",
            "png:<figure>").
        summary: flat key -> number/string: the values the report quotes (keys match
            :mod:`wncs_apps.eval.paper_numbers` where the paper prints the same quantity).
        verdicts: plain sentences: does the paper's claim hold here, and why not.
        notes: settings the reader needs (path loss used, sizes, substitutions).
        elapsed_s: wall time of the computation in s.
        unfinished_checkpoints: ``plant/method`` -> {checkpoint, epochs_run, best_epoch} of
            every checkpoint recording ``finished: false`` that the experiment evaluated
            (stored only when there is one, so other results keep their layout).
        error_model_mismatches: label -> info of the runs that served an error model
            under loop settings other than its fit's (:attr:`EvaluationCache.mismatched`;
            stored only when there is one).
        skipped: True when loaded from a previous run rather than computed.
    """

    name: str
    title: str
    config: dict[str, Any]
    config_hash: str
    tables: dict[str, list[Row]] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    verdicts: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    unfinished_checkpoints: dict[str, dict[str, Any]] = field(default_factory=dict)
    error_model_mismatches: dict[str, dict[str, Any]] = field(default_factory=dict)
    skipped: bool = False

    def to_json_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("skipped")
        for optional in ("unfinished_checkpoints", "error_model_mismatches"):
            if not d[optional]:
                d.pop(optional)
        d["format"] = RESULT_FORMAT
        from wncs_mj import OUTPUT_SCHEMA_VERSION

        d["schema_version"] = OUTPUT_SCHEMA_VERSION
        return _jsonable(d)

    @classmethod
    def from_json_dict(cls, d: Mapping[str, Any]) -> "ExperimentResult":
        keys = {f.name for f in dataclasses.fields(cls)} - {"skipped"}
        return cls(**{k: d[k] for k in keys if k in d}, skipped=True)


# ---------------------------------------------------------------- hashing, files


def _jsonable(obj: Any) -> Any:
    """Plain JSON types (tuples -> lists, paths -> str, numpy -> Python, NaN kept)."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def config_dict(config: Any) -> dict[str, Any]:
    """A frozen dataclass config as JSON-ready data."""
    return _jsonable(dataclasses.asdict(config))


def stable_hash(data: Any) -> str:
    """sha256 (hex) of the canonical JSON of ``data``."""
    text = json.dumps(_jsonable(data), sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def folder_hash(folder: Path) -> str:
    """sha256 over the relative names and bytes of every file under ``folder``
    ("missing" when it holds no file)."""
    folder = Path(folder)
    files = sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []
    if not files:
        return "missing"
    h = hashlib.sha256()
    for p in files:
        h.update(str(p.relative_to(folder)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def checkpoint_fingerprint(plants: Iterable[str], methods: Iterable[str],
                           root: Path | None = None) -> dict[str, str]:
    """:func:`folder_hash` of every ``<root>/<plant>/<method>/`` (root default: the
    shipped ``checkpoints/``). A retrained or newly shipped checkpoint changes the
    fingerprint, so experiments that read it are rerun rather than loaded.
    """
    return {f"{plant}/{method}": folder_hash(checkpoint_dir(plant_checkpoints(root, plant), method))
            for plant in sorted(set(plants)) for method in learned(sorted(set(methods)))}


def tidy_rows(rows: Sequence[Row]) -> list[Row]:
    """A side-by-side table (columns ``<quantity>@<setting>``: ``sc_per_1000@delta=0.3``,
    ``stabilised@cartpole``) as a tidy one, for its CSV: one row per original row and
    setting, the setting a column (``delta`` = 0.3 for ``delta=0.3``, else ``setting`` =
    the suffix) and the quantities under their own names; a table without such columns
    unchanged. The report still shows the side-by-side form."""
    if not rows or not any("@" in k for k in rows[0]):
        return list(rows)
    ids = [k for k in rows[0] if "@" not in k]
    suffixes = list(dict.fromkeys(k.split("@", 1)[1] for r in rows for k in r if "@" in k))
    out: list[Row] = []
    for r in rows:
        for suffix in suffixes:
            cols = {k.split("@", 1)[0]: v for k, v in r.items() if "@" in k and k.split("@", 1)[1] == suffix}
            if not cols:
                continue
            key, _, value = suffix.partition("=")
            setting: Row = {key: _number_or_text(value)} if value else {"setting": suffix}
            out.append({**{k: r[k] for k in ids}, **setting, **cols})
    columns = list(dict.fromkeys(k for row in out for k in row))
    return [{c: row.get(c, math.nan) for c in columns} for row in out]


def _number_or_text(text: str) -> Any:
    try:
        return float(text)
    except ValueError:
        return text


def write_csv(path: Path, rows: Sequence[Row]) -> None:
    """Write rows (dicts with the same keys, in order) as CSV, atomically, floats as their
    ``repr`` (:func:`wncs_mj.atomic.atomic_write_csv`)."""
    atomic_write_csv(path, rows, fmt=_fmt)


def _fmt(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return v


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def figure_png(fig: "plt.Figure") -> bytes:
    """The PNG every figure is saved as (120 dpi, tight bounding box)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    return buf.getvalue()


def save_figure(fig: "plt.Figure", path: Path) -> None:
    """Save a matplotlib figure as PNG atomically and close it."""
    png = figure_png(fig)
    plt.close(fig)
    atomic_write_bytes(path, png)


def _draw_pickled(data: bytes, rc: Mapping[str, Any]) -> bytes:
    """:func:`figure_png` of a pickled figure under the rcParams ``rc`` (the renderer
    process's task)."""
    import pickle

    matplotlib.rcParams.update(rc)
    fig = pickle.loads(data)
    try:
        return figure_png(fig)
    finally:
        plt.close(fig)


class FigureRenderer:
    """Draws PNGs (and runs :meth:`call`) in one background process, so that ``wncs
    reproduce`` goes on with the next experiment's closed loops while the last one's
    figures are drawn (a figure takes about a second to draw here, and the quick preset
    draws 14: 20 s of the driver's time, during which the Ray workers had nothing to run).

    :meth:`submit` pickles the figure (matplotlib figures pickle whole) and the process
    draws it as :func:`save_figure` does, under this process's rcParams; the PNG is the
    same bytes (a test checks). A figure that does not pickle, or whose drawing fails
    there, is drawn in this process instead, where its error shows as it would without a
    renderer. :meth:`after` runs a callback (an experiment's result file, its finished
    marker) once all its PNGs are written: :meth:`poll` writes what has landed,
    :meth:`drain` waits for the rest. Files are written by this process, atomically.
    """

    def __init__(self) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
        self._waiting: list[tuple[list[tuple[Any, bytes, Path]], str, Any]] = []
        self._batch: list[tuple[Any, bytes, Path]] = []
        self.failures: dict[str, str] = {}
        """label -> the error of a figure that could not be drawn (its result not marked finished)."""

    def submit(self, fig: "plt.Figure", path: Path) -> None:
        """Draw ``fig`` to ``path`` (PNG) in the background and close it here."""
        import pickle

        try:
            data = pickle.dumps(fig)
        except Exception:  # e.g. a lambda formatter: draw it here
            save_figure(fig, path)
            return
        rc = {k: v for k, v in matplotlib.rcParams.items()
              if not k.startswith("backend") and matplotlib.rcParamsDefault.get(k) != v}
        try:
            future = self._pool.submit(_draw_pickled, data, rc)
        except RuntimeError:  # the process died (BrokenProcessPool) or was shut down: draw it here
            save_figure(fig, path)
            return
        plt.close(fig)
        self._batch.append((future, data, Path(path)))

    def call(self, function: Any, *args: Any) -> Any:
        """A future of ``function(*args)`` run in the renderer's process, before the figures
        submitted after it (work of the driver's own that needs nothing of this run, e.g.
        a recording); None where the process is gone (the caller runs it itself)."""
        try:
            return self._pool.submit(function, *args)
        except RuntimeError:  # BrokenProcessPool, or shut down
            return None

    def after(self, label: str, done: Any) -> None:
        """Call ``done()`` once every figure submitted since the last call is written; a
        figure that cannot be drawn anywhere records its error under ``label`` in
        :attr:`failures` instead (and ``done`` is not called)."""
        self._waiting.append((self._batch, label, done))
        self._batch = []

    def poll(self, wait: bool = False) -> None:
        """Write the PNGs that have landed and run the callbacks whose figures are all
        written, in submission order (``wait``: wait for all of them)."""
        while self._waiting:
            figs, label, done = self._waiting[0]
            if not wait and not all(f.done() for f, _, _ in figs):
                return
            self._waiting.pop(0)
            try:
                for fut, data, path in figs:
                    try:
                        png = fut.result()
                    except Exception:  # drawn here instead (this process's rcParams already), so a
                        png = _draw_pickled(data, {})  # figure's own error shows here
                    atomic_write_bytes(path, png)
            except Exception as exc:
                self.failures[label] = f"figure {path.name}: {type(exc).__name__}: {exc}"
                continue
            done()

    def drain(self) -> None:
        """Wait for every figure and callback (:meth:`poll` with ``wait``)."""
        self.poll(wait=True)

    def close(self) -> None:
        """Stop the process; what is still queued is dropped (call :meth:`drain` first to
        keep it): an interrupted run leaves those experiments without their finished
        marker, and a rerun redraws them from the cached closed loops."""
        self._pool.shutdown(wait=True, cancel_futures=True)


def finish(result: ExperimentResult, out_dir: Path, figures: Mapping[str, "plt.Figure"],
           cache: "EvaluationCache | None" = None) -> ExperimentResult:
    """Write every table as CSV and every figure as PNG under ``out_dir``.

    The main table (named like the experiment) is ``<name>.csv``, others
    ``<name>_<table>.csv``; figures likewise (``<figure>.png``). The result JSON is
    written last by :func:`run_experiment`, so a crash leaves no finished marker. Where
    ``cache.renderer`` is set the figures are drawn by it (:class:`FigureRenderer`) and
    the result JSON waits for them.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    try:
        for table, rows in result.tables.items():
            fname = f"{result.name}.csv" if table == result.name else f"{result.name}_{table}.csv"
            write_csv(out_dir / fname, tidy_rows(rows))
            written.append(out_dir / fname)
            result.files[f"csv:{table}"] = fname
        renderer = cache.renderer if cache is not None else None
        for fig_name, fig in figures.items():
            fname = f"{fig_name}.png"
            if renderer is not None:
                renderer.submit(fig, out_dir / fname)
            else:
                save_figure(fig, out_dir / fname)
                written.append(out_dir / fname)
            result.files[f"png:{fig_name}"] = fname
    except OSError:
        # a write failed (a full disk): no half of this experiment's files stays behind
        # without its result marker (its closed-loop runs stay cached for the rerun)
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return result


# ---------------------------------------------------------------- running with skip


def code_hash() -> str:
    """sha256 of the experiment modules' source: changed analysis code reruns the
    experiments (cheaply: their closed-loop runs stay cached under ``_evaluations/``)."""
    h = hashlib.sha256()
    # the shared figure helpers (eval/figures.py) draw every PNG: changing them redraws
    for p in [*sorted(Path(__file__).parent.glob("*.py")), Path(__file__).parent.parent / "figures.py"]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def experiment_fingerprint(module: ModuleType, config: Any) -> dict[str, Any]:
    """What the stored result depends on: the config, the checkpoints it reads and the
    experiment code."""
    reads = getattr(module, "checkpoints_read", None)
    fp: dict[str, Any] = {"experiment": module.NAME, "config": config_dict(config),
                          "format": RESULT_FORMAT, "code": code_hash()}
    if reads is not None:
        plants, methods, root = reads(config)
        fp["checkpoints"] = checkpoint_fingerprint(plants, methods, root)
    for plants, methods, root in getattr(module, "more_checkpoints_read", lambda c: [])(config):
        fp.setdefault("more_checkpoints", {})[str(root)] = checkpoint_fingerprint(plants, methods, root)
    return fp


def result_path(out_dir: Path, name: str) -> Path:
    return Path(out_dir) / f"{name}{RESULT_SUFFIX}"


def load_finished(module: ModuleType, config: Any, out_dir: Path) -> ExperimentResult | None:
    """The stored result if it exists, matches the config hash and its files exist."""
    path = result_path(out_dir, module.NAME)
    if not path.is_file():
        return None
    try:
        stored = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    want = stable_hash(experiment_fingerprint(module, config))
    if stored.get("format") != RESULT_FORMAT or stored.get("config_hash") != want:
        return None
    result = ExperimentResult.from_json_dict(stored)
    if not all((Path(out_dir) / f).is_file() for f in result.files.values()):
        return None
    return result


def run_experiment(module: ModuleType, config: Any, out_dir: Path, progress: bool = True,
                   force: bool = False, cache: "EvaluationCache | None" = None) -> ExperimentResult:
    """Run one experiment, or load it when finished with the same configuration.

    Writes ``<out_dir>/<name>.result.json`` (config hash + result) atomically after
    the CSV and PNG files, so it marks finished work. ``cache`` (default: a fresh
    :class:`EvaluationCache` under ``out_dir`` refreshing when ``force``) is shared
    by experiments that run the same evaluations.
    """
    out_dir = Path(out_dir)
    if not force:
        done = load_finished(module, config, out_dir)
        if done is not None:
            return done
    t0 = time.perf_counter()
    if cache is None:
        cache = EvaluationCache.under(out_dir, refresh=force)
    earlier, cache.unfinished = cache.unfinished, {}  # collect this experiment's own
    earlier_mismatched, cache.mismatched = cache.mismatched, {}
    try:
        result: ExperimentResult = module.run(config, out_dir, progress, cache)
    except BaseException:
        if cache.renderer is not None:  # its figures, if any, are not another's
            cache.renderer.after(module.NAME, lambda: None)
        raise
    finally:
        used, cache.unfinished = cache.unfinished, {**earlier, **cache.unfinished}
        mismatched, cache.mismatched = cache.mismatched, {**earlier_mismatched, **cache.mismatched}
    result.unfinished_checkpoints = dict(used)
    result.error_model_mismatches = dict(mismatched)
    if used:
        result.notes.append("Unfinished checkpoints (finished: false, evaluated as they stand): "
                            + ", ".join(f"{k} ({v['checkpoint']})" for k, v in used.items()) + ".")
    result.elapsed_s = time.perf_counter() - t0
    result.config_hash = stable_hash(experiment_fingerprint(module, config))
    result.skipped = False

    def mark_finished() -> None:
        atomic_write_text(result_path(out_dir, module.NAME),
                          json.dumps(result.to_json_dict(), indent=1, allow_nan=True))

    if cache.renderer is not None:  # after its figures (the result is complete already)
        cache.renderer.after(module.NAME, mark_finished)
    else:
        mark_finished()
    return result


def new_result(module_name: str, title: str, config: Any) -> ExperimentResult:
    return ExperimentResult(name=module_name, title=title, config=config_dict(config),
                            config_hash="")


# ---------------------------------------------------------------- evaluation settings


class EvaluationView:
    """Read-only views of an experiment Config's ``evaluation`` (an
    :class:`EvaluationConfig`): each loop setting is spelled once, in the evaluation
    config, and read as ``config.sims``, ``config.V``, ... by the analysis and figure
    code. The evaluation's ``plant``, ``methods`` and ``checkpoints`` are replaced per run
    by the experiment's subject (its plant(s), method(s) and checkpoints root); its
    other fields are every run's settings except the experiment's swept ones."""

    evaluation: EvaluationConfig

    @property
    def sims(self) -> int:
        """Simulations per run."""
        return self.evaluation.sims

    @property
    def steps(self) -> int:
        """Control steps T per simulation."""
        return self.evaluation.steps

    @property
    def seed(self) -> int:
        """Root seed of every run."""
        return self.evaluation.seed

    @property
    def V(self) -> float:  # noqa: N802  (the paper's symbol)
        """Drift-plus-penalty weight."""
        return self.evaluation.V

    @property
    def outage(self) -> float:
        """Outage threshold (where not swept)."""
        return self.evaluation.outage

    @property
    def kappa(self) -> float:
        """Rician K-factor (where not swept)."""
        return self.evaluation.kappa

    @property
    def nc(self) -> int:
        """Planned actions N_c per command packet."""
        return self.evaluation.nc

    @property
    def snr_db(self) -> float:
        """SNR threshold gamma0 in dB (where not swept)."""
        return self.evaluation.snr_db

    @property
    def delta(self) -> float:
        """Prediction-error threshold delta in state units (where not swept)."""
        return self.evaluation.delta

    @property
    def path_loss_db(self) -> float:
        """Extra path loss in dB."""
        return self.evaluation.path_loss_db

    @property
    def battery_j(self) -> float:
        """Initial battery p_b,0 in J."""
        return self.evaluation.battery_j

    @property
    def clip(self) -> str:
        """The controllers' clip mode of the main runs."""
        return self.evaluation.clip

    @property
    def ca_failure_start(self) -> int:
        """First step of forced CA failures."""
        return self.evaluation.ca_failure_start


def check_evaluation(config: Any) -> None:
    """``config.evaluation`` must be an :class:`EvaluationConfig` (validated on construction)."""
    if not isinstance(getattr(config, "evaluation", None), EvaluationConfig):
        raise ConfigError(f"evaluation={getattr(config, 'evaluation', None)!r}: expected an EvaluationConfig")


def run_settings(evaluation: EvaluationConfig, **changes: Any) -> dict[str, Any]:
    """The ``EvaluationConfig`` keywords of one run: ``evaluation`` with ``changes``
    (validated: an unknown field or a bad value raises ConfigError)."""
    names = {f.name for f in dataclasses.fields(EvaluationConfig)}
    bad = sorted(set(changes) - names)
    if bad:
        raise ConfigError(f"unknown evaluation setting(s) {', '.join(bad)}: accepted are {', '.join(sorted(names))}")
    cfg = dataclasses.replace(evaluation, **changes)
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}


def with_seed(config: Any, seed: int) -> Any:
    """``config`` with its root seed replaced: in its ``evaluation`` where it carries one,
    else its own ``seed`` field (the error-sampling experiment)."""
    if isinstance(getattr(config, "evaluation", None), EvaluationConfig):
        return dataclasses.replace(config, evaluation=dataclasses.replace(config.evaluation, seed=seed))
    return dataclasses.replace(config, seed=seed)


def with_evaluation(config_cls: type, settings: Mapping[str, Any]) -> Any:
    """``config_cls(**settings)`` where keys naming :class:`EvaluationConfig` fields (and
    not the experiment's own) override the class's default ``evaluation``, and an
    ``evaluation`` mapping does the same: presets stay flat data."""
    own = {f.name for f in dataclasses.fields(config_cls)}
    if "evaluation" not in own:
        return config_cls(**settings)
    ev_names = {f.name for f in dataclasses.fields(EvaluationConfig)}
    settings = dict(settings)
    ev = settings.pop("evaluation", None)
    overrides: dict[str, Any] = dict(ev) if isinstance(ev, Mapping) else {}
    for k in list(settings):
        if k not in own and k in ev_names:
            overrides[k] = settings.pop(k)
    default_ev = ev if isinstance(ev, EvaluationConfig) else next(
        f.default for f in dataclasses.fields(config_cls) if f.name == "evaluation")
    if overrides:
        settings["evaluation"] = EvaluationConfig(**{**dataclasses.asdict(default_ev), **overrides})
    elif isinstance(ev, EvaluationConfig):
        settings["evaluation"] = ev
    return config_cls(**settings)


# ---------------------------------------------------------------- closed-loop runs


@dataclass
class EvaluationCache:
    """Where cached closed-loop runs live and whether to recompute them.

    Attributes:
        folder: the cache folder (None: no cache).
        refresh: recompute every cached run once (``--force``): a stored run is used
            only if this cache computed it.
        fresh: keys computed by this cache (filled by :func:`evaluate`).
        executor: where closed-loop runs execute (:mod:`wncs_apps.eval.executor`; None: in this
            process, today's single call per evaluation).
        block_sims: simulations per block (None: one block per method; part of the
            cache key when set, see :mod:`wncs_apps.eval.executor`).
        blocks_run, blocks_loaded: blocks :func:`evaluate_many` computed here, and
            finished blocks of an interrupted run it loaded instead.
        unfinished: ``plant/method`` -> {checkpoint, epochs_run, best_epoch} of the
            checkpoints recording ``finished: false`` that evaluations through this cache
            used (:func:`note_unfinished`; each is said once, in one line).
        unfinished_said: the checkpoint folders already said.
        mismatched: ``plant/method`` -> {error_model, fitted_under, evaluated_under, ...}
            per distinct setting: runs that serve an error model under loop settings
            other than its fit's (deliberately, in the mapped cells); listed once in the
            report and the sweep's manifest, never printed as advice to refit shipped files.
        renderer: draws the figures in the background (:class:`FigureRenderer`; None:
            each is drawn where :func:`finish` is called). Whoever sets it drains it
            before reading the files.
    """

    folder: Path | None
    refresh: bool = False
    fresh: set[str] = field(default_factory=set)
    executor: Any = None
    block_sims: int | None = None
    blocks_run: int = 0
    blocks_loaded: int = 0
    unfinished: dict[str, dict[str, Any]] = field(default_factory=dict)
    unfinished_said: set[str] = field(default_factory=set)
    mismatched: dict[str, dict[str, Any]] = field(default_factory=dict)
    renderer: FigureRenderer | None = None

    @classmethod
    def under(cls, out_dir: Path, refresh: bool = False) -> "EvaluationCache":
        """The cache of an output folder: ``<out_dir>/_evaluations``."""
        return cls(cache_dir_for(out_dir), refresh)


def note_unfinished(cache: EvaluationCache, plant: str, methods: Iterable[str],
                    checkpoints: Path, settings: EvaluationConfig | None = None) -> None:
    """Record in ``cache.unfinished`` the learned ``methods`` of ``plant`` whose checkpoint
    (under the plant's folder ``checkpoints``) is unfinished, saying each in one line on
    stderr the first time (:func:`wncs_mj.notices.say_unfinished`, as ``wncs evaluate``).
    With the run's ``settings``, an error model fitted under other loop settings is
    recorded in ``cache.mismatched`` (the report lists them once)."""
    from wncs_mj.notices import error_model_mismatches, say_unfinished, unfinished_checkpoints

    found = {f"{plant}/{m}": info for m, info in unfinished_checkpoints(methods, checkpoints).items()}
    say_unfinished(found, cache.unfinished_said)
    cache.unfinished.update(found)
    if settings is not None:
        mismatched = error_model_mismatches(methods, checkpoints, plant, settings)
        for m, info in mismatched.items():  # named by the plant's stem, one entry per setting
            evaluated = ", ".join(f"{k} {v}" for k, v in info["evaluated_under"].items())
            cache.mismatched.setdefault(f"{plant_label(plant)}/{m} ({evaluated})", dict(info))


def evaluate(settings: Mapping[str, Any], cache: EvaluationCache, progress: bool,
             on_block: Any = None, require: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """Run ``run_evaluation`` with ``EvaluationConfig(**settings)``; summarised per method.

    Results are cached as JSON under ``cache.folder`` keyed by the settings and the
    fingerprint of the checkpoints read, so experiments sharing a run (e.g. the
    kappa/SNR sweeps) and reruns after an interruption do not recompute it.
    ``on_block`` (a recorder) disables the cache: the recording needs the run.
    ``require``: metric keys the caller reads; a cached run stored before the loop
    computed one of them is recomputed rather than read as missing.
    """
    if on_block is None and (cache.executor is not None or cache.block_sims is not None):
        return evaluate_many([settings], cache, progress, require)[0]
    cfg = EvaluationConfig(**settings)
    note_unfinished(cache, cfg.plant, cfg.methods, resolve_checkpoints(cfg, cfg.plant), cfg)
    path, key = _cache_entry(cfg, cache)
    if on_block is None:
        hit = _cached(path, key, cache, cfg, require)
        if hit is not None:
            return hit
    result = run_evaluation(prepare_evaluation(cfg), on_block=on_block, progress=progress)
    out = {m: _summarise(result, m, cfg) for m in cfg.methods}
    _store(path, key, cfg, out, cache)
    return out


def _summarise(result: Any, method: str, cfg: EvaluationConfig) -> dict[str, Any]:
    """The cached summary of one method: metrics and :func:`per_simulation`."""
    return {"metrics": {k: float(v) for k, v in result.metrics[method].items()},
            **per_simulation(result.traces[method], cfg.lam, divergence_cost=cfg.divergence_cost)}


def _cache_entry(cfg: EvaluationConfig, cache: EvaluationCache) -> tuple[Path | None, str]:
    """(cache file or None, key) of an evaluation: the settings, the checkpoints read
    and, when set, the block size."""
    folder = resolve_checkpoints(cfg, cfg.plant)
    ident: dict[str, Any] = {"evaluation": cfg.to_dict(), "format": RESULT_FORMAT,
                             "checkpoints": {m: folder_hash(checkpoint_dir(folder, m))
                                             for m in learned(cfg.methods)}}
    plugins = plugin_identity(cfg, builtins=False)  # an edited plug-in (or its data file) is a new key
    if plugins:
        ident["plugins"] = plugins
    if cache.block_sims is not None and cache.block_sims < cfg.sims:
        ident["block_sims"] = int(cache.block_sims)
    key = stable_hash(ident)
    return (Path(cache.folder) / f"{key}.json" if cache.folder is not None else None), key


def _cached(path: Path | None, key: str, cache: EvaluationCache, cfg: EvaluationConfig,
            require: Sequence[str] = ()) -> dict[str, dict[str, Any]] | None:
    """The stored summary of ``key`` if usable and it carries every ``require`` metric
    for each of ``cfg.methods`` (else None: recompute)."""
    usable = not cache.refresh or key in cache.fresh
    # bounded_fraction came with the noise-derived settle tolerance: older entries rerun
    require = (*require, "bounded_fraction")
    if path is not None and usable and path.is_file():
        try:
            stored = json.loads(path.read_text())["methods"]
            if all(k in stored[m]["metrics"] for m in cfg.methods for k in require):
                return stored
        except (OSError, json.JSONDecodeError, KeyError):
            pass
    return None


def _store(path: Path | None, key: str, cfg: EvaluationConfig, out: Mapping[str, Any],
           cache: EvaluationCache) -> None:
    """Write a cache entry atomically (only the driver calls this: one owner per key)."""
    if path is not None:
        atomic_write_text(path, json.dumps({"config": cfg.to_dict(), "methods": out},
                                           allow_nan=True))
        cache.fresh.add(key)


BLOCK_FORMAT = 1
"""Bump when a stored block's layout changes (its blocks are then recomputed)."""


def _block_path(path: Path | None, block: Any) -> Path | None:
    """Where a finished block of the cache entry ``path`` is kept until its whole
    entry is stored: ``<key>.blocks/<method>.<start>-<stop>.pkl`` (None: no cache)."""
    if path is None:
        return None
    return path.with_suffix(".blocks") / f"{block.method}.{block.start}-{block.stop}.pkl"


def _store_block(path: Path | None, result: Any) -> None:
    """Write one finished block's result atomically (the driver only, as it lands)."""
    if path is not None:
        import pickle

        atomic_write_bytes(path, pickle.dumps({"format": BLOCK_FORMAT, "result": result},
                                              protocol=pickle.HIGHEST_PROTOCOL))


def _load_block(path: Path | None) -> Any:
    """A block stored by :func:`_store_block` (None when absent or unreadable: rerun it).
    The file is this cache's own, written by this driver (its key names the settings and
    checkpoints), so it is trusted like the JSON entries beside it."""
    if path is None or not path.is_file():
        return None
    import pickle

    try:
        stored = pickle.loads(path.read_bytes())
    except Exception:  # noqa: BLE001  (a truncated or foreign file: recompute the block)
        return None
    if not isinstance(stored, dict) or stored.get("format") != BLOCK_FORMAT:
        return None
    return stored.get("result")


def _drop_blocks(path: Path | None) -> None:
    """Remove an entry's block files once its summary is stored."""
    if path is not None:
        import shutil

        shutil.rmtree(path.with_suffix(".blocks"), ignore_errors=True)


def evaluate_many(settings_list: Sequence[Mapping[str, Any]], cache: EvaluationCache,
                  progress: bool, require: Sequence[str] = ()) -> list[dict[str, dict[str, Any]]]:
    """:func:`evaluate` of several points at once: the uncached ones are split into
    blocks (point x method x simulations, :func:`wncs_apps.eval.executor.split_blocks`) and handed
    to ``cache.executor`` together (None: the local executor), then merged and cached
    by this process. Each block is written atomically under ``<key>.blocks/`` as it
    lands, so an interrupted run keeps its finished blocks and a rerun computes only the
    missing ones (the block files go once the entry is stored). One progress bar counts
    finished simulations across workers.
    Equal settings are run once. Returns one summary per entry, in order. ``require``:
    as :func:`evaluate`.
    """
    from wncs_apps.eval.executor import LocalExecutor, split_blocks
    from wncs_mj.progress import progress as tqdm  # one line per unit off a terminal
    from wncs_mj.loop import merge_results

    cfgs = [EvaluationConfig(**s) for s in settings_list]
    from wncs_mj.koopman.kinds import ERROR_MODEL_SETTINGS

    for (plant, methods, folder, _), cfg in {
            (c.plant, c.methods, resolve_checkpoints(c, c.plant),
             tuple(getattr(c, k) for k in ERROR_MODEL_SETTINGS)): c for c in cfgs}.items():
        note_unfinished(cache, plant, methods, folder, cfg)
    entries = [_cache_entry(c, cache) for c in cfgs]
    results: dict[str, dict[str, dict[str, Any]]] = {}
    todo: dict[str, EvaluationConfig] = {}
    for cfg, (path, key) in zip(cfgs, entries):
        if key in results or key in todo:
            continue
        hit = _cached(path, key, cache, cfg, require)
        if hit is not None:
            results[key] = hit
            _drop_blocks(path)  # left by a run stopped between storing the entry and this
        else:
            todo[key] = cfg
    if todo:
        for cfg in todo.values():  # a missing checkpoint fails before anything runs
            missing = registry_missing(resolve_checkpoints(cfg, cfg.plant), cfg.methods)
            if missing:
                prepare_evaluation(dataclasses.replace(cfg, sims=1, steps=1))
        paths = {k: p for p, k in entries}
        blocks = [(key, b) for key, cfg in todo.items() for b in split_blocks(cfg, cache.block_sims)]
        parts: dict[int, Any] = {}
        if not cache.refresh:  # blocks an interrupted run finished
            for i, (key, b) in enumerate(blocks):
                got = _load_block(_block_path(paths[key], b))
                if got is not None:
                    parts[i] = got
        missing_idx = [i for i in range(len(blocks)) if i not in parts]
        cache.blocks_loaded += len(parts)
        executor = cache.executor if cache.executor is not None else LocalExecutor()
        bar = tqdm(total=sum(blocks[i][1].sims * blocks[i][1].config.steps for i in missing_idx),
                   unit="sim-step", desc=f"closed loop ({executor.name}, {len(missing_idx)} blocks)",
                   disable=not progress, leave=False, dynamic_ncols=True, fine=True)

        def landed(j: int, b: Any, result: Any) -> None:
            i = missing_idx[j]
            _store_block(_block_path(paths[blocks[i][0]], b), result)
            parts[i] = result
            cache.blocks_run += 1

        try:
            if missing_idx:
                executor.run([blocks[i][1] for i in missing_idx], on_result=landed,
                             on_done=lambda j, b: bar.update(b.sims * b.config.steps))
        finally:
            bar.close()
        for key, cfg in todo.items():
            out = {}
            for m in cfg.methods:
                got = [parts[i] for i, (k, b) in enumerate(blocks) if k == key and b.method == m]
                out[m] = _summarise(merge_results(got), m, cfg)
            results[key] = out
            _store(paths[key], key, cfg, out, cache)
            _drop_blocks(paths[key])
    return [results[key] for _, key in entries]


def prefetch(settings_list: Sequence[Mapping[str, Any]], cache: EvaluationCache, progress: bool,
             require: Sequence[str] = ()) -> None:
    """Run the uncached ``settings_list`` together (:func:`evaluate_many`: under Ray their
    blocks spread over the workers) so that an experiment's :func:`evaluate` calls, made
    one by one as it builds its rows, load them from the cache. Only where the cache has a
    folder and an executor (without one the in-process path runs each as it is asked for);
    a point that cannot run (e.g. a missing checkpoint) is left for its own call, which
    says so where the experiment expects it."""
    if cache.folder is None or cache.executor is None or not settings_list:
        return
    try:
        evaluate_many(settings_list, cache, progress, require)
    except CheckpointError:
        pass


def mechanism_columns(out: Mapping[str, Any]) -> dict[str, float]:
    """The CSV columns saying whether the paper's mechanisms acted in a run (``out``:
    one method's :func:`evaluate` entry): ``error_bound_share`` (share of steps where
    E_hat > delta forced a transmission), ``nonaffine_share`` (share of applied controls
    outside h's affine range), ``clip_share`` (share of applied steps with an input at the
    clip bound: saturation), see :mod:`wncs_mj.loop.metrics`, and the measured link
    outages: ``sc_outage_rate`` = 1 - delivered / scheduled state packets and
    ``ca_outage_rate`` = lost command packets (fading or forced) per step run, both
    pooled over the simulations (equal to the loop's metrics of the same names)."""
    met = out["metrics"]
    sched, deliv = float(met["sc_scheduled"]), float(met["sc_delivered"])
    run = float(np.sum(out["steps_run_per_sim"]))
    return {"error_bound_share": float(met.get("error_bound_share", math.nan)),
            "nonaffine_share": float(met.get("nonaffine_share", math.nan)),
            "clip_share": float(met.get("clip_share", math.nan)),
            "sc_outage_rate": 1.0 - deliv / sched if sched > 0 else math.nan,
            "ca_outage_rate": float(met["ca_failures"]) * int(out["sims"]) / run if run > 0 else math.nan}


DELTA_RULE = ("delta on the model's scale: E_hat(m, beta = V/2) of the evaluated method's own "
              "error model, m the median closed-loop ||x - x0|| of the reference run (the paper's "
              "delta = 0.3 at this experiment's other settings), times each multiple")
"""The rule :func:`model_scale_deltas` applies, for notes."""


def delta_columns(run: Mapping[str, Any], delta: float, names: Mapping[str, str]) -> dict[str, Any]:
    """One run's quantities as side-by-side columns ``<column>@delta=<delta:.3g>``.

    ``names`` maps each column name to the key it is read from in ``run``.
    """
    tag = f"@delta={delta:.3g}"
    return {f"{column}{tag}": run[key] for column, key in names.items()}


def model_scale_deltas(settings: Mapping[str, Any], method: str, multiples: Sequence[float],
                       cache: EvaluationCache, progress: bool) -> tuple[list[float], float, float]:
    """delta values on the error model's own scale (:data:`DELTA_RULE`).

    Args:
        settings: ``EvaluationConfig`` keywords of the reference run (one method).
        method: the method whose error model sets the scale.
        multiples: factors applied to the base value.

    Returns:
        (deltas (state units, one per multiple), base value E_hat(m, V/2), m).
    """
    from wncs_mj.loop import build_loop_controller
    from wncs_mj.plants import load_plant

    cfg = EvaluationConfig(**settings)
    ref = evaluate(settings, cache, progress)[method]
    m = float(ref["metrics"]["x_norm_median"])
    ctrl = build_loop_controller(cfg, load_plant(cfg.plant), method)
    e = float(np.asarray(ctrl.error_model.predict(np.array([m]), np.array([max(cfg.V / 2.0, 1.0)])))[0])
    if not math.isfinite(e) or e <= 0:
        raise ConfigError(f"model-scale delta: E_hat({m:.3g}, {cfg.V / 2:g}) = {e!r} for {method}; "
                          "accepted is a positive finite estimate")
    return [float(k * e) for k in multiples], e, m


def cache_dir_for(out_dir: Path) -> Path:
    return Path(out_dir) / "_evaluations"


# ---------------------------------------------------------------- small helpers


def safe_log10(x: float) -> float:
    """log10 of a positive number; NaN for non-positive or NaN, inf stays inf."""
    if not isinstance(x, (int, float)) or math.isnan(x) or x <= 0:
        return float("nan")
    return math.log10(x)


def fmt(x: Any, digits: int = 4) -> str:
    """A number for prose: 4 significant digits, NaN/inf spelled out."""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}"


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval (low, high) of a binomial share k / n; (nan, nan) for n = 0."""
    if n <= 0:
        return math.nan, math.nan
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def share_text(fraction: float, n: int) -> str:
    """``k/n [low, high]``: a share of n simulations with its 95% Wilson interval."""
    if not math.isfinite(fraction):
        return "nan"
    k = int(round(fraction * n))
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} [{lo:.2f}, {hi:.2f}]"


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """(mean, standard error of the mean) over the finite values; nan where none."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan


PAIRED_LEVEL: float = 0.95
"""Confidence level of :func:`paired_comparison` (a comparison's verdict word rests on it)."""


def paired_comparison(a: Sequence[float], b: Sequence[float],
                      level: float = PAIRED_LEVEL) -> tuple[str, float, float, int]:
    """Is ``a`` below ``b``, beyond the run's own noise? Paired over simulations.

    ``a`` and ``b`` (N,) are one per-simulation metric of two runs that share their
    simulations (the same seed: the same initial states, fading and noise, so row i of
    each is the same simulation). The Student-t interval of the mean of ``a - b`` over
    the rows finite in both (:func:`wncs_apps.eval.report.t_interval`).

    Returns:
        (word, mean difference, half-width of the interval, rows used); word is
        ``"below"`` (the interval lies under 0), ``"above"`` (over 0) or ``"within"``
        (0 inside it, or fewer than 2 rows: the run cannot tell them apart).
    """
    from wncs_apps.eval.report import t_interval

    x, y = np.asarray(a, float), np.asarray(b, float)
    if x.shape != y.shape or x.ndim != 1:
        raise ConfigError(f"paired_comparison: shapes {x.shape} and {y.shape}; accepted two equal (N,)")
    ok = np.isfinite(x) & np.isfinite(y)
    mid, lo, hi = t_interval((x[ok] - y[ok]).tolist(), level)
    half = (hi - lo) / 2 if math.isfinite(lo) else math.nan
    word = "below" if hi < 0 else "above" if lo > 0 else "within"
    return word, mid, half, int(ok.sum())


check_positive_int = check_int
"""Experiments' name for :func:`wncs_mj.validation.check_int`."""


def monotone(values: Sequence[float], increasing: bool = True) -> bool:
    """True when the finite sequence never decreases (or never increases)."""
    v = np.asarray(values, float)
    if v.size < 2 or not np.all(np.isfinite(v)):
        return False
    d = np.diff(v)
    return bool(np.all(d >= 0)) if increasing else bool(np.all(d <= 0))


def plant_label(plant: str) -> str:
    """How outputs name a plant: a registered name as it is, an MJCF file by its stem
    (``/x/double_pendulum_cubic_u3.xml`` -> ``double_pendulum_cubic_u3``)."""
    return Path(plant).stem if plant.lower().endswith(".xml") else plant


def root_path(checkpoints_root: str | None) -> Path | None:
    """The checkpoints root (holding ``<plant>/<method>/``) or None for the shipped one."""
    return Path(checkpoints_root) if checkpoints_root else None


def plant_checkpoints_or_default(checkpoints_root: str | None, plant: str) -> Path | None:
    """``EvaluationConfig.checkpoints`` for one plant: ``<root>/<plant>``, or None (the
    config's default, the shipped folder) when no root is given."""
    root = root_path(checkpoints_root)
    return plant_checkpoints(root, plant) if root is not None else None


def missing_checkpoints(plant: str, methods: Iterable[str],
                        checkpoints_root: str | None) -> list[str]:
    """Learned methods whose ``<root>/<plant>/<method>/`` folder does not exist."""
    return registry_missing(plant_checkpoints(root_path(checkpoints_root), plant), methods)
