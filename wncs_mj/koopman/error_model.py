"""Polynomial model of the Koopman state-prediction error, E_hat(||x_last||, beta).

Paper section IV-B, eq. ``polynomial_approx_degree2``: the prediction error after
open-loop prediction with age of information beta from the last received state
x_last is approximated by a least-squares polynomial in (r, beta), r = ||x_last||.

Features are all monomials r^i beta^j of total degree 1 <= i + j <= degree, with
**no constant term**, as in the paper (its degree-2 model is
alpha' [r, beta, r^2, beta^2, r beta]). Keeping the paper's form also keeps the
scheduler's relaxed error constraint exactly the paper's c1 a^2 + c2 a + c3 <= 0.
Order within each total degree k: the pure powers r^k, beta^k first, then the mixed
terms by decreasing power of r, so

    degree 1: [r, beta]
    degree 2: [r, beta, r^2, beta^2, r beta]                          (the paper's)
    degree 3: [..., r^3, beta^3, r^2 beta, r beta^2]

Predictions are clipped at 0 (an error norm is never negative; since delta > 0 this
never changes whether E_hat <= delta holds) and are never NaN: non-finite inputs or
overflow give +inf, i.e. "unknown error, assume it is large".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from wncs_mj.errors import ConfigError

__all__ = ["PredictionErrorModel", "fit_error_model", "polynomial_exponents", "polynomial_features"]

_SUPPORTED_DEGREES = (1, 2, 3)


def polynomial_exponents(degree: int) -> tuple[tuple[int, int], ...]:
    """The (power of r, power of beta) pairs of the features, in feature order."""
    if degree not in _SUPPORTED_DEGREES:
        raise ConfigError(f"degree={degree!r} is not supported; accepted: {_SUPPORTED_DEGREES}")
    out: list[tuple[int, int]] = []
    for k in range(1, degree + 1):
        out.append((k, 0))
        out.append((0, k))
        for i in range(k - 1, 0, -1):
            out.append((i, k - i))
    return tuple(out)


def polynomial_features(x_norm: np.ndarray, beta: np.ndarray, degree: int) -> np.ndarray:
    """Feature matrix (N, F) of the monomials of ``polynomial_exponents(degree)``.

    Args:
        x_norm: (N,) norms ||x_last|| (state units).
        beta: (N,) ages of information (steps).
    """
    r = np.asarray(x_norm, dtype=float)
    b = np.asarray(beta, dtype=float)
    if r.ndim != 1 or b.shape != r.shape:
        raise ConfigError(f"x_norm {r.shape} and beta {b.shape} must be 1-D arrays of the same length (N,)")
    exps = polynomial_exponents(degree)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.stack([r**i * b**j for i, j in exps], axis=1)


@dataclass(frozen=True)
class PredictionErrorModel:
    """E_hat(r, beta) = coefficients . features(r, beta); see the module docstring.

    Attributes:
        degree: total polynomial degree, 1, 2 or 3.
        coefficients: (F,) feature weights in feature order.
        holdout_rmse: degree -> held-out RMSE of that degree's fit (error units).
        holdout_r2: degree -> held-out coefficient of determination.
        n_samples: number of samples the model was fitted on (0 if built by hand).
    """

    degree: int
    coefficients: tuple[float, ...]
    holdout_rmse: dict[int, float] = field(default_factory=dict)
    holdout_r2: dict[int, float] = field(default_factory=dict)
    n_samples: int = 0

    def __post_init__(self) -> None:
        if self.degree not in _SUPPORTED_DEGREES:
            raise ConfigError(f"degree={self.degree!r} is not supported; accepted: {_SUPPORTED_DEGREES}")
        coeffs = tuple(float(c) for c in self.coefficients)
        n_f = len(polynomial_exponents(self.degree))
        if len(coeffs) != n_f:
            raise ConfigError(
                f"coefficients has {len(coeffs)} entries; accepted: {n_f} for degree {self.degree}"
            )
        if not all(math.isfinite(c) for c in coeffs):
            raise ConfigError(f"coefficients={coeffs!r} has non-finite entries; accepted: finite numbers")
        object.__setattr__(self, "coefficients", coeffs)

    @property
    def exponents(self) -> tuple[tuple[int, int], ...]:
        """(power of r, power of beta) per feature."""
        return polynomial_exponents(self.degree)

    def features(self, x_norm: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """(N, F) feature matrix for (N,) norms and (N,) ages."""
        return polynomial_features(x_norm, beta, self.degree)

    def predict(self, x_norm: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """(N,) predicted error >= 0 (never NaN; non-finite input or overflow -> +inf)."""
        r = np.asarray(x_norm, dtype=float)
        b = np.asarray(beta, dtype=float)
        scalar = r.ndim == 0 and b.ndim == 0
        r, b = np.broadcast_arrays(np.atleast_1d(r), np.atleast_1d(b))
        bad = ~(np.isfinite(r) & np.isfinite(b))
        feats = self.features(np.where(bad, 0.0, r), np.where(bad, 0.0, b))
        with np.errstate(over="ignore", invalid="ignore"):
            out = feats @ np.asarray(self.coefficients)
        out = np.where(np.isnan(out) | bad, np.inf, np.maximum(out, 0.0))
        return out[0] if scalar else out

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (keys of the per-degree maps become strings)."""
        return {
            "kind": "polynomial_prediction_error",
            "degree": self.degree,
            "exponents": [list(e) for e in self.exponents],
            "coefficients": list(self.coefficients),
            "holdout_rmse": {str(k): float(v) for k, v in self.holdout_rmse.items()},
            "holdout_r2": {str(k): float(v) for k, v in self.holdout_r2.items()},
            "n_samples": int(self.n_samples),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PredictionErrorModel":
        """Inverse of :meth:`to_dict`; raises ConfigError on a malformed dict."""
        if not isinstance(data, dict) or data.get("kind") != "polynomial_prediction_error":
            raise ConfigError("error model dict has no kind='polynomial_prediction_error'")
        try:
            degree = int(data["degree"])
            model = cls(
                degree=degree,
                coefficients=tuple(data["coefficients"]),
                holdout_rmse={int(k): float(v) for k, v in data.get("holdout_rmse", {}).items()},
                holdout_r2={int(k): float(v) for k, v in data.get("holdout_r2", {}).items()},
                n_samples=int(data.get("n_samples", 0)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"error model dict is malformed: {exc!r}") from None
        if "exponents" in data and [tuple(e) for e in data["exponents"]] != list(model.exponents):
            raise ConfigError(f"error model dict has exponents {data['exponents']}; expected {model.exponents}")
        return model


def _lstsq_scaled(feats: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares with column scaling (beta^3 spans orders of magnitude)."""
    scale = np.max(np.abs(feats), axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    coef, *_ = np.linalg.lstsq(feats / scale, y, rcond=None)
    return coef / scale


def fit_error_model(
    x_norm: np.ndarray,
    beta: np.ndarray,
    error: np.ndarray,
    degrees: Sequence[int] = (1, 2, 3),
    rng: np.random.Generator | None = None,
    holdout_fraction: float = 0.2,
    rmse_tolerance: float = 0.01,
) -> PredictionErrorModel:
    """Fit E_hat by least squares and pick the degree by held-out RMSE.

    The samples are split at random (``rng``) into a fit set and a held-out set of
    ``holdout_fraction``; each degree is fitted on the fit set and scored on the
    held-out set. The chosen degree is the lowest one whose held-out RMSE is within
    ``rmse_tolerance`` (relative, plus 1e-9 of the error's spread) of the best, so an
    exact lower-degree law is not displaced by a higher degree fitting noise. The
    chosen degree is then refitted on all samples.

    Args:
        x_norm: (N,) ||x_last||; beta: (N,) ages (steps); error: (N,) measured errors.
        degrees: candidate total degrees (subset of 1, 2, 3).
        rng: generator for the split (required: same seed, same split).
        holdout_fraction: in (0, 1).
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng={rng!r} is not a numpy.random.Generator; pass one explicitly")
    r = np.asarray(x_norm, dtype=float)
    b = np.asarray(beta, dtype=float)
    e = np.asarray(error, dtype=float)
    if r.ndim != 1 or b.shape != r.shape or e.shape != r.shape:
        raise ConfigError(f"x_norm {r.shape}, beta {b.shape}, error {e.shape} must be 1-D of equal length")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(b)) and np.all(np.isfinite(e))):
        raise ConfigError("x_norm, beta and error must be finite; drop diverged samples before fitting")
    degrees = tuple(int(d) for d in degrees)
    if not degrees or any(d not in _SUPPORTED_DEGREES for d in degrees):
        raise ConfigError(f"degrees={degrees!r}; accepted: a non-empty subset of {_SUPPORTED_DEGREES}")
    if not 0.0 < float(holdout_fraction) < 1.0:
        raise ConfigError(f"holdout_fraction={holdout_fraction!r}; accepted: a number in (0, 1)")
    n = r.shape[0]
    n_hold = int(round(holdout_fraction * n))
    n_fit = n - n_hold
    max_f = max(len(polynomial_exponents(d)) for d in degrees)
    if n_hold < 1 or n_fit < max_f:
        raise ConfigError(f"{n} samples are too few; need >= {max_f} to fit and >= 1 held out")
    perm = rng.permutation(n)
    fit_idx, hold_idx = perm[:n_fit], perm[n_fit:]
    rmse: dict[int, float] = {}
    r2: dict[int, float] = {}
    e_hold = e[hold_idx]
    ss_tot = float(np.sum((e_hold - e_hold.mean()) ** 2))
    for d in sorted(set(degrees)):
        coef = _lstsq_scaled(polynomial_features(r[fit_idx], b[fit_idx], d), e[fit_idx])
        resid = polynomial_features(r[hold_idx], b[hold_idx], d) @ coef - e_hold
        ss_res = float(np.sum(resid**2))
        rmse[d] = math.sqrt(ss_res / resid.size)
        r2[d] = 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else float("-inf"))
    best = min(rmse.values())
    limit = best * (1.0 + rmse_tolerance) + 1e-9 * float(np.std(e))
    chosen = min(d for d, v in rmse.items() if v <= limit)
    coef_all = _lstsq_scaled(polynomial_features(r, b, chosen), e)
    return PredictionErrorModel(
        degree=chosen,
        coefficients=tuple(float(c) for c in coef_all),
        holdout_rmse=rmse,
        holdout_r2=r2,
        n_samples=n,
    )
