"""``wncs sweep``: the cartesian product of ``wncs evaluate`` settings, on an executor.

    wncs sweep GRID.json|GRID.toml --out DIR [--seeds R] [--executor local|ray]
               [--address ADDR] [--workers N] [--block-sims B] [--plugin FILE] [--no-progress]

The grid maps :class:`wncs_mj.loop.EvaluationConfig` field names to a value or a list of
values (swept); ``methods`` is a list of method names run at every point (not swept),
e.g.::

    {"plant": "double_pendulum_cubic", "methods": ["proposed", "oracle"],
     "snr_db": [10, 20, 30], "kappa": [3, 10], "sims": 20, "steps": 200}

Every point is built as an ``EvaluationConfig`` before anything runs, so an unknown key,
a bad value or a missing checkpoint is refused in one line. ``--seeds R`` runs each point
at seeds s, s+1, ..., s+R-1 (s the grid's seed, default 0).

Plug-ins (:mod:`wncs_mj.plugins`): the grid's ``plugins`` key (a list of modules or
``.py`` files, relative to the grid file's folder) and ``--plugin`` are imported before
the grid is checked and in every Ray worker, so their names are accepted as ``methods``,
``sensor_policy`` and ``channel``; ``plugin_options`` (``KIND.KEY`` -> value; a list of
such tables sweeps them) passes options to them. Each plug-in's identity (module,
version, source sha256) is in the manifest and in the cache keys: an edited plug-in
reruns its points.

Writes under DIR: ``results.csv`` (one row per point x seed x method: ``point``, the
swept settings, ``seed``, ``method`` and every metric of ``wncs evaluate --json``),
``manifest.json`` (the grid, every point's config, plant and checkpoint hashes, code
version) and ``_evaluations/`` (one cached run per point x seed, written by the driver
only; each block is written as it finishes). A rerun loads finished points, and the
finished blocks of an interrupted sweep, from ``_evaluations/`` instead of running them.
``DIR/.sweep.lock`` keeps a second sweep from writing the folder at the same time.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

from wncs_apps.eval.executor import add_executor_arguments, make_executor
from wncs_apps.eval.experiments import base
from wncs_mj.atomic import exclusive_lock
from wncs_mj.control.registry import checkpoint_dir
from wncs_mj.errors import ConfigError, WncsError
from wncs_mj.loop import METRIC_KEYS, EvaluationConfig, resolve_checkpoints
from wncs_mj.validation import check_int

CSV_NAME = "results.csv"
LOCK_FILE = ".sweep.lock"
MANIFEST_NAME = "manifest.json"
MAX_POINTS = 100_000
"""Point x seed runs a sweep starts without ``--yes``."""
MAX_SIM_STEPS = 10**9
"""Simulated steps (points x seeds x methods x sims x steps) a sweep starts without ``--yes``."""
NOT_SWEPT = ("methods", "plugins")
"""Grid keys whose list value is one setting, not a list of points."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``wncs sweep``."""
    parser.add_argument("grid", type=Path, metavar="GRID.json|toml",
                        help="EvaluationConfig field -> value or list of values")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--seeds", type=int, default=1, metavar="R",
                        help="seeds per point: s, s+1, ..., s+R-1 (default 1)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument("--plugin", action="append", default=None, metavar="MODULE_OR_FILE", dest="plugins",
                        help="import a plug-in before the grid is read (added to the grid's plugins key; "
                             "imported in every Ray worker too); repeatable")
    parser.add_argument("--yes", action="store_true",
                        help=f"start a grid over {MAX_POINTS:,} point x seed runs or {MAX_SIM_STEPS:.0e} "
                             "sim-steps (default: refused, with the estimate)")
    add_executor_arguments(parser)


