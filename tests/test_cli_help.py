"""``wncs --help`` stays light (no torch, python-control, cvxpy, matplotlib, rerun) and
every command's help states each default once and shows its accepted values."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys

import pytest

from wncs_apps.cli import COMMANDS, build_parser

HEAVY = ("torch", "control", "cvxpy", "matplotlib", "rerun", "dm_control", "scipy.optimize")

_PROBE = """
import json, sys
from wncs_apps.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print(json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)), file=sys.stderr)
"""


def _heavy_imports(argv: list[str]) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE.format(argv=argv, heavy=HEAVY)],
                         capture_output=True, text=True, timeout=300,
                         env={**__import__("os").environ, "MUJOCO_GL": "disable"})
    return json.loads(out.stderr.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [["--help"], [], ["plants"], ["no-such-command"]])
def test_top_level_help_and_plants_import_nothing_heavy(argv: list[str]) -> None:
    assert _heavy_imports(argv) == []


def test_a_command_help_still_registers_that_commands_options() -> None:
    out = subprocess.run([sys.executable, "-m", "wncs_apps.cli", "evaluate", "--help"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "--snr-db" in out.stdout and "--actuator {cache,b1,b2}" in out.stdout


def _command_parsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == set(COMMANDS)
    return dict(sub.choices)


_DEFAULT = re.compile(r"\(?\bdefault\b[:,;]?\s*([^()\s;,]*)", re.IGNORECASE)
_CHOICE_LIST = re.compile(r"\bone of [\w-]+(\|[\w-]+)+|\beach in [\w-]+(\|[\w-]+)+")


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_option_states_its_default_once_and_shows_its_choices(name: str) -> None:
    parser = _command_parsers()[name]
    formatter = parser._get_formatter()
    for action in parser._actions:
        if not action.option_strings or action.help in (None, argparse.SUPPRESS):
            continue
        text = " ".join(formatter._expand_help(action).split())
        flag = action.option_strings[-1]
        defaults = [v.rstrip(".)") for v in _DEFAULT.findall(text)]
        stated = [v for v in defaults if v]
        assert len(stated) == len(set(stated)), f"{name} {flag}: default stated twice: {text}"
        assert "(default None)" not in text and "(default: None)" not in text, f"{name} {flag}: {text}"
        assert "None means" not in text and "CHECKPOINTS_DIR" not in text, f"{name} {flag}: {text}"
        # the accepted values in the usage when the help lists them
        if _CHOICE_LIST.search(text):
            shown = action.choices is not None or (action.metavar is not None and (
                "{" in action.metavar or "|" in action.metavar))
            assert shown, f"{name} {flag}: choices hidden behind {action.metavar or action.dest.upper()}"


def test_the_doubled_default_that_was_reported_is_gone() -> None:
    text = " ".join(_command_parsers()["evaluate"].format_help().split())
    assert "(default 50). (default 50)" not in text and "(default 50)" in text
    assert "--clip {range,monotone}" in text and "--methods {proposed,dkac,dkuc,oracle}[,...]" in text
