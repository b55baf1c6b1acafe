"""Copy a ``wncs reproduce`` report and its figures into the documentation (``docs/results/<preset>/``).

    python tools/publish_report.py runs/reproduce-quick docs/results/quick

Copies ``report.md`` and every PNG it shows; a link to a file that is not copied (the
``.rrd`` recordings, the CSVs) keeps its text and loses its target, so the site's build
(warnings as errors) has no broken link, and the page says where the run wrote them.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
from pathlib import Path

LINK = re.compile(r"(!?)\[([^\]]*)\]\(([^)#][^)]*)\)")


def publish(out: Path, dest: Path) -> list[Path]:
    """Copy ``out/report.md`` (links rewritten) and its PNGs to ``dest``; the files written."""
    report = out / "report.md"
    if not report.is_file():
        raise SystemExit(f"{report}: no report (run wncs reproduce --out {out})")
    dest.mkdir(parents=True, exist_ok=True)
    for old in dest.glob("*.png"):
        old.unlink()
    written = []

    def relink(m: re.Match[str]) -> str:
        bang, text, target = m.groups()
        src = out / target
        if bang and target.endswith(".png") and src.is_file():
            shutil.copy2(src, dest / Path(target).name)
            written.append(dest / Path(target).name)
            return m.group(0)
        return f"`{text}`" if not bang else text

    text = LINK.sub(relink, report.read_text())
    (dest / "report.md").write_text(text)
    return [dest / "report.md", *written]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="a wncs reproduce --out folder")
    ap.add_argument("dest", type=Path, help="where the documentation keeps it (docs/results/<preset>)")
    args = ap.parse_args(argv)
    files = publish(args.out, args.dest)
    print(f"wrote {len(files)} files to {args.dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
