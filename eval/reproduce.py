"""``wncs reproduce``: run the paper's experiments, write figures, CSVs, a recording and
``report.md``.

    wncs reproduce [--preset quick|paper] [--out DIR] [--only NAME,...] [--force]
                   [--no-recording] [--checkpoints DIR] [--executor auto|local|ray]
                   [--address ADDR] [--seeds R]

Writes under DIR (default ``runs/reproduce-<preset>/``): per experiment
``<name>.csv`` (+ ``<name>_<table>.csv``), ``<name>.png`` (``a_vs_time.png`` for the
SC-transmissions figure) and ``<name>.result.json`` (config hash + result: finished
work whose configuration and checkpoints are unchanged is loaded, not recomputed,
unless ``--force``); ``_evaluations/`` (cached closed-loop runs);
``total_cost_double_pendulum_cubic.rrd`` (rerun recording of the headline comparison,
a couple of simulations per method); and ``report.md``. While it runs, the folder holds
``.reproduce.lock``: a second run into the same folder refuses in one line (exit 2).

``--executor`` (default ``auto``: Ray on every CPU where Ray is installed and the machine
has two or more, except for the ``tiny`` preset; else this process) ``ray`` runs the
closed-loop runs as Ray tasks (:mod:`wncs_apps.eval.executor`; same
numbers as ``local``). ``--seeds R`` runs every experiment at seeds s, s+1, ..., s+R-1
(s the preset's seed): the first in DIR itself, as with R = 1, the others in
``DIR/seeds/seed-<k>/`` (sharing ``_evaluations/``); the report adds mean and 95%
t-intervals across seeds (:func:`wncs_apps.eval.report.seed_section`).
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import json
import os
import shlex
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from wncs_apps.eval.experiments import EXPERIMENT_NAMES, experiment_module
from wncs_apps.eval.experiments import base
from wncs_apps.eval.presets import PRESET_NAMES, experiment_config, recording_settings
from wncs_apps.eval.experiments.total_cost import eval_settings
from wncs_apps.eval.report import ReportInputs, write_report
from wncs_mj.control.registry import REFERENCE_METHODS, checkpoint_dir, learned
from wncs_mj.errors import ConfigError, WncsError
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, resolve_checkpoints, run_evaluation
from wncs_mj.atomic import exclusive_lock, replaced_when_complete
from wncs_mj.notices import say_unfinished
from wncs_mj.progress import progress as progress_bar, start_unit
from wncs_mj.recording import RunRecorder
from wncs_mj.validation import check_int, check_output_path

RECORDING_PLANT = "double_pendulum_cubic"
RECORDING_NAME = f"total_cost_{RECORDING_PLANT}.rrd"
SHARED_RECORDING_NAME = "shared_channel.rrd"
SHARED_RECORDING_SIMS = 2
"""Simulations of the shared-channel recording (of its largest K, smallest C, lyapunov)."""
LOCK_FILE = ".reproduce.lock"
"""Held (fcntl.flock) in the output folder while a run writes there; removed on exit."""


RECORDED_S: dict[str, dict[str, float]] = {
    "tiny": {"poly_error_vs_real_error": 41.2, "total_cost": 81.6, "consecutive_ca_failure": 40.9,
             "stat_no_of_a": 49.6, "battery_usage_snr": 65.9, "battery_usage_k": 41.4,
             "totalcost_k": 6.3, "shared_channel": 32.0},
    "quick": {"poly_error_vs_real_error": 11.7, "total_cost": 40.9, "consecutive_ca_failure": 5.9,
              "stat_no_of_a": 17.1, "battery_usage_snr": 52.5, "battery_usage_k": 21.2, "totalcost_k": 0.4,
              "nonaffine_map": 69.0, "shared_channel": 57.8, "medium_access": 14.1},
}
"""Measured wall seconds per experiment, per preset, of a fresh run (nothing cached) with
the closed loops in this process: the estimate's fallback where this output folder has no
timing of its own."""
RECORDED_RAY_S: dict[str, dict[str, float]] = {
    "quick": {"poly_error_vs_real_error": 9.4, "total_cost": 13.5, "consecutive_ca_failure": 11.4,
              "stat_no_of_a": 11.6, "battery_usage_snr": 27.0, "battery_usage_k": 20.6, "totalcost_k": 0.6,
              "nonaffine_map": 11.4, "shared_channel": 22.0, "medium_access": 7.0},
    "paper": {"poly_error_vs_real_error": 11.4, "total_cost": 23.9, "consecutive_ca_failure": 19.2,
              "stat_no_of_a": 21.5, "battery_usage_snr": 431.2, "battery_usage_k": 189.6, "totalcost_k": 1.7,
              "nonaffine_map": 600.8, "shared_channel": 238.0, "medium_access": 139.0},
}
"""As :data:`RECORDED_S`, with the closed loops on Ray with 2 CPUs (what ``--executor auto``
picks on the 2-core machine)."""
RECORDED_WHERE = ("tiny: fresh run, commit 86003c5, shared 2-core machine at load average 4 to 8; quick, in this "
                  "process: 2026-12-22, 4 min 57 s in all (not re-measured since); quick through Ray on 2 CPUs: "
                  "a fresh run on the quiet 2-core machine, 2026-12-25, 2 min 23 s in all (figures drawn in the "
                  "background, not in elapsed_s); paper: one fresh run end to end through Ray on 2 CPUs on the "
                  "quiet 2-core machine, 2026-12-25, 28 min 9 s in all")
"""Where and how :data:`RECORDED_S` and :data:`RECORDED_RAY_S` were measured."""


def estimate(preset_name: str, configs: dict[str, Any], out: Path, force: bool,
             ray_cpus: int | None = None) -> str:
    """One line: the expected wall time of running ``configs`` into ``out``, and what it
    is based on. Per experiment: 0 where a finished, unchanged result will be loaded
    (unless ``force``); else the time this folder's last run of it took (its
    ``<name>.result.json``); else :data:`RECORDED_RAY_S` where the loops run on Ray with
    ``ray_cpus`` = 2 CPUs (what it was measured with), :data:`RECORDED_S` otherwise. The measured work of an
    experiment is dominated by per-evaluation set-up (model loading, LQR, error model)
    as much as by simulation-steps, so whole-experiment timings are what is recorded."""
    loaded, here, recorded, unknown = [], {}, {}, []
    recorded_s = RECORDED_RAY_S if ray_cpus == 2 else RECORDED_S
    for name, cfg in configs.items():
        module = experiment_module(name)
        if not force and base.load_finished(module, cfg, out) is not None:
            loaded.append(name)
            continue
        try:
            elapsed = json.loads(base.result_path(out, name).read_text()).get("elapsed_s")
        except (OSError, json.JSONDecodeError):
            elapsed = None
        if isinstance(elapsed, (int, float)) and elapsed > 0:
            here[name] = float(elapsed)
        elif name in recorded_s.get(preset_name, {}):
            recorded[name] = recorded_s[preset_name][name]
        else:
            unknown.append(name)
    total = sum(here.values()) + sum(recorded.values())
    basis = []
    if loaded:
        basis.append(f"{len(loaded)} finished, loaded")
    if here:
        basis.append(f"{len(here)} timed by the last run in {out}")
    if recorded:
        how = ("through Ray on 2 CPUs" if ray_cpus == 2 else "in this process"
               + (f"; Ray on {ray_cpus} CPUs takes less" if ray_cpus else ""))
        basis.append(f"{len(recorded)} by the recorded {preset_name} run {how} ({RECORDED_WHERE})")
    if unknown:
        basis.append(f"{len(unknown)} with no recorded time ({', '.join(unknown)}), not counted")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    cores = os.cpu_count() or 1
    busy = (f"; load average now {load:.1f} on {cores} cores, so expect longer" if load > cores else "")
    if not here and not recorded and unknown:
        return (f"reproduce {preset_name}: no time estimate: no recorded time for "
                f"{', '.join(unknown)}" + (f" ({len(loaded)} finished, loaded)" if loaded else "") + busy)
    span = f"{total / 60:.1f} min" if total >= 60 else f"{total:.0f} s"
    where = f"closed loops on Ray, {ray_cpus} CPUs" if ray_cpus else "closed loops in this process"
    return (f"reproduce {preset_name}: estimate {span} for {len(configs)} experiment(s), {where} "
            f"({'; '.join(basis)}){busy}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``wncs reproduce``."""
    parser.add_argument("--preset", default="quick", metavar="{" + ",".join(PRESET_NAMES) + "}",
                        help="sizes: quick (default), paper (100 sims x 1000 steps, 1e5 error "
                             "samples) or tiny (tests); the run prints its time estimate first")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output folder (default runs/reproduce-<preset>/)")
    parser.add_argument("--only", default=None, metavar="NAME,...",
                        help="comma-separated experiments to run: " + ", ".join(EXPERIMENT_NAMES))
    parser.add_argument("--force", action="store_true",
                        help="recompute even where a finished result with the same config exists")
    parser.add_argument("--no-recording", action="store_true",
                        help="do not write the rerun recording of the headline comparison")
    parser.add_argument("--checkpoints", type=Path, default=None, metavar="DIR",
                        help="folder holding <plant>/<model>/ checkpoints (default: the shipped checkpoints/)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    parser.add_argument("--seeds", type=int, default=1, metavar="R",
                        help="run every experiment at R consecutive seeds; the report gives mean and "
                             "95%% t-intervals across them (default 1)")
    from wncs_apps.eval.executor import add_executor_arguments

    add_executor_arguments(parser, default="auto")


