"""Polynomial prediction-error model: recovers known polynomials, picks their degree."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.koopman.error_model import PredictionErrorModel, fit_error_model, polynomial_exponents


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
