"""The ``wncs`` console script: one sub-command per module.

Each command module defines ``add_arguments(parser)`` and ``run(args) -> int``; this file
only dispatches, so commands can be added without touching each other. Errors derived
from :class:`wncs_mj.errors.WncsError` are printed as one line and exit non-zero.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import re
import sys

os.environ.setdefault("MUJOCO_GL", "disable")

MUJOCO_GL_VALUES: tuple[str, ...] = ("disable", "disabled", "off", "false", "0", "enable", "enabled", "on", "true",
                                     "1", "glfw", "", "glx", "egl", "osmesa", "wgl", "cgl")
"""What MuJoCo's import accepts for MUJOCO_GL (any other value makes ``import mujoco``
raise). No wncs command renders with OpenGL (recordings carry geometry, the viewer draws
it), so an unknown value is set aside for this process with one line instead of failing."""
if os.environ["MUJOCO_GL"].lower().strip() not in MUJOCO_GL_VALUES:
    print(f"wncs: MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not one MuJoCo accepts ({', '.join(v for v in MUJOCO_GL_VALUES if v)}); "
          "no wncs command renders, so it runs with MUJOCO_GL=disable", file=sys.stderr)
    os.environ["MUJOCO_GL"] = "disable"

# command name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "plants": ("wncs_apps.training.plants_cmd", "list the registered plants"),
    "collect": ("wncs_apps.training.collect", "collect random-action rollouts into a dataset"),
    "train": ("wncs_apps.training.train", "train a deep-Koopman model"),
    "fit-error": ("wncs_apps.training.fit_error", "fit the polynomial prediction-error model"),
    "evaluate": ("wncs_apps.eval.evaluate", "run the batched closed-loop evaluation"),
    "replay": ("wncs_apps.eval.replay", "open a .rrd recording"),
    "reproduce": ("wncs_apps.eval.reproduce", "run the paper's experiments and write the report"),
    "sweep": ("wncs_apps.eval.sweep", "run a grid of evaluate settings (x seeds) into one CSV, on an executor"),
}


DESCRIPTION = ("wncs-mj: wireless networked control with deep-Koopman controllers on MuJoCo "
               "plants. One sub-command per step: collect data, train, fit the error model, "
               "evaluate, replay, reproduce the paper's experiments.")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default, except where its help already states one or the
    default is empty (None, False: a switch that is off, an option that is unset)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "%(default)" in text or "default" in text.lower():
            return text
        if action.default is None or action.default is False or action.default is argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)


def _command_of(argv: list[str]) -> str | None:
    """The sub-command ``argv`` names: its first word that is not an option (None when
    there is none, e.g. ``wncs --help``). The top-level parser has no option taking a
    value, so the first non-option word is the command."""
    for word in argv:
        if word == "--":
            return None
        if not word.startswith("-"):
            return word
    return None


NEGATIVE_NUMBER = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$|^-inf(?:inity)?$", re.IGNORECASE)
"""What argparse reads as a negative number rather than an option (its own pattern
leaves out exponents: ``--snr-db -1e3`` was "expected one argument")."""


def build_parser(only: str | None | tuple[()] = ()) -> argparse.ArgumentParser:
    """The ``wncs`` parser.

    Args:
        only: import and register the arguments of this command alone (the others are
            listed by name and help; their modules, and torch, MuJoCo, python-control ...
            behind them, are not imported); None: no command's module; the default
            ``()``: every command's (for tests that read every command's help).
    """
    parser = argparse.ArgumentParser(prog="wncs", description=DESCRIPTION,
                                     formatter_class=HelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        cmd = sub.add_parser(name, help=help_text, description=help_text,
                             formatter_class=HelpFormatter)
        cmd._negative_number_matcher = NEGATIVE_NUMBER  # --snr-db -1e3 is a value, not an option
        if only != () and name != only:
            continue
        module = importlib.import_module(module_name)
        module.add_arguments(cmd)
        options = {o for a in cmd._actions for o in a.option_strings}
        if "--plant" in options and "--plant-spec" not in options:
            cmd.add_argument("--plant-spec", default=None, metavar="SPEC.json",
                             help="side-car spec for --plant (default: FILE.wncs.json beside it)")
        cmd.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    from wncs_mj.errors import WncsError

    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_of(argv)
    # Only the named command's module is imported: ``wncs --help`` and ``wncs plants``
    # stay clear of torch, python-control and the other heavy imports.
    args = build_parser(only=command if command in COMMANDS else None).parse_args(argv)
    try:
        if getattr(args, "plant", None) is not None:
            from wncs_mj.plants import use_spec

            use_spec(args.plant, getattr(args, "plant_spec", None))
        return int(args._module.run(args) or 0)
    except WncsError as exc:
        print(f"wncs {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"wncs {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        where = exc.filename or "the output"
        print(f"wncs {args.command}: error: no space left writing {where} ({exc.strerror}); what was finished "
              "before it is kept: free space, or write elsewhere, and run again", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