def parse_only(text: str | None) -> tuple[str, ...]:
    """The experiments named by ``--only`` in the paper's order (all when None)."""
    if text is None:
        return EXPERIMENT_NAMES
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ConfigError(f"--only {text!r}: name at least one of {', '.join(EXPERIMENT_NAMES)}")
    bad = [n for n in names if n not in EXPERIMENT_NAMES]
    if bad:
        raise ConfigError(f"--only: unknown experiment {', '.join(map(repr, bad))}; valid names are "
                          f"{', '.join(EXPERIMENT_NAMES)}")
    return tuple(n for n in EXPERIMENT_NAMES if n in names)


def build_configs(preset_name: str, names: Sequence[str],
                  checkpoints: Path | None, seed_offset: int = 0) -> dict[str, Any]:
    """Every requested experiment's Config, validated before anything runs
    (``seed_offset`` > 0: the config's seed plus it)."""
    if preset_name not in PRESET_NAMES:
        raise ConfigError(f"--preset {preset_name!r}: valid presets are {', '.join(PRESET_NAMES)}")
    extra = {"checkpoints_root": str(checkpoints)} if checkpoints is not None else {}
    configs = {n: experiment_config(preset_name, n, **extra) for n in names}
    if seed_offset:
        configs = {n: base.with_seed(c, c.seed + seed_offset) for n, c in configs.items()}
    return configs


