"""Prediction-error sampling and the fit-error command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wncs_apps.training.fit_error import fit_and_store
from wncs_mj.koopman.error_model import sample_prediction_errors, sample_x_last
from wncs_mj.control.koopman_lqr import KoopmanLQRController, load_error_model
from wncs_mj.errors import ConfigError
from wncs_mj.koopman.checkpoint import save_checkpoint
from wncs_mj.koopman.models import KoopmanConfig, KoopmanModel
from wncs_mj.plants import load_plant


class ExactController:
    """Belief rolled by MuJoCo itself: a perfect predictor (error must be 0)."""

    name = "exact"

    def __init__(self, plant, frozen: bool = False) -> None:
        self.plant, self.frozen = plant, frozen

    def reset(self, x):
        self.x = np.array(x, dtype=float)

    def observe(self, x, delivered):
        self.x[delivered] = x[delivered]
        return self.x.copy()

    def plan(self, horizon):
        n = self.x.shape[0]
        return np.broadcast_to(self.plant.holding_control, (n, horizon, self.plant.control_dim)).copy()

    def advance(self, u):
        if not self.frozen:
            self.x = self.plant.step(self.x, u)


@pytest.fixture(scope="module")
def plant():
    return load_plant("double_pendulum_tanh")


def test_perfect_predictor_has_zero_error(plant) -> None:
    x_norm, beta, err = sample_prediction_errors(ExactController(plant), plant, 90, 30, np.random.default_rng(0))
    assert x_norm.shape == beta.shape == err.shape == (4 * 29,)  # ceil(90 / 29) trajectories x 29 steps
    assert set(beta.tolist()) == set(range(2, 31))  # AoI of a belief predicted 1..29 steps
    np.testing.assert_allclose(err, 0.0, atol=1e-9)


def test_frozen_belief_error_is_the_true_displacement(plant) -> None:
    rng = np.random.default_rng(5)
    x_norm, beta, err = sample_prediction_errors(ExactController(plant, frozen=True), plant, 20, 11, rng)  # AoI 2..11
    x_last = sample_x_last(plant, np.random.default_rng(5), 2)
    u = np.broadcast_to(plant.holding_control, (2, 10, 2))
    x_true = plant.rollout(x_last, u)
    expected = np.linalg.norm(x_true[:, 1:] - x_last[:, None], axis=2).reshape(-1)
    np.testing.assert_allclose(err, expected, rtol=1e-12)
    np.testing.assert_array_equal(beta, np.tile(np.arange(2, 12), 2))
    np.testing.assert_allclose(x_norm, np.repeat(np.linalg.norm(x_last - plant.target_state, axis=1), 10))
    # unstable upright: the further ahead, the larger the displacement (per trajectory:
    # x_last now spans decades of ||x||, so one trajectory's last step may be below another's first)
    per_traj = err.reshape(2, 10)
    assert np.all(per_traj[:, -1] > per_traj[:, 0])


def test_same_seed_same_samples_and_bad_arguments(plant) -> None:
    c = ExactController(plant, frozen=True)
    a = sample_prediction_errors(c, plant, 40, 5, np.random.default_rng(1))
    b = sample_prediction_errors(c, plant, 40, 5, np.random.default_rng(1))
    for p, q in zip(a, b):
        np.testing.assert_array_equal(p, q)
    with pytest.raises(ConfigError, match="samples"):
        sample_prediction_errors(c, plant, 0, 5, np.random.default_rng(1))
    with pytest.raises(ConfigError, match="max_beta"):
        sample_prediction_errors(c, plant, 10, 0, np.random.default_rng(1))
    with pytest.raises(ConfigError, match="Generator"):
        sample_prediction_errors(c, plant, 10, 5, 0)


def test_fit_and_store_writes_a_loadable_error_model(plant, tmp_path) -> None:
    m = KoopmanModel(KoopmanConfig("dkuc", 4, 2, latent_dim=2, hidden=(8,)), seed=0)
    save_checkpoint(tmp_path, m, {"plant": plant.name, "plant_sha256": plant.file_sha256})
    ctrl = KoopmanLQRController.from_checkpoint(tmp_path, plant, nc=5, require_error_model=False)
    em = fit_and_store(tmp_path, plant, ctrl, 600, 30, seed=0, progress=False)
    assert em.degree in (1, 2, 3)
    stored = json.loads((tmp_path / "error_model.json").read_text())
    assert stored["samples_finite"] <= 21 * 29 and stored["max_beta"] == 30  # ceil(600 / 29) trajectories
    assert (tmp_path / "error_fit.png").stat().st_size > 1000
    loaded = load_error_model(tmp_path)
    r, b = np.array([0.01, 0.05]), np.array([5.0, 20.0])
    np.testing.assert_allclose(loaded.predict(r, b), em.predict(r, b))
    ctrl2 = KoopmanLQRController.from_checkpoint(tmp_path, plant, nc=5)
    assert ctrl2.error_model.degree == em.degree


def test_a_checkpoint_finds_its_own_file_before_a_registered_plant_of_the_same_name() -> None:
    """dm_control's ``cartpole.xml`` shares the shipped cartpole's name: the identity decides."""
    import dm_control

    from wncs_apps.training.fit_error import plant_of_checkpoint

    xml = Path(dm_control.__file__).parent / "suite" / "cartpole.xml"
    outside = load_plant(str(xml))
    assert outside.name == "cartpole"
    meta = {"plant": "cartpole", "plant_xml": str(xml), "plant_sha256": outside.file_sha256}
    assert plant_of_checkpoint(meta).file_sha256 == outside.file_sha256
    shipped = load_plant("cartpole")
    moved = {"plant": "cartpole", "plant_xml": "/elsewhere/models/cartpole.xml",
             "plant_sha256": shipped.file_sha256}  # a shipped checkpoint from another machine
    assert plant_of_checkpoint(moved).file_sha256 == shipped.file_sha256


def test_fit_error_records_the_loop_settings_and_the_loop_names_a_mismatch(tmp_path) -> None:
    """The fit samples E under the controller's own plans, so it is fitted under a clip and
    a decode (default: the loop's); the evaluation names the settings that differ, and a
    clip whose bounds coincide on the plant (tanh: monotone = range) is no difference."""
    import argparse

    from wncs_mj.notices import error_model_mismatches, error_model_mismatch_line
    from wncs_apps.training import fit_error
    from wncs_mj.control.koopman_lqr import LEGACY_ERROR_MODEL_SETTINGS, error_model_settings
    from wncs_mj.loop import EvaluationConfig

    parser = argparse.ArgumentParser()
    fit_error.add_arguments(parser)
    for name in ("double_pendulum_cubic", "double_pendulum_tanh"):
        plant = load_plant(name)
        root = tmp_path / name
        m = KoopmanModel(KoopmanConfig("dkuc", plant.state_dim, plant.control_dim, latent_dim=2, hidden=(8,)), seed=0)
        save_checkpoint(root / "dkuc", m, {"plant": plant.name, "plant_sha256": plant.file_sha256,
                                           "model_kind": "dkuc"})
        args = parser.parse_args(["--checkpoint", str(root / "dkuc"), "--samples", "580", "--no-progress",
                                  "--plant", name])
        assert args.clip == EvaluationConfig.clip == "range"
        assert fit_error.run(args) == 0
        stored = json.loads((root / "dkuc" / "error_model.json").read_text())
        assert stored["controller_settings"] == {"clip": "range", "decode": "network",
                                                 "feedforward": "equilibrium", "nc": 10}
        assert error_model_settings(root / "dkuc") == {"clip": "range", "decode": "network",
                                                       "feedforward": "equilibrium"}
        config = EvaluationConfig(plant=name, methods=("dkuc",), checkpoints=str(root), clip="range")
        assert error_model_mismatches(config.methods, root, plant, config) == {}
        monotone = EvaluationConfig(plant=name, methods=("dkuc",), checkpoints=str(root), clip="monotone")
        found = error_model_mismatches(monotone.methods, root, plant, monotone)
        if name == "double_pendulum_cubic":  # [-1, 1] against [-2, 2]
            assert found["dkuc"]["fitted_under"] == {"clip": "range"}
            assert found["dkuc"]["evaluated_under"] == {"clip": "monotone"}
            line = error_model_mismatch_line("dkuc", found["dkuc"])
            assert "fitted under --clip range, evaluated under --clip monotone" in line
            assert line.endswith(f"wncs fit-error --checkpoint {root / 'dkuc'} --clip monotone`")
        else:  # tanh is monotone over its whole range
            assert found == {}
    del stored["controller_settings"]  # a file from before the option: fitted on the monotone branch
    (root / "dkuc" / "error_model.json").write_text(json.dumps(stored))
    assert error_model_settings(root / "dkuc") == LEGACY_ERROR_MODEL_SETTINGS


def test_checkpoints_record_repository_relative_plant_paths() -> None:
    """A checkpoint of a shipped plant records ``models/<plant>.xml`` (no machine's absolute
    path), and the fit finds that file from the record."""
    import json

    from wncs_apps.training.fit_error import plant_of_checkpoint
    from wncs_apps.training.train import repo_relative
    from wncs_mj import CHECKPOINTS_DIR, MODELS_DIR

    assert repo_relative(MODELS_DIR / "cartpole.xml") == "models/cartpole.xml"
    assert repo_relative("/elsewhere/p.xml") == "/elsewhere/p.xml" and repo_relative("") == ""
    for meta_path in sorted(CHECKPOINTS_DIR.glob("**/meta.json")):
        xml = json.loads(meta_path.read_text())["plant_xml"]
        assert xml.startswith("models/"), (meta_path, xml)
    meta = json.loads((CHECKPOINTS_DIR / "nonaffine_map" / "u3" / "dkac" / "meta.json").read_text())
    assert plant_of_checkpoint(meta).xml_path == MODELS_DIR / "nonaffine_map" / "double_pendulum_cubic_u3.xml"
