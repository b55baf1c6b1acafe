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

Examples::

    wncs evaluate --plant double_pendulum_cubic
    wncs evaluate --plant cartpole --methods oracle --sims 8 --steps 200 --json out.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from wncs_mj.atomic import atomic_write_text
from wncs_mj.errors import ConfigError
from wncs_mj.loop import (ACTUATOR_POLICIES, METHODS, METRIC_KEYS, EvaluationConfig,
                          prepare_evaluation, run_evaluation)
from wncs_mj.plants import load_plant
from wncs_mj.recording import RunRecorder
from wncs_mj.validation import (check_fits_in_memory, check_output_path, check_plant_spec,
                                evaluation_bytes)

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``wncs evaluate``'s options on ``parser``."""
    d = EvaluationConfig()
    parser.add_argument("--plant", required=True, help="registered plant name or MJCF path")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help=f"comma-separated methods among {','.join(METHODS)} (default: all)")
    parser.add_argument("--actuator", default=d.actuator, help=f"CA-failure policy: {'|'.join(ACTUATOR_POLICIES)}")
    parser.add_argument("--checkpoints", type=Path, default=None, metavar="DIR",
                        help="folder holding <method>/ checkpoints (default checkpoints/<plant>/)")
    parser.add_argument("--sims", type=int, default=d.sims, help="simulations N (default %(default)s)")
    parser.add_argument("--steps", type=int, default=d.steps, help="control steps T (default %(default)s)")
    parser.add_argument("--seed", type=int, default=d.seed, help="root seed (default %(default)s)")
    parser.add_argument("--outage", type=float, default=d.outage, help="outage threshold in (0,1) (default %(default)s)")
    parser.add_argument("--snr-db", type=float, default=d.snr_db, help="SNR threshold gamma0, dB (default %(default)s)")
    parser.add_argument("--kappa", type=float, default=d.kappa, help="Rician K-factor (default %(default)s)")
    parser.add_argument("--V", type=float, default=d.V, dest="V", help="drift-plus-penalty weight V (default %(default)s)")
    parser.add_argument("--lambda", type=float, default=d.lam, dest="lam",
                        help="weight of transmissions in the total cost (default %(default)s)")
    parser.add_argument("--delta", type=float, default=d.delta, help="prediction-error threshold (default %(default)s)")
    parser.add_argument("--nc", type=int, default=d.nc, help="planned actions per command packet N_c (default %(default)s)")
    parser.add_argument("--path-loss-db", type=float, default=d.path_loss_db, help="path loss, dB (default %(default)s)")
    parser.add_argument("--battery-j", type=float, default=d.battery_j, help="initial battery, J (default %(default)s)")
    parser.add_argument("--sensing-j", type=float, default=d.sensing_j, help="sensing energy per step, J (default %(default)s)")
    parser.add_argument("--recharge-steps", type=int, default=None, metavar="T'", help="recharge period in steps (default: never)")
    parser.add_argument("--perfect-comms", action="store_true", help="deliver every state and command")
    parser.add_argument("--force-ca-failures", type=int, default=0, metavar="K",
                        help="K consecutive CA failures from --ca-failure-start (default 0)")
    parser.add_argument("--ca-failure-start", type=int, default=d.ca_failure_start,
                        help="first step of the forced CA failures (default %(default)s)")
    parser.add_argument("--noise-std", type=float, default=d.noise_std,
                        help="plant-noise std per state entry (default %(default)s)")
    # -- issue 8's options (EvaluationConfig clip, ca_feedback, divergence_cost). One
    # block, so that a generator of flags from dataclasses.fields(EvaluationConfig)
    # can replace it whole.
    parser.add_argument("--clip", default=d.clip,
                        help="what controllers clip u to: range = the admissible control range "
                             "(MJCF ctrlrange), monotone = h's monotone branch, prior knowledge "
                             "(default %(default)s)")
    parser.add_argument("--ca-feedback", default=d.ca_feedback,
                        help="what the controller learns of applied actions: none, piggyback "
                             "(= none with zero delay), ack (per-step, same fading block) "
                             "(default %(default)s)")
    parser.add_argument("--divergence-cost", default=d.divergence_cost,
                        help="diverged sims: hold = last finite state's stage cost for the "
                             "remaining steps, averages over T; steps_run = old averaging "
                             "(default %(default)s)")
    parser.add_argument("--initial-box-scale", type=float, default=d.initial_box_scale,
                        help="scale of the plant's initial-state box about x0 (default %(default)s)")
    # -- end of issue 8's options
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="write config and metrics as JSON")
    parser.add_argument("--record", type=Path, default=None, metavar="FILE.rrd", help="write a rerun recording")
    parser.add_argument("--record-sims", type=int, default=3, metavar="K",
                        help="record the first K simulations of each method (default %(default)s)")
    parser.add_argument("--connect", action="store_true", help="also stream the recording to a running rerun viewer")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def config_from_args(args: argparse.Namespace) -> EvaluationConfig:
    """The :class:`EvaluationConfig` the parsed arguments describe (validated)."""
    methods = tuple(m.strip() for m in str(args.methods).split(",") if m.strip())
    return EvaluationConfig(
        plant=args.plant, methods=methods, actuator=args.actuator, checkpoints=args.checkpoints,
        sims=args.sims, steps=args.steps, seed=args.seed, outage=args.outage, snr_db=args.snr_db,
        kappa=args.kappa, V=args.V, lam=args.lam, delta=args.delta, nc=args.nc,
        path_loss_db=args.path_loss_db, battery_j=args.battery_j, sensing_j=args.sensing_j,
        recharge_steps=args.recharge_steps, perfect_comms=bool(args.perfect_comms),
        force_ca_failures=args.force_ca_failures, ca_failure_start=args.ca_failure_start,
        noise_std=args.noise_std, clip=args.clip, ca_feedback=args.ca_feedback,
        divergence_cost=args.divergence_cost, initial_box_scale=args.initial_box_scale)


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