def seed_dir(out: Path, config: Any) -> Path:
    """Where an extra seed's results go: ``<out>/seeds/seed-<seed>/``."""
    return Path(out) / "seeds" / f"seed-{config.seed}"


def record_headline(preset_name: str, total_cost_config: Any, out_dir: Path,
                    progress: bool, force: bool = False) -> tuple[str | None, str]:
    """Record total_cost on the cubic pendulum (a couple of sims per method) with rerun.

    Returns (file name or None, a note for the report). The recording is written to a
    temporary ``.rrd`` and renamed when complete; an identical earlier one is kept.
    """
    rec_cfg = recording_settings(preset_name)
    methods = tuple(rec_cfg.pop("methods", tuple(total_cost_config.methods) + REFERENCE_METHODS))
    missing = base.missing_checkpoints(RECORDING_PLANT, methods, total_cost_config.checkpoints_root)
    methods = tuple(dict.fromkeys(m for m in methods if m not in missing))
    if not methods:
        return None, "Recording skipped: no checkpoint for the cubic pendulum."
    settings = eval_settings(total_cost_config, RECORDING_PLANT, methods)
    settings.update(rec_cfg)
    cfg = EvaluationConfig(**settings)
    root = resolve_checkpoints(cfg, RECORDING_PLANT)
    final = Path(out_dir) / RECORDING_NAME
    key = base.stable_hash({"config": cfg.to_dict(),
                            "checkpoints": {m: base.folder_hash(checkpoint_dir(root, m))
                                            for m in learned(methods)}})
    note = (f"{cfg.sims} simulation(s) x {cfg.steps} steps per method ({', '.join(methods)})"
            + (f"; no checkpoint for {', '.join(missing)}" if missing else "") + ".")

    def write(tmp: Path) -> None:
        setup = prepare_evaluation(cfg)
        recorder = RunRecorder(tmp, setup, range(cfg.sims))
        try:
            run_evaluation(setup, on_block=recorder.on_block, progress=progress)
            recorder.finish()
        except BaseException:
            recorder.close()
            raise

    if _record_once(final, key, force, write):
        return final.name, "Recorded: " + note
    return final.name, "Recording unchanged since the last run: " + note


