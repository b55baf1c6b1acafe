"""The latent LQR's feed-forward as an evaluation setting (EvaluationConfig ``feedforward``),
and the ``clip_share`` metric that shows where the clip binds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

import torch  # noqa: E402

from wncs_apps.cli import main  # noqa: E402
from wncs_mj.control.base import FEEDFORWARDS, build_controller  # noqa: E402
from wncs_mj.errors import ConfigError  # noqa: E402
from wncs_mj.koopman import lqr  # noqa: E402
from wncs_mj.loop import EvaluationConfig, build_loop_controller  # noqa: E402
from wncs_mj.loop.metrics import clipped_steps  # noqa: E402
from wncs_mj.loop.trace import Trace  # noqa: E402
from wncs_mj.plants import load_plant  # noqa: E402


def test_one_list_of_feedforwards_validated_by_the_config() -> None:
    assert lqr.FEEDFORWARDS is FEEDFORWARDS == ("equilibrium", "plain")
    assert EvaluationConfig().feedforward == "equilibrium"
    with pytest.raises(ConfigError, match=r"feedforward='zero'.*equilibrium, plain"):
        EvaluationConfig(feedforward="zero")
    assert EvaluationConfig(feedforward="plain").to_dict()["feedforward"] == "plain"
    plant = load_plant("double_pendulum_cubic")
    with pytest.raises(ConfigError, match=r"feedforward='zero'.*equilibrium, plain"):
        build_controller("dkuc", plant, None, 10, np.random.default_rng(0), feedforward="zero")


def test_build_loop_controller_passes_the_feedforward_and_plain_differs() -> None:
    """On the cubic checkpoint w_eq != 0, so the plain form's command differs from the
    equilibrium form's by exactly -w_eq in w (DKUC: w = u, unclipped near x0)."""
    plant = load_plant("double_pendulum_cubic")
    ctl = {ff: build_loop_controller(EvaluationConfig(feedforward=ff, methods=("dkuc",)), plant, "dkuc")
           for ff in FEEDFORWARDS}
    assert ctl["equilibrium"].lqr.config.feedforward == "equilibrium"
    assert ctl["plain"].lqr.config.feedforward == "plain"
    w_eq = ctl["equilibrium"].lqr.w_eq
    assert np.linalg.norm(w_eq) > 1e-3 and np.all(ctl["plain"].lqr.w_eq == 0)
    z = torch.as_tensor(ctl["equilibrium"].lqr.z0, dtype=torch.float32)[None]
    w = {ff: c.lqr.latent_action(z)[0].double().numpy() for ff, c in ctl.items()}
    np.testing.assert_allclose(w["equilibrium"] - w["plain"], w_eq, atol=1e-6)
    x = np.repeat(plant.target_state[None], 3, axis=0)
    u = {}
    for ff, c in ctl.items():
        c.reset(x)
        u[ff] = c.plan(1)[:, 0]
    assert not np.allclose(u["equilibrium"], u["plain"])


def test_evaluate_records_the_feedforward_and_clip_share(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    rc = main(["evaluate", "--plant", "double_pendulum_cubic", "--methods", "dkuc",
               "--sims", "2", "--steps", "5", "--no-progress", "--feedforward", "plain",
               "--perfect-comms", "--json", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["config"]["feedforward"] == "plain"
    share = doc["methods"]["dkuc"]["clip_share"]
    assert 0.0 <= share <= 1.0


def test_clipped_steps_counts_steps_at_the_bound() -> None:
    tr = Trace.empty(2, 3, 1, 2)
    tr.diverged_at[:] = [-1, 2]  # simulation 1 ran steps 0 and 1 only
    tr.u_applied[:] = 0.5
    tr.u_applied[0, 0, 1] = 2.0            # at high
    tr.u_applied[0, 2, 0] = -2.0 + 1e-7    # at low within float32 rounding
    tr.u_applied[1, 1, 0] = 1.99           # inside
    tr.u_applied[1, 2, 0] = 2.0            # at the bound but not run
    got = clipped_steps(tr, (np.full(2, -2.0), np.full(2, 2.0)))
    assert got.tolist() == [[True, False, True], [False, False, False]]


def test_total_cost_judges_the_cubic_headline_under_each_feedforward() -> None:
    """The cubic's three claims are judged on the main rows and on the @plain rows, each
    sentence naming its feed-forward, both matched to the paper's claims."""
    from wncs_apps.eval.experiments import base, total_cost as tc
    from wncs_apps.eval.paper_numbers import match_verdicts

    cfg = tc.Config(evaluation=EvaluationConfig(sims=4, steps=10), plants=("double_pendulum_cubic",),
                    include_oracle=False, perfect_comms_method=None)
    assert tc.feedforward_variants(cfg) == ["plain"]
    assert tc.eval_settings(cfg, "double_pendulum_cubic", ("dkuc",), feedforward="plain")["feedforward"] == "plain"
    assert tc.eval_settings(cfg, "double_pendulum_cubic", ("dkuc",))["feedforward"] == "equilibrium"
    res = base.new_result(tc.NAME, tc.TITLE, cfg)
    p = "double_pendulum_cubic"
    for suffix, proposed_cost in (("", 5.0), ("@plain", 0.15)):
        for m in ("dkac", "dkuc", "proposed"):
            cost = proposed_cost if m == "proposed" else 4.0
            for k, v in (("total_cost", cost), ("control_cost", cost - 0.1), ("true_cost", cost),
                         ("sc_per_step", 0.1), ("bounded_fraction", 1.0 if m == "proposed" else 0.5),
                         ("stabilised_fraction", 0.5), ("total_cost_std", 0.01)):
                res.summary[f"{p}/{m}{suffix}/{k}"] = v
    tc._assess(res, cfg)
    cubic = [v for v in res.verdicts if "cubic pendulum the proposed" in v]
    assert len(cubic) == 4  # lowest total cost and on the true state, per feed-forward
    eq = [v for v in cubic if "(equilibrium feed-forward)" in v]
    plain = [v for v in cubic if "(plain feed-forward)" in v]
    assert len(eq) == len(plain) == 2
    assert eq[0].startswith("does not hold") and plain[0].startswith("holds")
    sc = [v for v in res.verdicts if v.lower().count("sc transmissions per step")]
    assert len(sc) == 2 and all(v.startswith("holds") for v in sc)
    paired, _ = match_verdicts(tc.NAME, res.verdicts)
    by_test = {c.tests[0]: vs for c, vs in paired}
    assert len(by_test["cubic pendulum the proposed"]) == 4 and len(by_test["sc transmissions per step"]) == 2


def test_sweep_grid_sweeps_the_feedforward() -> None:
    from wncs_apps.eval.sweep import expand_grid, swept_keys

    grid = {"plant": "double_pendulum_cubic", "methods": ["dkuc"], "feedforward": ["equilibrium", "plain"],
            "sims": 2, "steps": 5}
    assert [c.feedforward for c in expand_grid(grid)] == ["equilibrium", "plain"]
    assert swept_keys(grid) == ["feedforward"]
    with pytest.raises(ConfigError, match="feedforward='zero'"):
        expand_grid({**grid, "feedforward": ["zero"]})
