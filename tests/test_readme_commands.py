"""The README's and the documentation pages' ``wncs`` commands parse as written (argparse
level; nothing runs).

Every ``wncs ...`` line of a README code block (indented or fenced; ``\\`` continuations
and synopsis lines that go on with ``[`` joined; ``&&`` chains split; ``# comments``
dropped) and every inline ``wncs ...`` code span is checked against today's CLI:

* a literal command (no placeholder) must be accepted whole by ``wncs``'s parser;
* a synopsis or template (the README's convention: ``[...]`` optional, ``a|b`` and
  ``{a,b}`` one of, CAPITALS or ``<name>`` placeholders) and an inline span, which may
  be a fragment, must name only options the command has, and every literal value and
  every listed alternative must be one the option accepts (its type and choices).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from wncs_apps.cli import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = (README, *sorted((ROOT / "docs").glob("*.md")))
"""The README and every Markdown page of the documentation site."""
PLACEHOLDER = re.compile(r"^(?:[A-Z][A-Z0-9_]*'?(?:\.[a-z]+)?|.*<[^>]+>.*|\.\.\.)$")
"""A placeholder value: ``P``, ``DIR``, ``FILE.npz``, ``T'``, ``DIR/<model>``, ``...``."""
TEMPLATE_MARK = re.compile(r"[\[\]{}|]|<[^>]+>|\.\.\.|(?:^|[\s/])[A-Z][A-Z0-9_]*'?(?:\.[a-z]+)?(?=\s|$|/)")


def code_block_commands(text: str) -> list[tuple[int, str]]:
    """(line number, command) of every ``wncs`` command in the README's code blocks."""
    lines = text.splitlines()
    out: list[tuple[int, str]] = []
    fenced, indented, prev_blank = False, False, True
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.strip().startswith("```"):
            fenced, i = not fenced, i + 1
            continue
        indented = not fenced and line.startswith("    ") and (prev_blank or indented)
        if fenced or indented:
            start, joined = i, _uncomment(line.strip())
            while i + 1 < len(lines) and (joined.endswith("\\") or (
                    joined.startswith("wncs ") and lines[i + 1].strip().startswith("["))):
                i += 1
                joined = joined.rstrip("\\").rstrip() + " " + _uncomment(lines[i].strip())
            for part in re.split(r"\s&&\s", joined):
                part = part.strip().removeprefix("$ ")
                if part.startswith("wncs "):
                    out.append((start + 1, part))
        prev_blank = not line.strip()
        i += 1
    return out


def inline_commands(text: str) -> list[tuple[int, str]]:
    """(line number, span) of every inline code span starting with ``wncs ``."""
    return [(text.count("\n", 0, m.start()) + 1, " ".join(m.group(1).split()))
            for m in re.finditer(r"(?<!`)`(wncs [^`]+)`(?!`)", text)]


def _uncomment(line: str) -> str:
    return re.sub(r"(^|\s)#.*$", "", line).rstrip()


def _parsers() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


PARSERS = _parsers()
BLOCKS = [(f"{p.relative_to(ROOT)}:{n}", c) for p in PAGES for n, c in code_block_commands(p.read_text())]
INLINE = [(f"{p.relative_to(ROOT)}:{n}", c) for p in PAGES for n, c in inline_commands(p.read_text())]


def _listed_choices(action: argparse.Action) -> list[str] | None:
    """The accepted values an option lists in its metavar (``{a,b}`` or ``a|b``) where the
    config, not argparse, checks them (None: it lists none)."""
    meta = action.metavar if isinstance(action.metavar, str) else ""
    if re.fullmatch(r"\{[\w.-]+(,[\w.-]+)+\}", meta):
        return meta[1:-1].split(",")
    if re.fullmatch(r"[\w.-]+(\|[\w.-]+)+", meta):
        return meta.split("|")
    return None


def _accepts(parser: argparse.ArgumentParser, action: argparse.Action, value: str) -> str | None:
    """None if ``action`` accepts ``value`` (type and choices), else why not."""
    listed = _listed_choices(action)
    if action.choices is None and listed is not None and value not in listed:
        return f"invalid choice {value!r} (choose from {', '.join(listed)})"
    try:
        converted = parser._get_values(action, [value]) if action.nargs not in (None, "?") else \
            parser._get_value(action, value)
        if action.nargs in (None, "?"):
            parser._check_value(action, converted)
    except (argparse.ArgumentError, TypeError, ValueError) as exc:
        return str(exc)
    return None


