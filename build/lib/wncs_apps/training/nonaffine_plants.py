"""Plant variants of the cubic pendulum for the ``nonaffine_map`` experiment (issue 17).

The paper gives no admissible input range for h(u) = u - u^3/3; the shipped plant uses
[-2, 2]. The map repeats the comparison at U_max in ``U_MAX_VALUES``: each variant is
models/double_pendulum_cubic.xml with only the ``control_low`` / ``control_high`` lines
changed to -U_max / +U_max (everything else, the comment included, byte for byte). The
committed files models/nonaffine_map/double_pendulum_cubic_<tag>.xml are what
:func:`variant_xml` gives (tests/test_nonaffine_plants.py checks it).

    python -m wncs_apps.training.nonaffine_plants [--out models/nonaffine_map]
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from wncs_mj.atomic import atomic_write_bytes
from wncs_mj.errors import ConfigError, WncsError

ROOT = Path(__file__).resolve().parents[1]
BASE_XML = ROOT / "models" / "double_pendulum_cubic.xml"
"""The plant the variants are made from."""
VARIANT_DIR = ROOT / "models" / "nonaffine_map"
"""Where the committed variants live."""
U_MAX_VALUES: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0)
"""Admissible input ranges |u_i| <= U_max of the map (COORD.md convention)."""

_LIMIT_LINE = re.compile(r'(<numeric name="control_(low|high)" data=")([^"]*)("/>)')


def variant_tag(u_max: float) -> str:
    """``u1``, ``u1p5``, ``u2``, ``u3``: the folder / file tag of a range (``.`` -> ``p``)."""
    if not (isinstance(u_max, (int, float)) and not isinstance(u_max, bool) and 0.0 < u_max < 1e6):
        raise ConfigError(f"u_max={u_max!r}: accepted a positive number")
    return "u" + f"{float(u_max):g}".replace(".", "p")


def _number(v: float) -> str:
    return f"{float(v):g}"


def variant_xml(u_max: float, base_text: str | None = None) -> str:
    """The MJCF text of the cubic pendulum with control limits [-u_max, u_max] on both inputs.

    ``base_text`` defaults to models/double_pendulum_cubic.xml. ConfigError if the base does
    not declare exactly one control_low and one control_high line.
    """
    variant_tag(u_max)  # validates
    text = BASE_XML.read_text() if base_text is None else base_text
    found: list[str] = []

    def sub(m: re.Match[str]) -> str:
        side = m.group(2)
        found.append(side)
        n = len(m.group(3).split())
        value = _number(-u_max if side == "low" else u_max)
        return m.group(1) + " ".join([value] * n) + m.group(4)

    out = _LIMIT_LINE.sub(sub, text)
    if sorted(found) != ["high", "low"]:
        raise ConfigError(f"{BASE_XML}: expected one control_low and one control_high <numeric>, "
                          f"found {found}")
    return out


def variant_path(u_max: float, directory: Path = VARIANT_DIR) -> Path:
    """``directory/double_pendulum_cubic_<tag>.xml``."""
    return directory / f"double_pendulum_cubic_{variant_tag(u_max)}.xml"


def write_variants(directory: Path = VARIANT_DIR) -> list[Path]:
    """Write every variant of ``U_MAX_VALUES`` into ``directory`` (atomically); their paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for u_max in U_MAX_VALUES:
        path = variant_path(u_max, directory)
        atomic_write_bytes(path, variant_xml(u_max).encode())
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wncs_apps.training.nonaffine_plants",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(VARIANT_DIR), help="folder of the variants")
    args = ap.parse_args(argv)
    try:
        for p in write_variants(Path(args.out)):
            print(p)
    except WncsError as exc:
        print(f"nonaffine_plants: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
