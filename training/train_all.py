"""Train several (plant, model) pairs as parallel tasks: one ``wncs train`` process each.

    python -m wncs_apps.training.train_all --preset paper --out checkpoints_paper [--jobs N] [--device auto]
        [--threads T] [--plants P1,P2] [--models proposed,dkac,dkuc] [--seed 0] [--epochs E] [--log-dir DIR]

At most ``--jobs`` processes run at once (``concurrent.futures`` over subprocesses; no
scheduler beyond that). Each writes ``OUT/<plant>/<model>/`` and logs to
``LOG_DIR/train_<plant>_<model>.log``; a pair whose ``resume.pt`` exists continues with
``--resume`` (the same result as an uninterrupted run on the same device and threads).
Every process collects its own data with the preset's collect seed, so the three models of
a plant see the same dataset. ``--threads`` defaults to the cores this process may use
divided by ``--jobs`` (at least 1). Prints one line per finished pair; the exit status is
1 if any pair failed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from wncs_apps.training.presets import PRESETS
from wncs_apps.training.train import DEVICES, available_cores, resolve_device
from wncs_mj.errors import ConfigError, WncsError
from wncs_mj.koopman.checkpoint import RESUME_FILE
from wncs_mj.koopman.models import MODEL_KINDS
from wncs_mj.validation import check_choice, check_int

SHIPPED_PLANTS = ("double_pendulum_tanh", "double_pendulum_cubic", "cartpole")
"""The plants of the shipped checkpoints (checkpoints/<plant>/)."""


@dataclass(frozen=True)
class TrainAllConfig:
    """One batch of training runs.

    Attributes:
        plants: registered plant names (or MJCF paths).
        models: model kinds, each in ``MODEL_KINDS``.
        preset: training preset name.
        out: output root; pair (P, M) goes to ``out/P/M/``.
        jobs: processes at once (>= 1).
        threads: torch CPU threads per process (>= 1).
        device: ``auto``, ``cpu`` or ``cuda``, passed to every process.
        seed: model seed of every run.
        log_dir: one log file per pair.
        epochs: maximum epochs (None: the preset's).
    """

    plants: tuple[str, ...]
    models: tuple[str, ...]
    preset: str
    out: Path
    jobs: int
    threads: int
    device: str
    seed: int
    log_dir: Path
    epochs: int | None = None

    def __post_init__(self) -> None:
        if not self.plants or not self.models:
            raise ConfigError(f"plants={self.plants!r} / models={self.models!r}: accepted non-empty lists")
        for m in self.models:
            check_choice("model", m, MODEL_KINDS)
        check_choice("preset", self.preset, sorted(PRESETS))
        check_choice("device", self.device, DEVICES)
        check_int("jobs", self.jobs)
        check_int("threads", self.threads)
        check_int("seed", self.seed, 0)
        if self.epochs is not None:
            check_int("epochs", self.epochs)

    def pairs(self) -> list[tuple[str, str]]:
        """(plant, model) in plant-major order."""
        return [(p, m) for p in self.plants for m in self.models]


def train_command(cfg: TrainAllConfig, plant: str, model: str) -> list[str]:
    """The ``wncs train`` command line of one pair (``--resume`` if its resume state exists)."""
    out = cfg.out / Path(plant).stem
    cmd = [sys.executable, "-m", "wncs_apps.cli", "train", "--plant", plant, "--model", model,
           "--preset", cfg.preset, "--seed", str(cfg.seed), "--out", str(out), "--device", cfg.device,
           "--threads", str(cfg.threads), "--no-progress"]
    if cfg.epochs is not None:
        cmd += ["--epochs", str(cfg.epochs)]
    if (out / model / RESUME_FILE).is_file():
        cmd.append("--resume")
    return cmd


def run_pair(cfg: TrainAllConfig, plant: str, model: str) -> tuple[str, str, int, float, Path]:
    """Run one pair to completion: (plant, model, exit status, seconds, log path)."""
    log = cfg.log_dir / f"train_{Path(plant).stem}_{model}.log"
    t0 = time.perf_counter()
    with open(log, "w") as f:
        rc = subprocess.run(train_command(cfg, plant, model), stdout=f, stderr=subprocess.STDOUT).returncode
    return plant, model, rc, time.perf_counter() - t0, log


def train_all(cfg: TrainAllConfig) -> int:
    """Run every pair, ``cfg.jobs`` at a time; returns the number of failed pairs."""
    cfg.log_dir.mkdir(parents=True, exist_ok=True)
    failed = 0
    with ThreadPoolExecutor(max_workers=cfg.jobs) as pool:
        futures = [pool.submit(run_pair, cfg, p, m) for p, m in cfg.pairs()]
        for fut in as_completed(futures):
            plant, model, rc, seconds, log = fut.result()
            if rc == 0:
                print(f"trained {plant}/{model} in {seconds:.0f} s", flush=True)
            else:
                failed += 1
                print(f"FAILED train {plant}/{model} (exit {rc}, see {log})", flush=True)
    return failed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wncs_apps.training.train_all", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--preset", default="quick", help=f"training preset ({', '.join(sorted(PRESETS))})")
    ap.add_argument("--out", required=True, help="output root: OUT/<plant>/<model>/")
    ap.add_argument("--jobs", type=int, default=min(available_cores(), 9), help="processes at once")
    ap.add_argument("--threads", type=int, default=None,
                    help="torch CPU threads per process (default: cores / jobs, at least 1)")
    ap.add_argument("--device", default="auto", help=f"passed to wncs train ({', '.join(DEVICES)})")
    ap.add_argument("--plants", default=",".join(SHIPPED_PLANTS), help="comma list of plants")
    ap.add_argument("--models", default=",".join(MODEL_KINDS), help="comma list of model kinds")
    ap.add_argument("--seed", type=int, default=0, help="model seed")
    ap.add_argument("--epochs", type=int, default=None, help="maximum epochs (default: the preset's)")
    ap.add_argument("--log-dir", default="/tmp/wncs_train_logs", help="one log per pair")
    args = ap.parse_args(argv)
    try:
        jobs = args.jobs
        threads = args.threads if args.threads is not None else max(1, available_cores() // max(1, jobs))
        cfg = TrainAllConfig(
            plants=tuple(p for p in args.plants.split(",") if p),
            models=tuple(m for m in args.models.split(",") if m),
            preset=args.preset, out=Path(args.out), jobs=jobs, threads=threads, device=args.device,
            seed=args.seed, log_dir=Path(args.log_dir), epochs=args.epochs,
        )
        resolve_device(cfg.device)  # refuse --device cuda here, before any process starts
    except WncsError as exc:
        print(f"train_all: error: {exc}", file=sys.stderr)
        return 2
    return 1 if train_all(cfg) else 0


if __name__ == "__main__":
    sys.exit(main())