def check_template(command: str) -> list[str]:
    """What in a synopsis, template or fragment does not match the CLI (empty: nothing)."""
    words = shlex.split(re.sub(r"(?<=\b[A-Z])'", "", command).replace("[", " ").replace("]", " "))
    name = words[1] if len(words) > 1 else ""
    if name.startswith("-"):  # options of wncs itself
        return [f"wncs has no option {w}" for w in words[1:] if w.startswith("-") and w not in ("-h", "--help")]
    if name not in PARSERS:
        return [f"{name!r} is not a wncs command (those are {', '.join(COMMANDS)})"]
    parser = PARSERS[name]
    problems = []
    i = 2
    while i < len(words):
        word = words[i]
        i += 1
        if not word.startswith("--"):
            continue  # a positional argument or a placeholder
        flag, _, inline_value = word.partition("=")
        action = parser._option_string_actions.get(flag)
        if action is None:
            problems.append(f"wncs {name} has no option {flag}")
            continue
        if action.nargs == 0:
            continue
        if inline_value:
            value = inline_value
        elif i < len(words) and not words[i].startswith("--"):
            value, i = words[i], i + 1
        else:
            continue  # a fragment naming the option alone
        if PLACEHOLDER.match(value):
            continue
        alternatives = (value[1:-1].split(",") if value.startswith("{") and value.endswith("}")
                        else value.split("|"))
        for alt in alternatives:
            why = _accepts(parser, action, alt)
            if why is not None:
                problems.append(f"wncs {name} {flag} {alt!r}: {why}")
    return problems


def is_template(command: str) -> bool:
    return bool(TEMPLATE_MARK.search(command[len("wncs "):]))


def check_literal(command: str) -> list[str]:
    """Why ``wncs``'s parser refuses ``command`` (empty: it accepts it)."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            build = PARSERS[shlex.split(command)[1]] if len(shlex.split(command)) > 1 else None
            if build is None:
                return ["no command"]
            build.parse_args(shlex.split(command)[2:])
    except SystemExit:
        return [err.getvalue().strip().splitlines()[-1]]
    except KeyError as exc:
        return [f"not a wncs command: {exc}"]
    return []


def test_the_readme_has_commands_to_check() -> None:
    assert len(BLOCKS) >= 15 and len(INLINE) >= 30, (len(BLOCKS), len(INLINE))
    assert any(not is_template(c) for _, c in BLOCKS) and any(is_template(c) for _, c in BLOCKS)


@pytest.mark.parametrize("line,command", BLOCKS, ids=[n for n, _ in BLOCKS])
def test_code_block_command_parses(line: str, command: str) -> None:
    problems = check_template(command) if is_template(command) else check_literal(command)
    assert not problems, f"{line}: {command}\n" + "\n".join(problems)


def test_inline_commands_name_real_options_and_values() -> None:
    problems = [f"{n}: `{c}`: {p}" for n, c in INLINE for p in check_template(c)]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("command,expect", [
    ("wncs evaluate --plant cartpole --sims 2", []),
    ("wncs evaluate --no-such-flag 1", ["unrecognized arguments"]),
    ("wncs evaluate --sims two", ["invalid"]),
])
def test_the_literal_check_can_fail(command: str, expect: list[str]) -> None:
    got = check_literal(command)
    assert len(got) == len(expect) and all(e in g for e, g in zip(expect, got)), got


@pytest.mark.parametrize("command,bad", [
    ("wncs train --plant P --model {proposed,dkuc,nope} [--threads T]", "'nope'"),
    ("wncs evaluate [--clip range|fold] [--sims 100]", "'fold'"),
    ("wncs evaluate [--sim-count N]", "no option --sim-count"),
    ("wncs evaluate --plant P [--sims 1.5]", "'1.5'"),
    ("wncs simulate --plant P", "not a wncs command"),
])
def test_the_template_check_can_fail(command: str, bad: str) -> None:
    assert is_template(command)
    assert any(bad in p for p in check_template(command)), check_template(command)
