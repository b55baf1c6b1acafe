"""A frozen config dataclass as command-line flags: each field spelled once, in the class.

As cleanrl's ``Args`` is the command line, :func:`add_dataclass_arguments` registers one
flag per ``dataclasses.fields(cls)`` entry, its help the field's entry in the class
docstring's ``Attributes:`` section (the single source of a field's documentation:
:func:`field_docs`), its default the field's default. A new field with its docstring
entry is a new flag; nothing else to edit. :func:`dataclass_from_args` builds the
(validated) config back from the parsed namespace.

Flag for field ``name``: ``--name`` with ``_`` as ``-`` (``snr_db`` -> ``--snr-db``), or
the caller's ``flags`` override (``lam`` -> ``--lambda``, a Python keyword). Types: int,
float, str, Path, ``X | None`` (type X, default None), ``Literal[...]`` (its values'
type), ``tuple[X, ...]`` (comma-separated X), bool (``store_true`` when the default is
False, ``--x/--no-x`` otherwise). Any other field type is a TypeError when the parser is
built, so an unsupported field is found at once, not when a user runs it.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
import sys
import types
import typing
from pathlib import Path
from typing import Any, Callable, Mapping

_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")
_FIELD = re.compile(r"^(\w+):\s*(.*)$")


def _raw_field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring entry as written (continuation lines joined, markup kept).

    Raises:
        TypeError: a dataclass field has no entry there.
    """
    lines = (inspect.getdoc(cls) or "").splitlines()
    docs: dict[str, list[str]] = {}
    inside, current = False, None
    for line in lines:
        if line.strip() == "Attributes:":
            inside = True
            continue
        if not inside:
            continue
        if line and not line.startswith(" "):
            break  # the next section
        text = line.strip()
        if not text:
            continue
        m = _FIELD.match(text) if line.startswith("    ") and not line.startswith("     ") else None
        if m:
            current = m.group(1)
            docs[current] = [m.group(2)]
        elif current is not None:
            docs[current].append(text)
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in docs]
    if missing:
        raise TypeError(f"{cls.__name__}: fields {missing} have no entry in its docstring's Attributes section")
    return {name: " ".join(parts) for name, parts in docs.items()}


def _role_values(cls: type, target: str) -> tuple[str, ...] | None:
    """The tuple of strings a Sphinx role's ``target`` names in ``cls``'s module, if it is one."""
    module = sys.modules.get(cls.__module__)
    value = getattr(module, target, None) if "." not in target else None
    if isinstance(value, tuple) and value and all(isinstance(v, str) for v in value):
        return value
    return None


def field_docs(cls: type) -> dict[str, str]:
    """Each field's documentation from ``cls``'s docstring ``Attributes:`` section, one
    line (continuation lines joined, literals as plain text, a Sphinx role naming a
    tuple of strings in ``cls``'s module as its values ``a|b|c``, any other as its name).

    Raises:
        TypeError: a dataclass field has no entry there.
    """
    def role(m: re.Match[str]) -> str:
        # :data:`METHODS` -> its values when it is a tuple of strings, else the short name
        values = _role_values(cls, m.group(1))
        return "|".join(values) if values else m.group(1).rsplit(".", 1)[-1]

    return {name: _ROLE.sub(role, text).replace("``", "")
            for name, text in _raw_field_docs(cls).items()}


def field_choices(cls: type) -> dict[str, tuple[str, ...]]:
    """field name -> its accepted values, for each field whose docstring entry names a
    tuple of strings by a Sphinx role (``one of :data:`ACTUATOR_POLICIES```)."""
    out: dict[str, tuple[str, ...]] = {}
    for name, text in _raw_field_docs(cls).items():
        for m in _ROLE.finditer(text):
            values = _role_values(cls, m.group(1))
            if values:
                out[name] = values
                break
    return out


def _default_phrase(help_text: str, default: Any, shown: str = "%(default)s") -> str:
    """``help_text`` with its default stated once: unchanged where it already says one
    (it has the word "default"); a ``None`` default's "None: X" / "None means X" as
    "default: X" (a command line cannot spell None); else " (default SHOWN)" appended."""
    if default is None:
        return re.sub(r"\bNone(?: means|:) ", "default: ", help_text)
    if re.search(r"\bdefault\b", help_text, flags=re.IGNORECASE):
        return help_text
    return f"{help_text} (default {shown})"