def write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` as strict JSON (NaN -> null) to ``path`` atomically."""
    atomic_write_text(path, json.dumps(_strict(payload), indent=2, sort_keys=False, allow_nan=False) + "\n")


def run(args: argparse.Namespace) -> int:
    """Run the evaluation the arguments describe; print the table; exit code 0."""
    config = config_from_args(args)
    if isinstance(args.record_sims, bool) or args.record_sims < 1:
        raise ConfigError(f"--record-sims {args.record_sims}: expected an integer >= 1")
    if args.json is not None:
        check_output_path("--json", args.json, create_parents=False)
    if args.record is not None:
        check_output_path("--record", args.record, suffix=".rrd", create_parents=False)
    if args.connect and args.record is None:
        raise ConfigError("--connect streams a recording: give --record FILE.rrd too")
    check_plant_spec("--plant", config.plant)
    plant = load_plant(config.plant)
    check_fits_in_memory(
        f"--sims {config.sims} x --steps {config.steps} x {len(config.methods)} method(s) "
        f"(closed-loop traces and randomness)",
        evaluation_bytes(config.sims, config.steps, plant.state_dim, plant.control_dim,
                         len(config.methods)))

    setup = prepare_evaluation(config, plant=plant)
    recorder = None
    if args.record is not None:
        recorder = RunRecorder(args.record, setup, range(min(args.record_sims, config.sims)),
                               connect=bool(args.connect))
    try:
        result = run_evaluation(setup, on_block=recorder.on_block if recorder else None,
                                progress=not args.no_progress)
        if recorder is not None:
            recorder.finish()  # the completion marker, written last
    finally:
        if recorder is not None:
            recorder.close()
    plant = setup.plant

    payload = result.to_json_dict()
    if args.json is not None:
        write_json_atomic(args.json, payload)
    print(f"{plant.name}: {config.sims} sims x {config.steps} steps, dt {plant.control_period_s} s, "
          f"actuator {config.actuator}, SC/CA power {result.links.sc_power_w:.3g} W"
          + (", perfect comms" if config.perfect_comms else ""))
    print(format_table(result.metrics))
    walls = ", ".join(f"{m} {s:.1f} s" for m, s in result.wall_s.items())
    print(f"wall time: {walls}", file=sys.stderr)
    if args.json is not None:
        print(f"wrote {args.json}")
    if args.record is not None:
        print(f"wrote {args.record}")
    return 0