def read_grid(path: Path) -> dict[str, Any]:
    """The grid file as a dict (JSON, or TOML by the ``.toml`` suffix)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"grid {path}: no such file")
    try:
        if path.suffix.lower() == ".toml":
            import tomllib

            data: Any = tomllib.loads(path.read_text())
        else:
            data = json.loads(path.read_text())
    except (ValueError, OSError) as exc:
        raise ConfigError(f"grid {path}: cannot be read as {'TOML' if path.suffix == '.toml' else 'JSON'}: "
                          f"{str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"grid {path}: expected a non-empty table of EvaluationConfig fields")
    return data


def with_plugins(grid: dict[str, Any], grid_path: Path, extra: Sequence[str] | None) -> dict[str, Any]:
    """``grid`` with its ``plugins`` key's files resolved against the grid file's folder
    (where such a file exists there) and ``extra`` (``--plugin``) appended.

    Raises:
        ConfigError: ``plugins`` is not a list of strings.
    """
    plugins = grid.get("plugins", [])
    if isinstance(plugins, str):
        plugins = [plugins]
    if not isinstance(plugins, list) or not all(isinstance(p, str) for p in plugins):
        raise ConfigError(f"grid: plugins={plugins!r}; accepted a list of module names or .py paths")
    here = Path(grid_path).resolve().parent
    resolved = [str(here / p) if p.endswith(".py") and not Path(p).is_absolute() and (here / p).is_file() else p
                for p in plugins]
    resolved += [p for p in (extra or ()) if p not in resolved]
    out = dict(grid)
    if resolved:
        out["plugins"] = resolved
    return out


def expand_grid(grid: Mapping[str, Any], seeds: int = 1) -> list[EvaluationConfig]:
    """Every point x seed of ``grid`` as a validated :class:`EvaluationConfig`, in
    order (last key varies fastest, seeds innermost).

    Raises:
        ConfigError: an unknown key, an empty list, a bad value (naming the point) or a
            learned method without a checkpoint.
    """
    check_int("--seeds", seeds, 1)
    fields = {f.name for f in dataclasses.fields(EvaluationConfig)}
    unknown = sorted(set(grid) - fields)
    if unknown:
        raise ConfigError(f"grid: unknown key {', '.join(map(repr, unknown))}; accepted keys are "
                          f"{', '.join(sorted(fields))}")
    axes: list[tuple[str, list[Any]]] = []
    for k, v in grid.items():
        vals = [v] if k in NOT_SWEPT or not isinstance(v, list) else list(v)
        if not vals:
            raise ConfigError(f"grid: {k!r} is an empty list; give at least one value")
        if k in NOT_SWEPT and isinstance(v, list):
            vals = [tuple(v)]
        axes.append((k, vals))
    configs = []
    for combo in itertools.product(*(vals for _, vals in axes)):
        settings = dict(zip((k for k, _ in axes), combo))
        for r in range(seeds):
            s = dict(settings)
            seed0 = settings.get("seed", 0)
            s["seed"] = seed0 + r if isinstance(seed0, int) and not isinstance(seed0, bool) else seed0
            try:
                cfg = EvaluationConfig(**s)
            except WncsError as exc:
                raise ConfigError(f"grid point {_describe(settings)}: {exc}") from None
            except TypeError as exc:
                raise ConfigError(f"grid point {_describe(settings)}: {exc}") from None
            configs.append(cfg)
    from wncs_mj.control.registry import missing_checkpoints

    for cfg in configs:
        missing = missing_checkpoints(resolve_checkpoints(cfg, cfg.plant), cfg.methods)
        if missing:
            raise ConfigError(f"grid point {cfg.plant}: no checkpoint for {', '.join(missing)} under "
                              f"{resolve_checkpoints(cfg, cfg.plant)}; drop it from methods or train it")
    return configs


def estimate_grid(grid: Mapping[str, Any], seeds: int = 1) -> tuple[int, int, int, int]:
    """(point x seed runs, sim-steps, largest sims x steps of one point, methods) of
    ``grid``, counted from its axes before any config is built (a value that is not a
    positive integer counts as 1 here; the configs refuse it later)."""
    check_int("--seeds", seeds, 1)
    defaults = {f.name: f.default for f in dataclasses.fields(EvaluationConfig)}

    def values(k: str) -> list[Any]:
        v = grid.get(k, defaults.get(k))
        return list(v) if isinstance(v, list) and k not in NOT_SWEPT else [v]

    def count(v: Any) -> int:
        return int(v) if isinstance(v, int) and not isinstance(v, bool) and v > 0 else 1

    others = 1
    for k, v in grid.items():
        if k not in NOT_SWEPT and k not in ("sims", "steps") and isinstance(v, list):
            others *= max(len(v), 1)
    sims, steps = [count(v) for v in values("sims")], [count(v) for v in values("steps")]
    methods = grid.get("methods", defaults.get("methods"))
    n_methods = len(methods) if isinstance(methods, (list, tuple)) and methods else 1
    points = others * len(sims) * len(steps) * seeds
    sim_steps = others * sum(sims) * sum(steps) * seeds * n_methods
    return points, sim_steps, max(sims) * max(steps), n_methods


def check_grid_size(grid: Mapping[str, Any], seeds: int, yes: bool = False) -> str:
    """One line with the grid's estimate; ConfigError over :data:`MAX_POINTS` runs or
    :data:`MAX_SIM_STEPS` sim-steps unless ``yes``."""
    points, sim_steps, largest, n_methods = estimate_grid(grid, seeds)
    line = (f"sweep: {points:,} point x seed run(s) x {n_methods} method(s), {sim_steps:.3g} sim-steps "
            f"(largest point {largest:,} sim-steps per method)")
    if not yes and (points > MAX_POINTS or sim_steps > MAX_SIM_STEPS):
        raise ConfigError(f"{line}: over the {MAX_POINTS:,} runs / {MAX_SIM_STEPS:.0e} sim-steps a sweep "
                          "starts without --yes; accepted: a smaller grid, or --yes to start it")
    return line


def _describe(settings: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in settings.items())


def swept_keys(grid: Mapping[str, Any]) -> list[str]:
    """Grid keys with more than one value (the table's setting columns, besides seed)."""
    return [k for k, v in grid.items() if k not in NOT_SWEPT and isinstance(v, list) and len(v) > 1
            and k != "seed"]


def code_version() -> dict[str, str]:
    """The package version, ``git describe`` where available, and a sha256 of the code."""
    from importlib import metadata

    root = Path(__file__).resolve().parents[1]
    try:
        version = metadata.version("wncs-mj")
    except metadata.PackageNotFoundError:
        version = "unknown"
    try:
        git = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"],
                             capture_output=True, text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        git = "unknown"
    h = hashlib.sha256()
    for p in sorted((root / "wncs_mj").rglob("*.py")) + sorted((root / "eval").rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return {"version": version, "git": git, "code_sha256": h.hexdigest()}


def manifest(grid: Mapping[str, Any], configs: Sequence[EvaluationConfig], seeds: int,
             block_sims: int | None) -> dict[str, Any]:
    """The sweep's manifest: schema version, grid, points, plant and checkpoint hashes,
    code version."""
    from wncs_mj.control.registry import learned
    from wncs_mj.plants import load_plant

    plants = {}
    for name in sorted({c.plant for c in configs}):
        plants[name] = load_plant(name).file_sha256
    ckpts = {}
    for c in configs:
        folder = resolve_checkpoints(c, c.plant)
        for m in learned(c.methods):
            ckpts[f"{c.plant}/{m}"] = base.folder_hash(checkpoint_dir(folder, m))
    from wncs_mj.plugins import plugin_identity

    identity: dict[str, Any] = {}
    for c in configs:
        for kind, parts in plugin_identity(c).items():
            identity.setdefault(kind, {}).update(parts)
    from wncs_mj import OUTPUT_SCHEMA_VERSION

    return {"schema_version": OUTPUT_SCHEMA_VERSION, "grid": base._jsonable(dict(grid)), "seeds": seeds,
            "block_sims": block_sims,
            "points": [c.to_dict() for c in configs], "plants": plants, "checkpoints": ckpts,
            "plugin_identity": identity, "code": code_version()}


def table_rows(grid: Mapping[str, Any], configs: Sequence[EvaluationConfig], seeds: int,
               summaries: Sequence[Mapping[str, Any]],
               unfinished: Mapping[str, Mapping[str, Any]] | None = None) -> list[base.Row]:
    """One row per point x seed x method: point index, swept settings, seed, method and
    every metric of :data:`wncs_mj.loop.METRIC_KEYS`. Where some method was evaluated
    from an unfinished checkpoint (``unfinished``: ``plant/method`` -> info, as
    :attr:`base.EvaluationCache.unfinished`), every row also has
    ``unfinished_checkpoint`` (1 for the rows of those checkpoints, else 0)."""
    keys = swept_keys(grid)
    rows = []
    for i, (cfg, out) in enumerate(zip(configs, summaries)):
        d = cfg.to_dict()
        for m in cfg.methods:
            row: base.Row = {"point": i // seeds}
            row.update({k: base._jsonable(d[k]) for k in keys})
            row.update({"plant": cfg.plant, "seed": cfg.seed, "method": m})
            row.update({k: out[m]["metrics"].get(k, float("nan")) for k in METRIC_KEYS})
            if unfinished:
                info = unfinished.get(f"{cfg.plant}/{m}")
                row["unfinished_checkpoint"] = int(info is not None and info["checkpoint"] == str(
                    checkpoint_dir(resolve_checkpoints(cfg, cfg.plant), m)))
            rows.append(row)
    return rows


def sweep(grid: Mapping[str, Any], out_dir: Path, seeds: int = 1, executor: Any = None,
          block_sims: int | None = None, progress: bool = True,
          cache: base.EvaluationCache | None = None) -> tuple[list[base.Row], int]:
    """Run (or load) every point x seed of ``grid``; write the CSV and manifest.

    Holds ``DIR/.sweep.lock`` while it writes (a second sweep into the folder is refused
    in one line). Finished blocks of an interrupted sweep are loaded from
    ``_evaluations/`` (``cache.blocks_loaded`` counts them, ``cache.blocks_run`` the
    blocks computed here; ``cache``: default a fresh one under ``DIR``).

    Returns (rows, number of point x seed runs loaded from a previous run).
    """
    configs = expand_grid(grid, seeds)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with exclusive_lock(out / LOCK_FILE, f"--out {str(out)!r}: another wncs sweep is writing there"):
        if cache is None:
            cache = base.EvaluationCache.under(out)
        cache.executor, cache.block_sims = executor, block_sims
        settings = [dataclasses.asdict(c) for c in configs]
        finished = sum(base._cached(*base._cache_entry(c, cache), cache, c) is not None for c in configs)
        summaries = base.evaluate_many(settings, cache, progress)
        rows = table_rows(grid, configs, seeds, summaries, cache.unfinished)
        base.write_csv(out / CSV_NAME, rows)
        doc = manifest(grid, configs, seeds, block_sims)
        if cache.unfinished:
            doc["unfinished_checkpoints"] = base._jsonable(cache.unfinished)
        if cache.mismatched:
            doc["error_model_mismatches"] = base._jsonable(cache.mismatched)
        base.atomic_write_text(out / MANIFEST_NAME, json.dumps(doc, indent=1, allow_nan=True))
    return rows, finished


def _check_memory(configs: Sequence[EvaluationConfig], block_sims: int | None) -> None:
    """Refuse a grid whose largest block's arrays would not fit in memory (one line)."""
    from wncs_mj.plants import load_plant
    from wncs_mj.loop.trace import evaluation_bytes
    from wncs_mj.validation import check_fits_in_memory

    dims = {name: (lambda p: (p.state_dim, p.control_dim))(load_plant(name))
            for name in sorted({c.plant for c in configs})}
    worst, which = 0, None
    for c in configs:
        sims = c.sims if block_sims is None else min(block_sims, c.sims)
        need = evaluation_bytes(sims, c.steps, *dims[c.plant], 1,
                                delayed_links=sum(not s.is_zero for s in (c.sc_delay, c.ca_delay)), nc=c.nc)
        if need > worst:
            worst, which = need, c
    if which is not None:
        check_fits_in_memory(f"grid point {which.plant} --sims {which.sims} x --steps {which.steps} "
                             "(one block's traces and randomness)", worst)


def run(args: argparse.Namespace) -> int:
    """Entry point of ``wncs sweep``."""
    grid = with_plugins(read_grid(args.grid), args.grid, getattr(args, "plugins", None))
    check_int("--seeds", args.seeds, 1)
    estimate = check_grid_size(grid, args.seeds, getattr(args, "yes", False))  # before any config
    configs = expand_grid(grid, args.seeds)  # refuse a bad grid before starting Ray
    _check_memory(configs, args.block_sims)
    print(estimate)
    if args.executor == "local" and args.address is not None:
        make_executor("local", args.address)
    executor = (make_executor(args.executor, args.address, args.workers, args.connect_timeout)
                if args.executor != "local" else None)
    cache = base.EvaluationCache.under(args.out)
    try:
        rows, finished = sweep(grid, args.out, args.seeds, executor, args.block_sims,
                               progress=not args.no_progress, cache=cache)
    finally:
        if executor is not None:
            executor.close()
    resumed = (f"; {cache.blocks_loaded} finished blocks of an interrupted run loaded, "
               f"{cache.blocks_run} computed" if cache.blocks_loaded else "")
    print(f"{len(configs)} point x seed runs ({finished} loaded from a previous run{resumed}), "
          f"{len(rows)} rows: {Path(args.out) / CSV_NAME}; manifest {Path(args.out) / MANIFEST_NAME}",
          file=sys.stdout)
    from wncs_mj.notices import all_diverged_notice

    clips = {getattr(c, "clip", None) for c in configs}
    for line in all_diverged_notice(rows, clips.pop() if len(clips) == 1 else None):
        print(line, file=sys.stderr)
    return 0
