"""Bad input to the plant layer and `wncs collect` / `wncs plants`: one-line error naming
the value and what is accepted, exit status 2, no output file left behind."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from wncs_apps.cli import main
from wncs_mj.errors import PlantError
from wncs_mj.plants import load_plant

GOOD_BODY = """
  <worldbody>
    <body name="arm"><joint name="q" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="1"/></body>
  </worldbody>
"""
ACTUATOR = '<actuator><motor name="tau" joint="q" ctrlrange="-10 10"/></actuator>'


def _mjcf(tmp_path: Path, custom: str = "", actuator: str = ACTUATOR, body: str = GOOD_BODY,
          name: str = "user.xml") -> Path:
    path = tmp_path / name
    path.write_text(f'<mujoco model="user"><custom>{custom}</custom>{body}{actuator}</mujoco>'
                    if custom else f'<mujoco model="user">{body}{actuator}</mujoco>')
    return path


CASES = {
    "malformed": (lambda t: _write(t, "<mujoco><worldbody><body></mujoco>"), "cannot load MJCF"),
    "no_actuators": (lambda t: _mjcf(t, actuator=""), "has no actuators"),
    "unknown_transmission": (lambda t: _mjcf(t, '<text name="transmission" data="sigmoid"/>'),
                             "unknown transmission 'sigmoid': use one of cubic, identity, tanh"),
    "target_length": (lambda t: _mjcf(t, '<numeric name="target_state" data="0 0 0"/>'),
                      "target_state.*has 3 values: declare 2"),
    "weights_length": (lambda t: _mjcf(t, '<numeric name="state_weights" data="1 1 1"/>'),
                       "state_weights.*has 3 values: declare 2 \\(diagonal\\) or 4"),
    "control_weights_length": (
        lambda t: _mjcf(t, '<numeric name="control_weights" data="1 1"/>'),
        "control_weights.*has 2 values: declare 1 \\(diagonal\\) or 1"),
    "unholdable_target": (
        lambda t: _mjcf(t, '<numeric name="target_state" data="1.0 0"/>'
                           '<text name="transmission" data="tanh"/>'),
        "holding the target needs force command"),
    "missing_file": (lambda t: t / "nope.xml", "does not exist"),
    "nan_mass": (lambda t: _mjcf(t, body=GOOD_BODY.replace('mass="1"', 'mass="nan"')),
                 "<geom> has mass='nan': declare finite numbers"),
    "zero_timestep": (lambda t: _mjcf(t, body='<option timestep="0"/>' + GOOD_BODY),
                      'timestep="0".*declare a finite timestep'),
    "infinite_gear": (lambda t: _mjcf(t, actuator=ACTUATOR.replace('ctrlrange', 'gear="inf" ctrlrange')),
                      "actuator 'tau' has gear"),
    "bound_inside_box": (
        lambda t: _mjcf(t, '<numeric name="initial_state_low" data="-0.5 -0.1"/>'
                           '<numeric name="initial_state_high" data="0.5 0.1"/>'
                           '<numeric name="divergence_bound" data="0.3 5"/>'),
        "divergence_bound lies inside the initial-state box at q \\(box reaches 0.5, bound 0.3\\)"),
}


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.xml"
    path.write_text(text)
    return path


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("wncs ") and "error:" in err
    return err


@pytest.mark.parametrize("case", list(CASES))
def test_bad_plant_file(case, tmp_path, capsys):
    make, pattern = CASES[case]
    xml = make(tmp_path)
    out = tmp_path / "out.npz"
    rc = main(["collect", "--plant", str(xml), "--trajectories", "4", "--steps", "3",
               "--out", str(out), "--no-progress"])
    assert rc == 2
    err = _one_line_error(capsys)
    # One style: what is wrong, then (after ": ") what would work.
    assert str(xml.name) in err and re.search(r": (use|declare|give|widen) ", err), err
    assert re.search(pattern, err), err
    assert not out.exists()
    with pytest.raises(PlantError):
        load_plant(xml)
    rc = main(["plants", "--plant", str(xml)])
    assert rc == 2
    _one_line_error(capsys)


def test_unknown_registered_name(capsys, tmp_path):
    rc = main(["collect", "--plant", "triple_pendulum", "--out", str(tmp_path / "o.npz")])
    assert rc == 2
    err = _one_line_error(capsys)
    assert "'triple_pendulum'" in err and "double_pendulum_tanh" in err and "cartpole" in err


@pytest.mark.parametrize("flag,value", [("--trajectories", "0"), ("--trajectories", "-3"),
                                        ("--steps", "0"), ("--seed", "-1"), ("--threads", "0")])
def test_non_positive_counts(flag, value, tmp_path, capsys):
    out = tmp_path / "o.npz"
    rc = main(["collect", "--plant", "cartpole", flag, value, "--out", str(out),
               "--no-progress"])
    assert rc == 2
    err = _one_line_error(capsys)
    assert value in err and "accepted an integer" in err
    assert not out.exists()


@pytest.mark.parametrize("where", ["missing_dir", "is_dir", "parent_is_file", "suffix"])
def test_unwritable_output(where, tmp_path, capsys):
    target = {"missing_dir": tmp_path / "no" / "such" / "o.npz",
              "is_dir": tmp_path / "folder.npz",
              "parent_is_file": tmp_path / "file.txt" / "o.npz",
              "suffix": tmp_path / "o.csv"}[where]
    (tmp_path / "folder.npz").mkdir()
    (tmp_path / "file.txt").write_text("x")
    before = sorted(p.name for p in tmp_path.iterdir())
    rc = main(["collect", "--plant", "cartpole", "--trajectories", "4", "--steps", "3",
               "--out", str(target), "--no-progress"])
    assert rc == 2
    err = _one_line_error(capsys)
    assert str(target) in err and "accepted" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_no_survivors_leaves_no_file(tmp_path, capsys):
    out = tmp_path / "o.npz"
    rc = main(["collect", "--plant", "double_pendulum_tanh", "--trajectories", "5",
               "--steps", "400", "--out", str(out), "--no-progress"])
    assert rc == 2
    assert "would work: --steps" in _one_line_error(capsys)
    assert not out.exists()


def test_describe_of_a_folder_or_a_nan_file_is_one_line(tmp_path: Path, capfd) -> None:
    """``plants --describe`` shows a refused plant's layout, but not by asking MuJoCo to
    load a folder ("File size over 2GB") or a file with NaN (its own warning) first."""
    folder = tmp_path / "plant.xml"
    folder.mkdir()
    nan = _mjcf(tmp_path, body=GOOD_BODY.replace('mass="1"', 'mass="nan"'), name="nan.xml")
    for target, needle in ((folder, "is a folder"), (nan, "mass='nan'")):
        assert main(["plants", "--describe", str(target)]) == 2
        out, err = capfd.readouterr()
        assert out == "" and len(err.strip().splitlines()) == 1 and needle in err, (out, err)


def test_a_body_named_nan_is_a_name_not_a_number(tmp_path: Path) -> None:
    path = _mjcf(tmp_path, body=GOOD_BODY.replace('name="arm"', 'name="nan"'))
    assert load_plant(path).state_dim == 2
