"""wncs evaluate's flags come from EvaluationConfig's fields and their docstring entries."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import pytest

from wncs_apps.eval.evaluate import add_arguments, config_from_args
from wncs_mj.config_args import add_dataclass_arguments, dataclass_from_args, field_docs
from wncs_mj.loop import EvaluationConfig


@dataclass(frozen=True)
class _Cfg:
    """A config.

    Attributes:
        mode: which mode, one of a|b.
        box: initial box half-widths,
            comma-separated.
        out: where to write; None: nowhere.
        fast: go fast.
    """

    mode: str = "a"
    box: tuple[float, ...] = (0.1, 0.2)
    out: Path | None = None
    fast: bool = False


def test_every_evaluation_field_is_a_flag_with_its_doc() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    docs = field_docs(EvaluationConfig)
    by_dest = {a.dest: a for a in parser._actions}
    for f in dataclasses.fields(EvaluationConfig):
        assert f.name in by_dest, f.name
        assert by_dest[f.name].help.startswith(docs[f.name].replace("%", "%%")[:20])
    assert by_dest["lam"].option_strings == ["--lambda"]
    assert by_dest["snr_db"].option_strings == ["--snr-db"]
    args = parser.parse_args(["--plant", "cartpole"])
    assert config_from_args(args) == EvaluationConfig(plant="cartpole")


def test_a_new_field_needs_only_its_doc() -> None:
    parser = argparse.ArgumentParser()
    add_dataclass_arguments(parser, _Cfg)
    args = parser.parse_args(["--mode", "b", "--box", "1,2.5", "--fast"])
    assert dataclass_from_args(_Cfg, args) == _Cfg(mode="b", box=(1.0, 2.5), out=None, fast=True)
    assert dataclass_from_args(_Cfg, parser.parse_args([])) == _Cfg()
    assert field_docs(_Cfg)["box"] == "initial box half-widths, comma-separated."


def test_a_field_without_doc_is_refused() -> None:
    @dataclass(frozen=True)
    class Bad:
        """No attributes section."""

        x: int = 1

    with pytest.raises(TypeError, match="x"):
        add_dataclass_arguments(argparse.ArgumentParser(), Bad)