def _record_once(final: Path, key: str, force: bool, write: Callable[[Path], None]) -> bool:
    """Write the recording ``final`` with ``write(tmp)`` unless the one there was made
    for ``key`` (its stamp ``.<name>.json``) and not ``force``. ``write`` fills a
    temporary ``.partial-<pid>-<name>`` in the same folder, renamed over ``final`` when it
    returns (removed if it raises). Returns True when it wrote."""
    stamp = final.parent / f".{final.name}.json"
    if final.is_file() and stamp.is_file() and not force:
        try:
            if json.loads(stamp.read_text()).get("key") == key:
                return False
        except (OSError, json.JSONDecodeError):
            pass
    with replaced_when_complete(final) as tmp:
        write(tmp)
    base.atomic_write_text(stamp, json.dumps({"key": key}))
    return True


def record_shared_channel(config: Any, out_dir: Path, progress: bool,
                          force: bool = False) -> tuple[str | None, str]:
    """Record one shared_channel scenario (the largest K, the smallest C, lyapunov; the
    first :data:`SHARED_RECORDING_SIMS` simulations) with every loop's plant side by side.

    Returns (file name or None, a note for the report). Written to a temporary ``.rrd``
    and renamed when complete; an identical earlier one is kept.
    """
    from wncs_apps.eval.experiments import shared_channel
    from wncs_mj.loop.multi_loop import prepare_multi_loop, run_multi_loop
    from wncs_mj.recording.multi_loop import record_multi_loop

    k, c = max(config.loop_counts), min(config.channels)
    scenario = shared_channel.scenario(config, k, c, "lyapunov")
    ev = scenario.evaluation
    sims = min(SHARED_RECORDING_SIMS, ev.sims)
    scenario = dataclasses.replace(scenario, evaluation=dataclasses.replace(ev, sims=sims))
    final = Path(out_dir) / SHARED_RECORDING_NAME
    key = base.stable_hash({"scenario": scenario.to_dict(), "checkpoints": base.checkpoint_fingerprint(
        [s.plant for s in scenario.loops], [s.method for s in scenario.loops],
        base.root_path(scenario.checkpoints_root))})
    note = (f"The shared_channel scenario K = {k}, C = {c}, lyapunov ({sims} simulation(s) x "
            f"{ev.steps} steps) is recorded in [{final.name}]({final.name}): every loop's plant side by "
            "side, the channel's grants as one timeline.")

    def write(tmp: Path) -> None:
        setup = prepare_multi_loop(scenario)
        record_multi_loop(tmp, setup, run_multi_loop(setup, progress=progress), range(sims))

    _record_once(final, key, force, write)
    return final.name, note


def reproduce(preset_name: str = "quick", out_dir: Path | None = None,
              only: Sequence[str] | None = None, force: bool = False, recording: bool = True,
              checkpoints: Path | None = None, progress: bool = True,
              executor: Any = None, seeds: int = 1, block_sims: int | None = None,
              background_figures: bool = False) -> ReportInputs:
    """Run (or load) the experiments and write the report; returns what the report shows.

    ``executor`` (:mod:`wncs_apps.eval.executor`; None: in this process) runs the closed-loop
    runs; ``seeds`` R >= 1 runs each experiment at R consecutive seeds (module docstring);
    ``background_figures``: draw the figures in a background process
    (:class:`wncs_apps.eval.experiments.base.FigureRenderer`) while the next experiment runs.
    """
    check_int("--seeds", seeds, 1)
    names = tuple(only) if only is not None else EXPERIMENT_NAMES
    configs = build_configs(preset_name, names, checkpoints)
    extra = [build_configs(preset_name, names, checkpoints, k) for k in range(1, seeds)]
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"reproduce-{preset_name}"
    check_output_path("--out", out, directory=True)
    out.mkdir(parents=True, exist_ok=True)
    with exclusive_lock(out / LOCK_FILE, f"--out {str(out)!r}: another wncs reproduce is writing there"):
        return _reproduce_locked(preset_name, names, configs, out, force, recording, checkpoints,
                                 progress, executor, extra, block_sims, background_figures)


