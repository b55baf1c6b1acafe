"""``wncs evaluate``: the batched closed-loop evaluation of one plant, several methods.

Defaults are the paper's parameter table (100 simulations x 1000 steps, V = 10,
lambda = 1, delta = 0.3, N_c = 10, kappa = 10, outage 1e-3, 20 dB, p_s = 1e-5,
p_b,0 = 1) and the shipped checkpoints ``checkpoints/<plant>/<method>/``. Prints a table
(one column per method); ``--json FILE`` writes, atomically,

    {"config": {"dt": <control period s>, ...every setting used...},
     "methods": {"<method>": {<metric>: <value>, ...}}}

(NaN, e.g. a time average over no steps, is written as null), and ``--record FILE.rrd``
streams the first ``--record-sims`` simulations of every method into a rerun recording
(``--connect`` also to a running viewer).

``--loops PLANT:METHOD,PLANT:METHOD,...`` runs K loops that share one channel of
``--channels C`` SC packets per step under ``--mac`` (``scheduled`` by ``--scheduler``,
``tdma``, ``slotted-aloha``, ``csma``; :mod:`wncs_mj.wireless.link`, :mod:`wncs_mj.loop.multi_loop`);
``--plant`` and ``--methods`` are then not used, and ``--json`` writes

    {"schema_version": 2, "config": {...},
     "loops": {"0": {"plant": ..., "method": ..., "metrics": {...}}, "1": ...},
     "aggregate": {...}}

Examples::

    wncs evaluate --plant double_pendulum_cubic
    wncs evaluate --plant cartpole --methods oracle --sims 8 --steps 200 --json out.json
    wncs evaluate --plant double_pendulum_tanh --methods proposed --delay-steps 'geometric(0.5)'
    wncs evaluate --loops cartpole:oracle*2,double_pendulum_tanh:proposed --channels 1
    wncs evaluate --loops cartpole:oracle*8 --channels 2 --mac csma --backoff-window 8
    wncs evaluate --plugin examples/aoi_threshold_policy.py --sensor-policy aoi-threshold \
        --plant cartpole --methods oracle
    wncs evaluate --plant cartpole --methods oracle --channel gilbert-elliott --power fixed \
        --tx-power-w 1e-7 --plugin-option channel.p_good_to_bad=0.05
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

from wncs_mj.atomic import atomic_write_bytes, atomic_write_csv, atomic_write_text, output_lock, replaced_when_complete
from wncs_mj.config_args import add_dataclass_arguments, dataclass_from_args
from wncs_mj.errors import ConfigError
from wncs_mj.loop import METRIC_KEYS, EvaluationConfig, prepare_evaluation, resolve_checkpoints, run_evaluation
from wncs_mj.loop.config import canonical_delay
from wncs_mj.loop.multi_loop import (LOOPS_FORMS, MultiLoopConfig, parse_loops, prepare_multi_loop,
                                     run_multi_loop)
from wncs_mj.loop.trace import evaluation_bytes
from wncs_mj.wireless.joint_scheduler import SCHEDULERS
from wncs_mj.wireless.link import BACKOFF_ACCESS, BUILTIN_MEDIUM_ACCESS, DEFAULT_BACKOFF_WINDOW, MEDIUM_ACCESS
from wncs_mj.plants import load_plant
from wncs_mj.validation import check_fits_in_memory, check_output_path, check_plant_spec

EVALUATION_FLAGS: dict[str, str] = {"lam": "--lambda"}
"""Flags that are not ``--<field-with-dashes>`` (``lambda`` is a Python keyword)."""

EVALUATION_METAVARS: dict[str, str] = {"checkpoints": "DIR", "recharge_steps": "T'",
                                       "force_ca_failures": "K", "sc_delay_steps": "DIST",
                                       "ca_delay_steps": "DIST",
                                       # built-ins or a plug-in's name (the help lists the built-ins)
                                       "sensor_policy": "NAME", "channel": "NAME"}

DELAY_FIELDS: tuple[str, ...] = ("sc_delay_steps", "ca_delay_steps")
"""The per-link delay settings ``--delay-steps`` sets together."""

PLUGIN_FIELDS: tuple[str, ...] = ("plugins", "plugin_options")
"""The fields set by the repeatable ``--plugin`` and ``--plugin-option`` (:func:`add_plugin_arguments`)."""


def add_plugin_arguments(parser: argparse.ArgumentParser) -> None:
    """``--plugin MODULE_OR_FILE`` and ``--plugin-option KIND.KEY=VALUE``, both repeatable
    (``wncs evaluate``, ``wncs sweep``; :mod:`wncs_mj.plugins`), into ``plugins`` and
    ``plugin_options`` (help: the fields' docstring entries)."""
    from wncs_mj.config_args import field_docs

    docs = field_docs(EvaluationConfig)
    parser.add_argument("--plugin", action="append", default=None, metavar="MODULE_OR_FILE", dest="plugins",
                        help=docs["plugins"].replace("%", "%%"))
    parser.add_argument("--plugin-option", action="append", default=None, metavar="KIND.KEY=VALUE",
                        dest="plugin_options", help=docs["plugin_options"].replace("%", "%%"))


def plugin_values(args: argparse.Namespace) -> tuple[tuple[str, ...], tuple[tuple[str, Any], ...]]:
    """(plugins, plugin_options) of ``--plugin`` / ``--plugin-option``, the plug-ins
    imported (so that the names they register are known from here on)."""
    from wncs_mj.plugins import canonical_options, load_plugins

    plugins = tuple(load_plugins(getattr(args, "plugins", None) or ()))
    return plugins, canonical_options(getattr(args, "plugin_options", None) or ())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``wncs evaluate``'s options on ``parser``: one per
    :class:`EvaluationConfig` field (:func:`wncs_mj.config_args.add_dataclass_arguments`,
    help from the field's docstring entry), then the output options."""
    add_dataclass_arguments(parser, EvaluationConfig, flags=EVALUATION_FLAGS, metavars=EVALUATION_METAVARS,
                            tell_given=DELAY_FIELDS, skip=PLUGIN_FIELDS)
    add_plugin_arguments(parser)
    # --plant and --methods: None = not given (--plant is required unless --loops is given).
    parser.set_defaults(plant=None, methods=None)
    for action in parser._actions:
        if action.dest == "plant":
            action.help = action.help.replace(" (default %(default)s)", " (required unless --loops)")
        elif action.dest == "methods":
            action.help = action.help.replace("%(default)s", ",".join(EvaluationConfig().methods))
    parser.add_argument("--loops", default=None, metavar=LOOPS_FORMS.split(",")[0] + ",...",
                        help="run several loops sharing one channel: comma-separated PLANT:METHOD "
                             "entries (PLANT a registered name or MJCF path; *COUNT repeats one); "
                             "replaces --plant and --methods")
    parser.add_argument("--channels", type=int, default=None, metavar="C",
                        help="with --loops: SC packets the shared channel carries per step (>= 1, default 1)")
    parser.add_argument("--scheduler", default=None, metavar="|".join(SCHEDULERS),
                        help="with --loops: the joint SC scheduler (default lyapunov, the joint "
                             "drift-plus-penalty; round-robin, random and greedy-aoi are baselines)")
    parser.add_argument("--mac", default=None, metavar="|".join(MEDIUM_ACCESS),
                        help="with --loops: the medium access (default scheduled, the --scheduler "
                             "grants C packets a step; tdma fixed slots; slotted-aloha and csma: each loop "
                             "decides alone and contends)")
    parser.add_argument("--backoff-window", type=int, default=None, metavar="W",
                        help=f"with --loops --mac csma: mini-slots of the back-off (default {DEFAULT_BACKOFF_WINDOW})")
    parser.add_argument("--delay-steps", default=None, metavar="DIST",
                        help="the packet delay of both links (sets --sc-delay-steps and "
                             "--ca-delay-steps; refused if either is given with another value)")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="write config and metrics as JSON")
    parser.add_argument("--record", type=Path, default=None, metavar="FILE.rrd", help="write a rerun recording")
    parser.add_argument("--per-sim", type=Path, default=None, metavar="FILE.csv|FILE.parquet",
                        help="write one row per simulation and method (or loop), as CSV or (by the "
                             ".parquet suffix; pandas and pyarrow) Parquet: "
                             + ", ".join(PER_SIM_COLUMNS) + " (columns: docs/schema)")
    parser.add_argument("--record-sims", type=int, default=3, metavar="K",
                        help="record the first K simulations of each method (default %(default)s)")
    parser.add_argument("--connect", action="store_true", help="also stream the recording to a running rerun viewer")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def config_from_args(args: argparse.Namespace) -> EvaluationConfig:
    """The :class:`EvaluationConfig` the parsed arguments describe (validated).

    Under ``--loops`` the plant and methods are loop 0's (:class:`MultiLoopConfig`).

    Raises:
        ConfigError: ``--delay-steps`` disagrees with a per-link delay flag given too.
    """
    values = vars(args).copy()
    values["plugins"], values["plugin_options"] = plugin_values(args)
    both = values.pop("delay_steps", None)
    if both is not None:
        spec = canonical_delay("--delay-steps", both)
        for name in DELAY_FIELDS:
            flag = "--" + name.replace("_", "-")
            if name in values and canonical_delay(flag, values[name]) != spec:
                raise ConfigError(f"--delay-steps {both} disagrees with {flag} {values[name]}: "
                                  f"give one of them, or the same delay")
            values[name] = spec
    loops = getattr(args, "loops", None)
    if loops is None:
        if values.get("plant") is None:
            raise ConfigError("--plant is required (or --loops PLANT:METHOD,... for several loops)")
        if values.get("methods") is None:
            values["methods"] = EvaluationConfig().methods
    else:
        given = [flag for flag, key in (("--plant", "plant"), ("--methods", "methods")) if values.get(key) is not None]
        if given:
            raise ConfigError(f"{' and '.join(given)} with --loops: each loop names its plant and method "
                              f"({LOOPS_FORMS}); drop {' and '.join(given)}")
        first = parse_loops(loops)[0]
        values["plant"], values["methods"] = first.plant, (first.method,)
    return dataclass_from_args(EvaluationConfig, argparse.Namespace(**values))


def multi_loop_config_from_args(args: argparse.Namespace) -> MultiLoopConfig | None:
    """The :class:`MultiLoopConfig` of ``--loops`` (None without it; ``--channels`` and
    ``--scheduler`` are refused without it)."""
    loops = getattr(args, "loops", None)
    if loops is None:
        extra = [f for f, v in (("--channels", args.channels), ("--scheduler", args.scheduler),
                                ("--mac", getattr(args, "mac", None)),
                                ("--backoff-window", getattr(args, "backoff_window", None))) if v is not None]
        if extra:
            raise ConfigError(f"{' and '.join(extra)} only apply to a shared channel: give --loops "
                              f"{LOOPS_FORMS} too")
        return None
    mac = "scheduled" if getattr(args, "mac", None) is None else args.mac
    # a built-in without a back-off ignores the window (a plug-in may draw back-offs: accepted)
    if getattr(args, "backoff_window", None) is not None and mac in BUILTIN_MEDIUM_ACCESS \
            and mac not in BACKOFF_ACCESS:
        raise ConfigError(f"--backoff-window {args.backoff_window} with --mac {mac}: that medium access has no "
                          "back-off; accepted with --mac csma (or a plug-in that draws back-offs)")
    return MultiLoopConfig(loops=parse_loops(loops), evaluation=config_from_args(args),
                           channels=1 if args.channels is None else args.channels,
                           scheduler="lyapunov" if args.scheduler is None else args.scheduler,
                           mac="scheduled" if getattr(args, "mac", None) is None else args.mac,
                           backoff_window=(DEFAULT_BACKOFF_WINDOW if getattr(args, "backoff_window", None) is None
                                           else args.backoff_window))


def format_multi_loop_table(loops: list[dict[str, Any]], aggregate: dict[str, float]) -> str:
    """Per-loop metrics (one column per loop, headed ``k plant:method``), then the aggregate."""
    table = format_table({f"{k} {d['plant']}:{d['method']}": d["metrics"] for k, d in enumerate(loops)})
    w = max(len(k) for k in aggregate)
    agg = [f"{k.ljust(w)}  {_fmt(v)}" for k, v in aggregate.items() if not k.startswith("mean_")]
    return table + "\naggregate over loops:\n" + "\n".join(agg)


def format_table(metrics: dict[str, dict[str, float]]) -> str:
    """Metrics as a plain-text table: one row per metric, one column per method."""
    methods = list(metrics)
    keys = [k for k in METRIC_KEYS if any(k in metrics[m] for m in methods)]
    w0 = max(len(k) for k in keys)
    cols = [max(12, len(m)) for m in methods]
    lines = ["  ".join([" " * w0] + [m.rjust(c) for m, c in zip(methods, cols)])]
    for k in keys:
        cells = []
        for m, c in zip(methods, cols):
            v = metrics[m].get(k, float("nan"))
            cells.append(_fmt(v).rjust(c))
        lines.append("  ".join([k.ljust(w0)] + cells))
    return "\n".join(lines)


def _fmt(v: float) -> str:
    if not isinstance(v, (int, float)) or math.isnan(v):
        return "nan"
    if v == int(v) and abs(v) < 1e6:
        return f"{int(v)}"
    if abs(v) >= 1e4 or abs(v) < 1e-3:
        return f"{v:.4g}"
    return f"{v:.4f}"


def _strict(obj: Any) -> Any:
    """NaN/inf floats -> None (strict JSON), recursively."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    return obj


PER_SIM_COLUMNS: tuple[str, ...] = ("total_cost", "control_cost", "sc_count", "steps_run", "sc_rate",
                                     "sc_energy_j", "error_bound_share", "nonaffine_share", "diverged")
"""The per-simulation quantities of ``--per-sim`` (:func:`wncs_mj.loop.metrics.per_simulation`'s
``<name>_per_sim`` lists), after the ``schema_version``, ``method`` (or ``loop``, ``plant``)
and ``sim`` columns."""


def per_sim_rows(per: dict[str, Any], first: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per simulation of one method's :func:`~wncs_mj.loop.metrics.per_simulation`
    (``first``: the leading columns, e.g. the method)."""
    from wncs_mj import OUTPUT_SCHEMA_VERSION

    return [{"schema_version": OUTPUT_SCHEMA_VERSION, **first, "sim": i,
             **{c: (float(per[f"{c}_per_sim"][i]) if c != "diverged" else int(bool(per[f"{c}_per_sim"][i])))
                for c in PER_SIM_COLUMNS}}
            for i in range(int(per["sims"]))]


PER_SIM_SUFFIXES: tuple[str, ...] = (".csv", ".parquet")
"""``--per-sim`` formats by suffix: CSV, or Parquet (through pandas and pyarrow)."""


def check_per_sim_path(path: Path) -> None:
    """Refuse a ``--per-sim`` target before any work: a writable file ending in one of
    :data:`PER_SIM_SUFFIXES`; for Parquet, pandas and pyarrow importable."""
    check_output_path("--per-sim", path, suffix=PER_SIM_SUFFIXES, create_parents=False)
    if Path(path).suffix == ".parquet":
        import importlib.util

        missing = [m for m in ("pandas", "pyarrow") if importlib.util.find_spec(m) is None]
        if missing:
            raise ConfigError(f"--per-sim {str(path)!r}: Parquet needs {' and '.join(missing)} "
                              "(pip install pandas pyarrow); accepted otherwise a .csv name")


def write_per_sim(path: Path, rows: list[dict[str, Any]]) -> None:
    """The ``--per-sim`` table, atomically: CSV (NaN written empty) or, for a ``.parquet``
    name, Parquet through pandas (pyarrow; NaN as NaN)."""
    if Path(path).suffix == ".parquet":
        import io

        import pandas as pd

        buf = io.BytesIO()
        pd.DataFrame(rows).to_parquet(buf, index=False)
        atomic_write_bytes(path, buf.getvalue())
        return
    atomic_write_csv(path, rows, fmt=lambda v: "" if isinstance(v, float) and not math.isfinite(v) else v)


def write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` as strict JSON (NaN -> null) to ``path`` atomically."""
    atomic_write_text(path, json.dumps(_strict(payload), indent=2, sort_keys=False, allow_nan=False) + "\n")


def run(args: argparse.Namespace) -> int:
    """Run the evaluation the arguments describe; print the table; exit code 0.

    Outputs: ``--json`` is written atomically; ``--record`` to a temporary file renamed
    over the target when the recording is complete (an earlier complete file stays until
    then); each target is locked for the run, so a second command writing it is refused
    in one line; one file named by both is refused before any work."""
    config = config_from_args(args)
    if isinstance(args.record_sims, bool) or args.record_sims < 1:
        raise ConfigError(f"--record-sims {args.record_sims}: expected an integer >= 1")
    if args.json is not None:
        check_output_path("--json", args.json, create_parents=False)
    if args.record is not None:
        check_output_path("--record", args.record, suffix=".rrd", create_parents=False)
    if getattr(args, "per_sim", None) is not None:
        check_per_sim_path(args.per_sim)
    outputs = [(f, p) for f, p in (("--json", args.json), ("--record", args.record),
                                   ("--per-sim", getattr(args, "per_sim", None))) if p is not None]
    resolved = [Path(p).resolve() for _, p in outputs]
    if len(set(resolved)) < len(resolved):
        raise ConfigError("two outputs name one file (" + ", ".join(f"{f} {str(p)!r}" for f, p in outputs)
                          + "): accepted a different file for each")
    if args.json is not None and args.record is not None and Path(args.json).resolve() == Path(args.record).resolve():
        raise ConfigError(f"--json {str(args.json)!r} and --record {str(args.record)!r} name one file: accepted "
                          "two different files (the JSON would replace the recording)")
    if args.connect and args.record is None:
        raise ConfigError("--connect streams a recording: give --record FILE.rrd too")
    multi = multi_loop_config_from_args(args)
    with contextlib.ExitStack() as held:
        for flag, target in outputs:
            if target is not None:
                held.enter_context(output_lock(target, f"wncs evaluate {flag} {target}"))
        if multi is not None:
            return run_multi(args, multi)
        return _run_single(args, config)


def _run_single(args: argparse.Namespace, config: EvaluationConfig) -> int:
    """One loop per simulation (no ``--loops``): the body of :func:`run`."""
    check_plant_spec("--plant", config.plant)
    plant = load_plant(config.plant)
    check_fits_in_memory(
        f"--sims {config.sims} x --steps {config.steps} x {len(config.methods)} method(s), --nc {config.nc} "
        f"(closed-loop traces, plans and randomness)",
        evaluation_bytes(config.sims, config.steps, plant.state_dim, plant.control_dim,
                         len(config.methods),
                         delayed_links=sum(not s.is_zero for s in (config.sc_delay, config.ca_delay)),
                         nc=config.nc))

    setup, config, failed = prepare_each(config, plant)
    from wncs_mj.notices import error_model_mismatches, say_mismatches, say_unfinished, unfinished_checkpoints

    folder = resolve_checkpoints(config, plant.name)
    unfinished = unfinished_checkpoints(config.methods, folder)
    say_unfinished(unfinished)
    mismatched = error_model_mismatches(config.methods, folder, plant, config)
    say_mismatches(mismatched)
    recorder = None
    with contextlib.ExitStack() as stack:
        if args.record is not None:
            partial = stack.enter_context(replaced_when_complete(args.record))
            from wncs_mj.recording import RunRecorder  # (rerun loads only when recording)

            recorder = RunRecorder(partial, setup, range(min(args.record_sims, config.sims)),
                                   connect=bool(args.connect))
            stack.callback(recorder.close)  # closed before the rename (callbacks run last-in first)
        result = run_evaluation(setup, on_block=recorder.on_block if recorder else None,
                                progress=not args.no_progress)
        if recorder is not None:
            recorder.finish()  # the completion marker, written last
    plant = setup.plant

    payload = result.to_json_dict()
    if failed:
        payload["failed_methods"] = failed
    if unfinished:
        payload["unfinished_checkpoints"] = unfinished
    if mismatched:
        payload["error_model_mismatches"] = mismatched
    print(f"{plant.name}: {config.sims} sims x {config.steps} steps, dt {plant.control_period_s} s, "
          f"actuator {config.actuator}, SC/CA power {result.links.sc_power_w:.3g} W"
          + (", perfect comms" if config.perfect_comms else ""))
    print(format_table(result.metrics), flush=True)  # the results are seen even if the JSON cannot be written
    if args.json is not None:
        write_json_atomic(args.json, payload)
    if getattr(args, "per_sim", None) is not None:
        from wncs_mj.loop.metrics import per_simulation

        write_per_sim(args.per_sim, [row for m in config.methods for row in per_sim_rows(
            per_simulation(result.traces[m], config.lam, divergence_cost=config.divergence_cost), {"method": m})])
    from wncs_mj.notices import all_diverged_notice

    for line in all_diverged_notice([{"plant": plant.name, "method": m, **v}
                                     for m, v in result.metrics.items()], config.clip):
        print(line, file=sys.stderr)
    walls = ", ".join(f"{m} {s:.1f} s" for m, s in result.wall_s.items())
    code = _finish(args, walls)
    if failed:
        print(f"wncs evaluate: {len(failed)} of {len(failed) + len(config.methods)} methods not evaluated "
              f"({', '.join(failed)}; see above)", file=sys.stderr)
        return 1
    return code


def prepare_each(config: EvaluationConfig, plant: Any) -> tuple[Any, EvaluationConfig, dict[str, str]]:
    """``prepare_evaluation`` of ``config``; where a method proves impossible on the plant
    (``NotStabilisableError``: an oracle LQR on unactuated joints, a latent pair without a
    stabilising gain) with several methods, each method is tried alone and the ones that
    fail are dropped, each said in one line (stderr), so one method's failure does not
    take the others' results with it (input errors, such as a missing checkpoint, still
    refuse the whole run before work). Every method draws its own streams, so
    the others' results are those of the full run.

    Returns (setup, the config of the methods run, method -> error message of those dropped).

    Raises:
        WncsError: any other failure, or every method is impossible.
    """
    from wncs_mj.errors import NotStabilisableError

    try:
        return prepare_evaluation(config, plant=plant), config, {}
    except NotStabilisableError as exc:
        if len(config.methods) < 2:
            raise
        first = exc
    failed: dict[str, str] = {}
    for m in config.methods:
        try:
            prepare_evaluation(dataclasses.replace(config, methods=(m,), sims=1, steps=1), plant=plant)
        except NotStabilisableError as exc:
            failed[m] = str(exc)
    ok = tuple(m for m in config.methods if m not in failed)
    if not failed or not ok:
        raise first
    for m, msg in failed.items():
        print(f"{m}: not evaluated: {msg}", file=sys.stderr)
    config = dataclasses.replace(config, methods=ok)
    return prepare_evaluation(config, plant=plant), config, failed


def _finish(args: argparse.Namespace, walls: str) -> int:
    """The closing lines of a run: wall time (stderr), the files written; exit code 0."""
    print(f"wall time: {walls}", file=sys.stderr)
    for path in (args.json, args.record, getattr(args, "per_sim", None)):
        if path is not None:
            print(f"wrote {path}")
    return 0


def run_multi(args: argparse.Namespace, config: MultiLoopConfig) -> int:
    """``--loops``: run the scenario, print per-loop and aggregate metrics, write --json."""
    if args.connect:
        raise ConfigError("--connect with --loops: a scenario is recorded after its run; open the "
                          "--record file in the viewer instead")
    ev = config.evaluation
    dims = []
    for spec in dict.fromkeys(s.plant for s in config.loops):
        check_plant_spec("--loops", spec)
        plant = load_plant(spec)
        dims.append((sum(1 for s in config.loops if s.plant == spec), plant.state_dim, plant.control_dim))
    check_fits_in_memory(
        f"--sims {ev.sims} x --steps {ev.steps} x {config.n_loops} loop(s), --nc {ev.nc} "
        "(closed-loop traces, plans and randomness)",
        sum(evaluation_bytes(ev.sims, ev.steps, d, du, k,
                             delayed_links=sum(not s.is_zero for s in (ev.sc_delay, ev.ca_delay)),
                             nc=ev.nc, running_loops=k)
            for k, d, du in dims))
    setup = prepare_multi_loop(config)
    result = run_multi_loop(setup, progress=not args.no_progress)
    if args.json is not None:
        write_json_atomic(args.json, result.to_json_dict())
    if getattr(args, "per_sim", None) is not None:
        from wncs_mj.loop.metrics import per_simulation

        write_per_sim(args.per_sim, [row for k, (spec, tr) in enumerate(zip(config.loops, result.traces))
                                     for row in per_sim_rows(per_simulation(tr, ev.lam,
                                                                            divergence_cost=ev.divergence_cost),
                                                             {"loop": k, "plant": spec.plant,
                                                              "method": spec.method})])
    if args.record is not None:
        with replaced_when_complete(args.record) as partial:
            from wncs_mj.recording.multi_loop import record_multi_loop

            record_multi_loop(partial, setup, result, range(min(args.record_sims, ev.sims)))
    print(f"{config.n_loops} loops sharing {config.channels} channel(s), scheduler {config.scheduler}: "
          f"{ev.sims} sims x {ev.steps} steps, SC/CA power {result.settings['sc_power_w']:.3g} W")
    print(format_multi_loop_table(result.loops, result.aggregate))
    return _finish(args, f"{result.wall_s:.1f} s")
