"""Re-measure the README's "outside plants" table: MJCF files nobody here wrote, used unedited.

    python tools/outside_plants.py [--out runs/outside] [--sims 20] [--steps 1000] [--only NAME,...]

For each plant file it runs the README's documented commands at the quick preset, as a
user would (each a ``wncs`` process, its output in ``OUT/NAME/``, its log in
``OUT/NAME/<step>.log``):

    wncs collect  --plant FILE --preset quick --out OUT/NAME/data.npz
    wncs train    --plant FILE --data OUT/NAME/data.npz --model proposed --preset quick --threads 1 --out OUT/NAME
    wncs fit-error --checkpoint OUT/NAME/proposed --plant FILE
    wncs evaluate --plant FILE --checkpoints OUT/NAME --methods proposed,oracle --sims N [--perfect-comms] --json ...

A step whose output is already there is not run again (a training that stopped keeps its
``resume.pt`` and is continued with ``--resume``), so an interrupted run picks up where it
stopped. Then it prints the markdown table: per method and link, the bounded share (never
left the divergence bound: the paper's "stable"), the settled share (the settle test) and
the diverged count, of N simulations.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _dm_control_suite_file(name: str) -> Path:
    """``dm_control/suite/NAME`` of the installed dm_control (found, not imported: importing
    dm_control.suite loads every domain)."""
    import importlib.util

    spec = importlib.util.find_spec("dm_control")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("dm_control is not installed (pip install -e .)")
    return Path(list(spec.submodule_search_locations)[0]) / "suite" / name


PLANTS: dict[str, tuple[str, str]] = {
    # name -> (how the README names the file, where its target comes from)
    "dm_control_cartpole": ("dm_control `suite/cartpole.xml`", "qpos0 (holdable)"),
    "dm_control_pendulum": ("dm_control `suite/pendulum.xml`", "qpos0 (holdable)"),
    "dm_control_acrobot": ("dm_control `suite/acrobot.xml`", "qpos0 (holdable)"),
    "offaxis_cartpole": ("`docs/outside_plants/offaxis_cartpole.xml` (pole geom 1 mm off the hinge axis)",
                         "found, θ = −atan(0.002)"),
}


def plant_file(name: str) -> Path:
    """The MJCF file of one of :data:`PLANTS`."""
    if name == "offaxis_cartpole":
        return ROOT / "docs" / "outside_plants" / "offaxis_cartpole.xml"
    return _dm_control_suite_file(name.removeprefix("dm_control_") + ".xml")


def _wncs(args: list[str], log: Path) -> None:
    """Run one ``wncs`` command, its output to ``log``; exit naming the log if it fails."""
    cmd = [sys.executable, "-m", "wncs_apps.cli", *args]
    print(f"  wncs {' '.join(args)}", flush=True)
    start = time.perf_counter()
    with open(log, "w") as out:
        rc = subprocess.call(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
    print(f"    {time.perf_counter() - start:.0f} s, exit {rc}", flush=True)
    if rc != 0:
        raise SystemExit(f"wncs {args[0]} failed (exit {rc}); see {log}")


def run_plant(name: str, out: Path, sims: int, steps: int) -> dict[str, dict[str, dict[str, float]]]:
    """The documented commands for one plant; ``{link: {method: metrics}}``."""
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    plant = str(plant_file(name))
    data = folder / "data.npz"
    checkpoint = folder / "proposed"
    if not data.exists():
        _wncs(["collect", "--plant", plant, "--preset", "quick", "--out", str(data), "--no-progress"],
              folder / "collect.log")
    if not (checkpoint / "model.pt").exists() or (checkpoint / "resume.pt").exists():
        resume = ["--resume"] if (checkpoint / "resume.pt").exists() else []
        _wncs(["train", "--plant", plant, "--data", str(data), "--model", "proposed", "--preset", "quick",
               "--threads", "1", "--device", "cpu", "--out", str(folder), "--no-progress", *resume],
              folder / "train.log")
    if not (checkpoint / "error_model.json").exists():
        _wncs(["fit-error", "--checkpoint", str(checkpoint), "--plant", plant, "--no-progress"],
              folder / "fit_error.log")
    results: dict[str, dict[str, dict[str, float]]] = {}
    for link, extra in (("perfect", ["--perfect-comms"]), ("link", [])):
        path = folder / f"evaluate_{link}_{sims}x{steps}.json"
        if not path.exists():
            _wncs(["evaluate", "--plant", plant, "--checkpoints", str(folder), "--methods", "proposed,oracle",
                   "--sims", str(sims), "--steps", str(steps), "--json", str(path), "--no-progress", *extra],
                  folder / f"evaluate_{link}.log")
        results[link] = json.loads(path.read_text())["methods"]
    return results


def cell(metrics: dict[str, float], sims: int) -> str:
    """``bounded / settled (diverged)`` of ``sims`` simulations."""
    bounded = round(metrics["bounded_fraction"] * sims)
    settled = round(metrics["stabilised_fraction"] * sims)
    return f"{bounded}/{sims} / {settled}/{sims} ({int(metrics['diverged'])})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "outside")
    parser.add_argument("--sims", type=int, default=20)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--only", default=",".join(PLANTS), help=f"comma-separated subset of {', '.join(PLANTS)}")
    args = parser.parse_args()
    names = [n for n in args.only.split(",") if n]
    unknown = [n for n in names if n not in PLANTS]
    if unknown:
        raise SystemExit(f"unknown plant(s) {unknown}: valid are {', '.join(PLANTS)}")
    rows = []
    for k, name in enumerate(names, 1):
        print(f"outside plants: {k}/{len(names)} {name}", flush=True)
        start = time.perf_counter()
        r = run_plant(name, args.out, args.sims, args.steps)
        label, target = PLANTS[name]
        meta = json.loads((args.out / name / "proposed" / "meta.json").read_text())
        rows.append(f"| {label} | {target} | {cell(r['perfect']['proposed'], args.sims)} | "
                    f"{cell(r['perfect']['oracle'], args.sims)} | {cell(r['link']['proposed'], args.sims)} | "
                    f"{cell(r['link']['oracle'], args.sims)} | {meta['epochs_run']} ({meta['best_epoch']}) |")
        print(f"  {time.perf_counter() - start:.0f} s", flush=True)
    print()
    print("| plant file | target | proposed, perfect comms | oracle, perfect comms | proposed, over the link "
          "| oracle, over the link | proposed: epochs (best) |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