def _reproduce_locked(preset_name: str, names: Sequence[str], configs: dict[str, Any], out: Path,
                      force: bool, recording: bool, checkpoints: Path | None,
                      progress: bool, executor: Any = None, extra: Sequence[dict[str, Any]] = (),
                      block_sims: int | None = None, background_figures: bool = False) -> ReportInputs:
    t0 = time.perf_counter()
    ray_cpus = int(executor.workers) if executor is not None and executor.name == "ray" else None
    if progress:
        print(estimate(preset_name, configs, out, force, ray_cpus), file=sys.stderr, flush=True)
    inputs = ReportInputs(preset=preset_name, out_dir=out, results={}, requested=names,
                          loops_ran=f"on Ray, {ray_cpus} CPUs" if ray_cpus else "in this process")
    cache = base.EvaluationCache.under(out, refresh=force)
    cache.executor, cache.block_sims = executor, block_sims
    early: dict[str, Any] = {}  # recordings made in the renderer's process while experiments run
    if background_figures:  # the last experiments' figures are drawn beside the recordings
        cache.renderer = base.FigureRenderer()
        if recording and "total_cost" in names:  # needs no result: recorded from the start
            early["total_cost"] = cache.renderer.call(record_headline, preset_name, configs["total_cost"], out,
                                                      False, force)

    def ran(name: str) -> None:  # the shared-channel recording needs its experiment to have run
        if cache.renderer is not None and recording and name == "shared_channel" and name in inputs.results:
            early[name] = cache.renderer.call(record_shared_channel, configs[name], out, False, force)

    try:
        _run_experiments(preset_name, names, configs, out, inputs, progress, force, cache, extra, ran)
        _record(preset_name, names, configs, out, inputs, progress, force, recording, early)
        if cache.renderer is not None:
            cache.renderer.drain()  # every figure and finished marker written
    finally:
        if cache.renderer is not None:
            cache.renderer.close()
    if cache.renderer is not None:
        for name, why in cache.renderer.failures.items():
            inputs.failures[name] = why
            inputs.results.pop(name, None)
    _add_finished_others(preset_name, names, checkpoints, out, inputs)
    inputs.wall_s = time.perf_counter() - t0
    write_report(inputs)
    return inputs


def _record(preset_name: str, names: Sequence[str], configs: dict[str, Any], out: Path,
            inputs: ReportInputs, progress: bool, force: bool, recording: bool,
            early: Mapping[str, Any] | None = None) -> None:
    """The headline and shared-channel recordings (or the note that they were skipped);
    ``early``: experiment name -> a future of its recording, already running."""
    early = early or {}

    def made(name: str, here: Callable[[], tuple[str | None, str]]) -> tuple[str | None, str]:
        """The recording's early future's result, or ``here()`` where there is none or its
        process failed (not the recording itself: a WncsError is the recording's)."""
        future = early.get(name)
        if future is not None:
            try:
                return future.result()
            except WncsError:
                raise
            except Exception:  # the background process died (BrokenProcessPool): record here
                pass
        return here()

    if recording and "total_cost" in names:
        try:
            inputs.recording, inputs.recording_note = made(
                "total_cost", lambda: record_headline(preset_name, configs["total_cost"], out, progress, force))
        except WncsError as exc:
            inputs.recording_note = f"Recording failed: {exc}"
    elif not recording:
        inputs.recording_note = "Recording skipped (--no-recording)."
    if recording and "shared_channel" in names and "shared_channel" in inputs.results:
        try:
            name, note = made("shared_channel",
                              lambda: record_shared_channel(configs["shared_channel"], out, progress, force))
            inputs.more_recordings.append((name, note))
        except WncsError as exc:
            inputs.more_recordings.append((None, f"Shared-channel recording failed: {exc}"))


def _run_experiments(preset_name: str, names: Sequence[str], configs: dict[str, Any], out: Path,
                     inputs: ReportInputs, progress: bool, force: bool, cache: base.EvaluationCache,
                     extra: Sequence[dict[str, Any]], ran: Callable[[str], None] | None = None) -> None:
    """Every experiment of ``configs`` into ``inputs``, then those of the ``extra`` seeds
    (``ran(name)`` after each of the first)."""
    bar = progress_bar(names, desc=f"reproduce {preset_name}", unit="experiment", disable=not progress)
    _run_all(bar, configs, out, inputs, progress, force, cache, ran)
    if extra:
        inputs.seed_results = {n: [inputs.results[n]] for n in names if n in inputs.results}
        for cfgs in extra:
            first = next(iter(cfgs.values()))
            sub = ReportInputs(preset=preset_name, out_dir=seed_dir(out, first), results={})
            seed_dir(out, first).mkdir(parents=True, exist_ok=True)
            bar = progress_bar(names, desc=f"reproduce {preset_name} seed {first.seed}",
                               unit="experiment", disable=not progress)
            _run_all(bar, cfgs, seed_dir(out, first), sub, progress, force, cache)
            for n, r in sub.results.items():
                if n in inputs.seed_results:
                    inputs.seed_results[n].append(r)
            for n, why in sub.failures.items():
                inputs.failures.setdefault(n, f"seed {cfgs[n].seed}: {why}")


