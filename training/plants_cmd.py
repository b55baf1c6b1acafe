"""``wncs plants``: list the registered plants, or describe one plant in full.

    wncs plants                                  # table of the registered plants
    wncs plants --plant NAME_OR_FILE             # that one plant as a table row
    wncs plants --describe NAME_OR_FILE [--json] [--plant-spec SPEC.json]

``--describe`` prints every derived quantity and where it came from: ``declared``
(``<custom>``), ``side-car`` (``FILE.wncs.json`` or ``--plant-spec``), ``default`` (the
documented rule) or ``found`` (the equilibrium search). ``--json`` prints
:meth:`wncs_mj.plants.Plant.describe`: its ``spec`` object uses the ``<custom>`` key names
and is a valid side-car as it stands.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from wncs_mj.errors import PlantError
from wncs_mj.plants import Plant, load_plant, registered_plants
from wncs_mj.plants.plant import refuse_nan_attributes

__all__ = ["add_arguments", "run", "describe_text"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", default=None,
                        help="list only this plant (registered name or MJCF path)")
    parser.add_argument("--describe", default=None, metavar="PLANT_OR_FILE",
                        help="print every derived quantity of this plant and its provenance")
    parser.add_argument("--json", action="store_true", help="with --describe: print JSON")
    parser.add_argument("--plant-spec", default=None, metavar="SPEC.json",
                        help="side-car spec for the plant (default: FILE.wncs.json beside it)")


def _fmt(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def describe_text(plant: Plant) -> str:
    """The human-readable ``--describe`` report of ``plant`` (one quantity per line)."""
    d = plant.describe()
    spec, prov = d["spec"], d["provenance"]
    D, Du = plant.state_dim, plant.control_dim
    lines = [f"plant {d['plant']}: {d['file']}",
             f"  identity sha256 {d['file_sha256']} (MJCF {d['mjcf_sha256'][:12]}, side-car "
             + (f"{d['spec_file']} sha256 {d['spec_sha256'][:12]})" if d["spec_file"]
                else "none)"),
             f"  state ({D}): {', '.join(d['state_names'])}",
             f"  controls ({Du}): {', '.join(d['control_names'])}",
             f"  physics: timestep {d['timestep_s']:g} s, integrator {d['integrator']}, "
             f"{d['n_substeps']} sub-steps per control period"]
    rows: list[tuple[str, str]] = []
    for key, value in spec.items():
        if key in ("state_weights", "control_weights"):
            n = D if key == "state_weights" else Du
            w = np.array(value).reshape(n, n)
            text = ("diag " + _fmt(np.diag(w).tolist())) if np.allclose(w, np.diag(np.diag(w))) \
                else _fmt(value)
        elif isinstance(value, list):
            text = _fmt(value)
        else:
            text = str(value)
        if key == "target_state" and prov[key] == "found":
            text += f" (distance from qpos0 {d['equilibrium_distance']:.6g})"
        rows.append((key, f"{text}  [{prov[key]}]"))
    rows.append(("holding_control", _fmt(d["holding_control"]) + "  [solved, mj_inverse]"))
    rows.append(("monotone_control_low/high",
                 f"{_fmt(d['monotone_control_low'])} / {_fmt(d['monotone_control_high'])}"
                 "  [control limits within h's monotone branch]"))
    width = max(len(k) for k, _ in rows)
    lines += [f"  {k.ljust(width)}  {v}" for k, v in rows]
    return "\n".join(lines)


def state_layout(name_or_path: str) -> str | None:
    """The state and control layout of a plant's MJCF, read without deriving anything
    (so it is shown where :class:`Plant` refuses a default); None if the file cannot be
    loaded at all."""
    import mujoco

    path = registered_plants().get(name_or_path, name_or_path)
    if not Path(path).is_file():  # (MuJoCo would print its own complaint about a folder first)
        return None
    try:
        refuse_nan_attributes(Path(path))  # (and its NaN warning)
    except PlantError:
        return None
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception:  # noqa: BLE001  (the Plant's own error says why)
        return None
    shell = Plant.__new__(Plant)
    shell.model = model
    Plant._build_state_maps(shell)
    controls = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator{i}"
                for i in range(model.nu)]
    return (f"plant {name_or_path}: state ({len(shell.state_names)}): {', '.join(shell.state_names)}\n"
            f"  controls ({len(controls)}): {', '.join(controls)}")


def run(args: argparse.Namespace) -> int:
    if args.describe is not None:
        try:
            plant = load_plant(args.describe, nthread=1, spec=args.plant_spec)
        except PlantError:
            layout = None if args.json else state_layout(args.describe)
            if layout is not None:  # what target_state and the other keys must hold
                print(layout)
            raise
        print(json.dumps(plant.describe(), indent=2) if args.json else describe_text(plant))
        return 0
    names = [args.plant] if args.plant is not None else list(registered_plants())
    rows = [("name", "file", "transmission", "D", "D'", "state", "controls", "limits")]
    for name in names:
        p = load_plant(name, nthread=1, spec=args.plant_spec)
        limits = " ".join(f"[{lo:g},{hi:g}]" for lo, hi in zip(p.control_low, p.control_high))
        rows.append((p.name, str(p.xml_path.name), p.transmission.name, str(p.state_dim),
                     str(p.control_dim), ",".join(p.state_names), ",".join(p.control_names),
                     limits))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return 0