def _comma_tuple(item: Callable[[str], Any]) -> Callable[[str], tuple[Any, ...]]:
    def parse(text: str) -> tuple[Any, ...]:
        return tuple(item(p.strip()) for p in str(text).split(",") if p.strip())

    parse.__name__ = f"comma-separated {getattr(item, '__name__', 'value')}"
    return parse


def _scalar(tp: Any, where: str) -> Callable[[str], Any]:
    if typing.get_origin(tp) is typing.Literal:
        return type(typing.get_args(tp)[0])
    if tp in (int, float, str, Path):
        return tp
    raise TypeError(f"{where}: no command-line form for type {tp!r}")


def add_dataclass_arguments(parser: argparse.ArgumentParser, cls: type,
                            flags: Mapping[str, str] | None = None,
                            required: tuple[str, ...] = (),
                            metavars: Mapping[str, str] | None = None,
                            tell_given: tuple[str, ...] = (),
                            skip: tuple[str, ...] = ()) -> None:
    """Register one flag per field of the dataclass ``cls`` on ``parser`` (dest = field name).

    Args:
        flags: field name -> flag, where ``--name-with-dashes`` does not fit.
        required: fields the command line must give (their default is not used).
        metavars: field name -> metavar shown in the usage.
        tell_given: fields whose flag, when not given, leaves no attribute in the
            namespace (``argparse.SUPPRESS``), so that a caller can tell a given flag
            from the default; :func:`dataclass_from_args` uses the field's default.
        skip: fields the caller registers its own flags for (e.g. a repeatable one).
    """
    flags, metavars = dict(flags or {}), dict(metavars or {})
    docs = field_docs(cls)
    choices = field_choices(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        flag = flags.get(f.name, "--" + f.name.replace("_", "-"))
        help_text = docs[f.name].replace("%", "%%")
        tp = hints[f.name]
        where = f"{cls.__name__}.{f.name}"
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)  # type: ignore[misc]
        kwargs: dict[str, Any] = {"dest": f.name}
        if tp is bool:
            if default:
                kwargs.update(action=argparse.BooleanOptionalAction, default=True,
                              help=_default_phrase(help_text, default))
            else:
                kwargs.update(action="store_true", help=help_text)
            parser.add_argument(flag, **kwargs)
            continue
        args = typing.get_args(tp)
        if typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args:
            rest = [a for a in args if a is not type(None)]
            if len(rest) != 1:
                raise TypeError(f"{where}: no command-line form for type {tp!r}")
            tp = rest[0]
            args = typing.get_args(tp)
        if typing.get_origin(tp) is tuple:
            if len(args) != 2 or args[1] is not Ellipsis:
                raise TypeError(f"{where}: no command-line form for type {tp!r} (accepted tuple[X, ...])")
            kwargs["type"] = _comma_tuple(_scalar(args[0], where))
            if isinstance(default, tuple):
                default = ",".join(map(str, default))  # parsed by ``type`` like a given value
        else:
            kwargs["type"] = _scalar(tp, where)
        if f.name in required:
            kwargs.update(required=True, help=help_text)
        elif f.name in tell_given:
            kwargs.update(default=argparse.SUPPRESS,
                          help=_default_phrase(help_text, default, str(default).replace("%", "%%")))
        else:
            kwargs.update(default=default, help=_default_phrase(help_text, default))
        if f.name in metavars:
            kwargs["metavar"] = metavars[f.name]
        elif f.name in choices:
            # the accepted values in the usage, as argparse shows ``choices`` (the config
            # itself validates them, so a bad one is still its one-line error)
            listed = "{" + ",".join(choices[f.name]) + "}"
            kwargs["metavar"] = listed + "[,...]" if typing.get_origin(tp) is tuple else listed
        parser.add_argument(flag, **kwargs)


def dataclass_from_args(cls: type, args: argparse.Namespace) -> Any:
    """``cls(**{field: args.<field>})``: the config the parsed flags describe (its
    ``__post_init__`` validates it); a field absent from ``args`` (``tell_given`` of
    :func:`add_dataclass_arguments`, flag not given) keeps the class default."""
    return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if hasattr(args, f.name)})