def _add_finished_others(preset_name: str, names: Sequence[str], checkpoints: Path | None,
                         out: Path, inputs: ReportInputs) -> None:
    """Put finished, unchanged results of experiments not asked for this time into the
    report too, so ``--only`` refreshes part of the report without dropping the rest."""
    others = [n for n in EXPERIMENT_NAMES if n not in names]
    for name, cfg in build_configs(preset_name, others, checkpoints).items():
        done = base.load_finished(experiment_module(name), cfg, out)
        if done is not None:
            inputs.results[name] = done
    inputs.requested = tuple(n for n in EXPERIMENT_NAMES
                             if n in inputs.results or n in inputs.failures)


def _run_all(bar: Any, configs: dict[str, Any], out: Path, inputs: ReportInputs, progress: bool,
             force: bool, cache: base.EvaluationCache, ran: Callable[[str], None] | None = None) -> None:
    for name in bar:
        start_unit(bar, name)
        if cache.renderer is not None:  # the figures that have landed, and their markers
            cache.renderer.poll()
        try:
            r = base.run_experiment(experiment_module(name), configs[name], out,
                                    progress=progress, force=force, cache=cache)
            if r.skipped:  # loaded: say its unfinished checkpoints as a run would have
                say_unfinished(r.unfinished_checkpoints, cache.unfinished_said)
                cache.unfinished.update(r.unfinished_checkpoints)
            inputs.results[name] = r
        except WncsError as exc:
            inputs.failures[name] = str(exc)
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):
                raise  # every later experiment would fail alike: the CLI says it in one line
            traceback.print_exc(file=sys.stderr)
            inputs.failures[name] = f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # a bug in one experiment must not lose the others
            traceback.print_exc(file=sys.stderr)
            inputs.failures[name] = f"{type(exc).__name__}: {exc}"
        if ran is not None:
            ran(name)


def run(args: argparse.Namespace) -> int:
    """Entry point of ``wncs reproduce``; 0 if every experiment ran, 1 if some failed."""
    names = parse_only(args.only)
    from wncs_apps.eval.executor import make_executor

    check_int("--seeds", args.seeds, 1)
    if args.executor == "local" and args.address is not None:
        make_executor("local", args.address)  # refuses --address without ray
    configs = build_configs(args.preset, names, args.checkpoints)  # bad settings refused before Ray starts
    out = args.out if args.out is not None else Path("runs") / f"reproduce-{args.preset}"
    check_output_path("--out", out, directory=True)
    # auto starts no Ray for a rerun that only loads finished results
    finished = (not args.force and args.seeds == 1 and out.is_dir()
                and all(base.load_finished(experiment_module(n), c, out) is not None for n, c in configs.items()))
    executor = make_executor(args.executor, args.address, args.workers, args.connect_timeout,
                             small=args.preset == "tiny" or finished) if args.executor != "local" else None
    if executor is not None and executor.name == "local":
        executor = None  # auto chose this process: the in-process path
    try:
        inputs = reproduce(args.preset, args.out, names, force=args.force,
                           recording=not args.no_recording, checkpoints=args.checkpoints,
                           progress=not args.no_progress, executor=executor, seeds=args.seeds,
                           block_sims=args.block_sims,
                           # the tiny preset's few figures would not pay for the process
                           background_figures=args.preset != "tiny" and not finished)
    finally:
        if executor is not None:
            executor.close()
    out = inputs.out_dir
    for name in names:
        if name in inputs.failures:
            print(f"{name}: FAILED: {inputs.failures[name]}", file=sys.stderr)
        else:
            r = inputs.results[name]
            state = "loaded" if r.skipped else f"{r.elapsed_s:.1f} s"
            print(f"{name}: {state}: " + ", ".join(str(out / f) for f in r.files.values()))
    if inputs.recording:
        print(f"recording: {out / inputs.recording}  (open: rerun {shlex.quote(str(out / inputs.recording))})")
    for name, _ in inputs.more_recordings:
        if name:
            print(f"recording: {out / name}  (open: rerun {shlex.quote(str(out / name))})")
    print(f"report: {out / 'report.md'}")
    return 1 if inputs.failures else 0
