"""A user's own MJCF, with no <custom> declarations, goes through the whole pipeline
(collect, train, fit-error, evaluate) with no code change."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from wncs_apps.cli import main

# A single inverted pendulum on a hinge with a linear motor: nothing declared, so the
# documented defaults apply (identity transmission, target = qpos0 at rest, unit weights).
USER_MJCF = """
<mujoco model="my_pendulum">
  <option timestep="0.01" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="pole">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.05"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0 0 0.3" size="0.02" mass="0.2"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="hinge" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


def test_user_mjcf_collect_train_fit_evaluate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    xml = tmp_path / "my_pendulum.xml"
    xml.write_text(USER_MJCF)
    data = tmp_path / "data.npz"
    out = tmp_path / "ckpt"
    report = tmp_path / "eval.json"

    assert main(["collect", "--plant", str(xml), "--trajectories", "300", "--steps", "20",
                 "--seed", "0", "--out", str(data)]) == 0
    assert main(["train", "--plant", str(xml), "--model", "proposed", "--data", str(data),
                 "--out", str(out), "--epochs", "2", "--horizon", "5", "--no-progress"]) == 0
    assert (out / "proposed" / "model.pt").is_file()
    assert main(["fit-error", "--checkpoint", str(out / "proposed"), "--samples", "300",
                 "--max-beta", "10", "--no-progress"]) == 0
    assert (out / "proposed" / "error_model.json").is_file()
    assert main(["evaluate", "--plant", str(xml), "--methods", "proposed,oracle",
                 "--checkpoints", str(out), "--sims", "4", "--steps", "50",
                 "--json", str(report)]) == 0

    result = json.loads(report.read_text())
    assert set(result["methods"]) == {"proposed", "oracle"}
    assert result["config"]["dt"] == pytest.approx(0.02)  # the documented default control period
    for metrics in result["methods"].values():
        assert math.isfinite(metrics["total_cost"]) and metrics["total_cost"] >= 0.0
        assert 0.0 <= metrics["stabilised_fraction"] <= 1.0
    # the oracle LQR on the linearisation catches the default initial box of the upright
    assert result["methods"]["oracle"]["stabilised_fraction"] == 1.0
