"""The closed loop drives the learned-controller path (untrained checkpoints, tiny nets)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from wncs_mj.koopman.checkpoint import ERROR_MODEL_FILE, save_checkpoint  # noqa: E402
from wncs_mj.koopman.error_model import PredictionErrorModel  # noqa: E402
from wncs_mj.koopman.models import KoopmanConfig, build_model  # noqa: E402
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation  # noqa: E402
from wncs_mj.plants import load_plant  # noqa: E402


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> Path:
    plant = load_plant("double_pendulum_tanh")
    root = tmp_path_factory.mktemp("ckpt")
    for kind in ("proposed", "dkuc", "dkac"):
        model = build_model(KoopmanConfig(kind=kind, state_dim=4, control_dim=2, latent_dim=4, hidden=(16,)), seed=1)
        save_checkpoint(root / kind, model, {"plant": plant.name, "plant_sha256": plant.file_sha256})
        em = PredictionErrorModel(degree=1, coefficients=(0.5, 0.02))
        (root / kind / ERROR_MODEL_FILE).write_text(json.dumps(em.to_dict()))
    return root


def test_learned_methods_run_and_their_belief_is_the_delivered_state(checkpoints: Path) -> None:
    cfg = EvaluationConfig(plant="double_pendulum_tanh", methods=("proposed", "dkuc", "dkac"),
                           checkpoints=checkpoints, sims=4, steps=40)
    res = run_evaluation(prepare_evaluation(cfg), progress=False)
    assert set(res.metrics) == {"proposed", "dkuc", "dkac"}
    for m, tr in res.traces.items():
        ran = tr.ran_mask()
        d = tr.sc_delivered & ran
        assert d.any(), m
        # the state is part of z for every model kind: decode(encode(x)) = x (float32)
        np.testing.assert_allclose(tr.x_tilde[d], tr.x_true[:, :-1][d], atol=1e-5, err_msg=m)
        # the scheduler saw E_hat(||x_last - x0||, beta_{t-1} + 1) of the checkpoint's model
        x_last = tr.x_true[:, 0].copy()
        beta_prev = np.ones(cfg.sims)
        for t in range(cfg.steps):
            expect = 0.5 * np.linalg.norm(x_last, axis=1) + 0.02 * (beta_prev + 1)
            r = ran[:, t]
            np.testing.assert_allclose(tr.error_estimate[r, t], expect[r], rtol=1e-12, err_msg=m)
            x_last = np.where(d[:, t, None], tr.x_true[:, t], x_last)
            beta_prev = np.where(r, tr.aoi[:, t], beta_prev)
        assert res.checkpoint_hashes[m] not in ("", "unknown")
        assert res.checkpoint_hashes[m] == json.loads((checkpoints / m / "meta.json").read_text())["model_sha256"]
