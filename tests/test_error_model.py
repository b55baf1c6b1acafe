"""Polynomial prediction-error model: recovers known polynomials, picks their degree."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from pathlib import Path

from wncs_mj.control.koopman_lqr import load_error_model
from wncs_mj.koopman.error_model import (
    ErrorSamplingConfig,
    PredictionErrorModel,
    fit_error_model,
    polynomial_exponents,
    polynomial_features,
    relative_weights,
    sample_x_last,
)
from wncs_mj.plants import load_plant

ROOT = Path(__file__).resolve().parents[1] / "checkpoints"
SHIPPED = sorted(p.parent for p in ROOT.glob("*/*/error_model.json"))


def sample(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(0.0, 3.0, n), rng.integers(1, 31, n).astype(float)


def test_degree2_features_are_the_papers() -> None:
    m = PredictionErrorModel(2, (1.0, 2.0, 3.0, 4.0, 5.0))
    f = m.features(np.array([2.0]), np.array([3.0]))
    np.testing.assert_array_equal(f, [[2.0, 3.0, 4.0, 9.0, 6.0]])
    assert len(polynomial_exponents(1)) == 2 and len(polynomial_exponents(3)) == 9
    assert m.predict(np.array([2.0]), np.array([3.0]))[0] == pytest.approx(2 + 6 + 12 + 36 + 30)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_recovers_known_polynomial_and_degree(degree: int) -> None:
    rng = np.random.default_rng(degree)
    n_f = len(polynomial_exponents(degree))
    true = rng.uniform(0.2, 1.0, n_f) / np.array([30.0 ** sum(e) for e in polynomial_exponents(degree)])
    true_model = PredictionErrorModel(degree, tuple(true))
    r, b = sample(rng, 20_000)
    clean = true_model.features(r, b) @ true
    noise_sd = 1e-4 * clean.std()
    err = clean + noise_sd * rng.standard_normal(r.size)
    fit = fit_error_model(r, b, err, degrees=(1, 2, 3), rng=np.random.default_rng(0))
    assert fit.degree == degree
    np.testing.assert_allclose(fit.coefficients, true, rtol=0.05, atol=1e-4 * true.max())
    assert fit.holdout_r2[degree] > 0.999
    assert fit.holdout_rmse[degree] == pytest.approx(noise_sd, rel=0.1)
    assert set(fit.holdout_rmse) == {1, 2, 3}
    if degree > 1:
        assert fit.holdout_rmse[degree - 1] > 2 * fit.holdout_rmse[degree]


def test_same_seed_same_fit_and_round_trip() -> None:
    rng = np.random.default_rng(9)
    r, b = sample(rng, 2000)
    err = 0.01 * r * b + 0.001 * b**2 + 0.01 * rng.standard_normal(r.size)
    f1 = fit_error_model(r, b, err, rng=np.random.default_rng(1))
    f2 = fit_error_model(r, b, err, rng=np.random.default_rng(1))
    assert f1 == f2
    back = PredictionErrorModel.from_dict(json.loads(json.dumps(f1.to_dict())))
    assert back == f1
    np.testing.assert_array_equal(back.predict(r, b), f1.predict(r, b))


def test_predictions_never_nan() -> None:
    m = PredictionErrorModel(2, (1.0, -1.0, -1.0, 1.0, 0.5))
    r = np.array([0.0, 1.0, np.nan, np.inf, 1e200, 1e300, 2.0])
    b = np.array([1.0, 1e300, 1.0, 5.0, 1e200, 1.0, np.inf])
    out = m.predict(r, b)
    assert not np.any(np.isnan(out)) and np.all(out >= 0)
    assert np.isinf(out[2]) and np.isinf(out[3]) and np.isinf(out[6])
    # clipped at zero where the polynomial is negative
    assert m.predict(np.array([3.0]), np.array([1.0]))[0] == 0.0


def test_rejects_bad_input() -> None:
    with pytest.raises(ConfigError, match="degree"):
        PredictionErrorModel(4, (1.0,))
    with pytest.raises(ConfigError, match="coefficients"):
        PredictionErrorModel(2, (1.0, 2.0))
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="finite"):
        fit_error_model(np.array([1.0, np.nan] * 10), np.ones(20), np.ones(20), rng=rng)
    with pytest.raises(ConfigError, match="rng"):
        fit_error_model(np.ones(20), np.ones(20), np.ones(20), rng=None)
    with pytest.raises(ConfigError, match="degrees"):
        fit_error_model(np.ones(20), np.ones(20), np.ones(20), degrees=(5,), rng=rng)
    with pytest.raises(ConfigError, match="kind"):
        PredictionErrorModel.from_dict({"degree": 2})


def test_recovers_known_monotone_polynomial_with_negative_terms() -> None:
    # E = 0.5 r - 0.1 r^2 + 0.01 b + 0.002 r b: dE/dr = 0.5 - 0.2 r + 0.002 b > 0 and
    # dE/db > 0 on [0, 1] x [1, 30], so the monotonicity constraints are inactive at the truth
    rng = np.random.default_rng(3)
    true = np.array([0.5, 0.01, -0.1, 0.0, 0.002])
    r = np.exp(rng.uniform(np.log(1e-3), 0.0, 20_000))
    b = rng.integers(2, 31, r.size).astype(float)
    clean = polynomial_features(r, b, 2) @ true
    err = clean * (1.0 + 1e-4 * rng.standard_normal(r.size))
    for weighting in ("relative", "plain"):
        fit = fit_error_model(r, b, err, degrees=(2,), rng=np.random.default_rng(0), weighting=weighting)
        np.testing.assert_allclose(fit.coefficients, true, atol=2e-4)
        assert fit.x_norm_range == (0.0, float(r.max())) and fit.beta_range == (1.0, 30.0)


def test_fit_is_monotone_where_least_squares_is_not() -> None:
    # data that fall with r beyond r = 0.5 and with b beyond b = 15
    rng = np.random.default_rng(4)
    r = rng.uniform(0.0, 1.0, 5000)
    b = rng.integers(1, 31, r.size).astype(float)
    err = r * (1.0 - r) + 0.01 * b * (30.0 - b) / 30.0 + 0.01 * rng.standard_normal(r.size)
    plain, *_ = np.linalg.lstsq(polynomial_features(r, b, 2), err, rcond=None)
    assert np.any(np.diff(PredictionErrorModel(2, tuple(plain)).predict(np.linspace(0, 1, 50), 5.0)) < 0)
    fit = fit_error_model(r, b, err, degrees=(2, 3), rng=np.random.default_rng(0))
    _assert_monotone(fit, 2.0)


def test_beyond_the_range_the_edge_value_is_carried() -> None:
    m = PredictionErrorModel(1, (1.0, 0.1), x_norm_range=(0.0, 2.0), beta_range=(1.0, 30.0))
    assert m.predict(5.0, 40.0) == m.predict(2.0, 30.0) == pytest.approx(2.0 + 3.0)
    back = PredictionErrorModel.from_dict(json.loads(json.dumps(m.to_dict())))
    assert back == m
    with pytest.raises(ConfigError, match="x_norm_range"):
        PredictionErrorModel(1, (1.0, 0.1), x_norm_range=(2.0, 1.0))


def test_sampling_rule_reaches_the_divergence_bound_and_the_target() -> None:
    plant = load_plant("double_pendulum_tanh")
    x = sample_x_last(plant, np.random.default_rng(0), 4000, ErrorSamplingConfig(box_share=0.5, scale_min=1e-4))
    rel = np.max(np.abs(x - plant.target_state) / plant.divergence_bound, axis=1)
    assert np.all(rel <= 1.0 + 1e-12) and rel.max() > 0.95
    in_box = np.all((x >= plant.initial_state_low) & (x <= plant.initial_state_high), axis=1)
    assert 0.5 <= in_box.mean() < 0.9  # the box half, plus far samples whose scale lands inside
    far = np.linalg.norm(x - plant.target_state, axis=1)
    decades = np.histogram(np.log10(far[rel > 0]), bins=[-5, -4, -3, -2, -1, 0, 1])[0]
    assert np.all(decades[1:4] > 100)  # every decade from 1e-4 to 1e-1 is sampled
    with pytest.raises(ConfigError, match="box_share"):
        ErrorSamplingConfig(box_share=1.5)
    with pytest.raises(ConfigError, match="scale_min"):
        ErrorSamplingConfig(scale_min=0.0)


def test_relative_weights_equalise_bins() -> None:
    r = np.concatenate([np.full(50, 0.01), np.full(50, 1.0)])
    e = np.concatenate([np.full(50, 0.001), np.full(50, 1.0)])
    w = relative_weights(r, e, bins=2)
    assert np.mean(w) == pytest.approx(1.0)
    assert np.sum(w[:50] * e[:50] ** 2) == pytest.approx(np.sum(w[50:] * e[50:] ** 2))


def _assert_monotone(model: PredictionErrorModel, factor: float) -> None:
    """Non-decreasing in r and beta on a fine grid out to ``factor`` times the fitted range."""
    r_hi, b_hi = model.x_norm_range[1], model.beta_range[1]
    r = np.unique(np.concatenate([np.linspace(0, factor * r_hi, 400), np.geomspace(1e-6, factor * r_hi, 400)]))
    b = np.linspace(1.0, factor * b_hi, 240)
    rr, bb = np.meshgrid(r, b, indexing="ij")
    e = model.predict(rr.reshape(-1), bb.reshape(-1)).reshape(rr.shape)
    scale = float(np.max(e))
    assert np.all(np.isfinite(e))
    # the fit makes the gradient >= 0 on the whole fitted rectangle (curvature margin); slack for the solver
    assert np.all(np.diff(e, axis=0) >= -1e-9 * scale), "falls with ||x||"
    assert np.all(np.diff(e, axis=1) >= -1e-9 * scale), "falls with beta"
    inside = (r <= r_hi)[:, None] & (b <= b_hi)[None]
    # never 0 beyond the range where it was positive inside: beyond, it is >= the edge value
    beyond = ~inside
    pos_inside_r = (e * inside).max(axis=0) > 0  # per beta
    assert np.all(e[beyond & pos_inside_r[None]] > 0)


@pytest.mark.parametrize("directory", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_error_models_are_monotone(directory: Path) -> None:
    model = load_error_model(directory)
    assert model.x_norm_range is not None and model.beta_range is not None
    assert model.x_norm_range[1] > 0.4 and model.beta_range[1] >= 30  # sampled out to the bound
    _assert_monotone(model, 2.0)


def test_nine_error_models_are_shipped() -> None:
    assert len(SHIPPED) == 9


def test_r2_score_is_against_the_best_constant_under_the_weights() -> None:
    from wncs_mj.koopman.error_model import r2_score

    rng = np.random.default_rng(3)
    y, w = rng.uniform(0, 1, 200), rng.uniform(0.1, 5, 200)
    best_const = np.sum(w * y) / np.sum(w)
    assert r2_score(np.full(200, best_const) - y, y, w) == pytest.approx(0.0, abs=1e-12)
    assert r2_score(np.full(200, best_const + 0.1) - y, y, w) < 0.0
    assert r2_score(np.zeros(200), y, w) == 1.0
    assert r2_score(np.full(200, y.mean()) - y, y) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("plant_name", ["double_pendulum_cubic", "cartpole"])
def test_chosen_fit_beats_the_best_constant_under_its_own_weighting(plant_name: str) -> None:
    """Real prediction-error samples of the shipped proposed checkpoint (saturated plans
    included): the chosen degree's held-out R^2 under the weights it was fitted with is
    >= 0 (no worse than the best weighted constant), under both weightings. The plain-SSE
    R^2 of the relative fit may be negative: a different objective (module docstring)."""
    from wncs_mj.control.base import build_controller
    from wncs_mj.koopman.error_model import sample_prediction_errors

    plant = load_plant(plant_name)
    rng = np.random.default_rng(0)
    ctrl = build_controller("proposed", plant, None, 10, rng)
    r, b, e = sample_prediction_errors(ctrl, plant, 4000, 30, rng)
    for weighting in ("relative", "plain"):
        fit = fit_error_model(r, b, e, rng=np.random.default_rng(1), weighting=weighting)
        assert fit.holdout_r2_weighted[fit.degree] >= 0.0, (weighting, fit.holdout_r2_weighted)
        if weighting == "plain":
            assert fit.holdout_r2_weighted == fit.holdout_r2
        back = PredictionErrorModel.from_dict(json.loads(json.dumps(fit.to_dict())))
        assert back.holdout_r2_weighted == fit.holdout_r2_weighted
