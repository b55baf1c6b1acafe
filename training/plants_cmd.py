"""``wncs plants``: list the registered plants (file, transmission, dimensions)."""

from __future__ import annotations

import argparse

from wncs_mj.plants import load_plant, registered_plants


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", default=None,
                        help="describe this plant (registered name or MJCF path) instead")


def run(args: argparse.Namespace) -> int:
    names = [args.plant] if args.plant is not None else list(registered_plants())
    rows = [("name", "file", "transmission", "D", "D'", "state", "controls", "limits")]
    for name in names:
        p = load_plant(name, nthread=1)
        limits = " ".join(f"[{lo:g},{hi:g}]" for lo, hi in zip(p.control_low, p.control_high))
        rows.append((p.name, str(p.xml_path.name), p.transmission.name, str(p.state_dim),
                     str(p.control_dim), ",".join(p.state_names), ",".join(p.control_names),
                     limits))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return 0
