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

**Monotone by construction.** :func:`fit_error_model` solves a constrained least-squares
problem (cvxpy, solver Clarabel): dE_hat/dr >= 0 and dE_hat/dbeta >= 0 at every point of
a grid over the fitted range [0, r_max] x [1, beta_max] (r_max, beta_max: the largest
sampled values; the grid: r at 0, 48 log-spaced and 48 evenly spaced points up to r_max,
beta every quarter step from 1 to beta_max), with a curvature margin that makes the
gradient non-negative between the grid points too (see ``_constrained_lstsq``), and
E_hat(0, 1) >= 0. So E_hat is non-decreasing on the whole fitted rectangle up to the
solver's tolerance; tests/test_error_model.py checks the shipped models on a finer grid.

**Outside the fitted range** the model carries the edge value upward: r and beta are
clamped to [0, r_max] x [1, beta_max] before the polynomial is evaluated, so E_hat never
falls (and is never 0 where it was positive at the edge) beyond the range. (+inf was
the alternative; it would force a transmission at every step the plant is beyond the
sampled range, which the divergence bound already ends.) A model built by hand without
a range evaluates the polynomial everywhere.

Predictions are clipped at 0 (an error norm is never negative; since delta > 0 this
never changes whether E_hat <= delta holds) and are never NaN: non-finite inputs or
overflow give +inf, i.e. "unknown error, assume it is large".

**Sampling** (:func:`sample_prediction_errors`, used by ``wncs fit-error`` and the
oracle): x_last is drawn by :class:`ErrorSamplingConfig`'s rule, a mixture of the
initial-state box (where the loop starts) and states out to the plant's divergence
bound with a log-uniform scale (near the target, where the loop spends most steps,
and every decade out to the bound, along the box's directions, get samples).

**Weighting** (``weighting="relative"``, the default): the samples are cut into 20
quantile bins of r and each sample weighted by the inverse of its bin's mean squared
error (:func:`relative_weights`), so the fit minimises the error relative to the local
error scale and every bin (with log-uniform sampling: every decade of r) counts alike,
instead of the largest errors (near the divergence bound) dominating. ``"plain"`` (formerly ``"absolute"``, still read) is
plain least squares. The degree is selected by the held-out RMSE under the same weights
(``holdout_score``); ``holdout_rmse`` is the plain held-out RMSE.

**Scores.** Two held-out coefficients of determination per degree, each against the best
constant on the held-out samples under the same weights: ``holdout_r2_weighted`` under
the weighting the fit minimises (1 - sum w res^2 / sum w (E - mean_w E)^2; the score the
fit can be held to), and ``holdout_r2`` under plain squared error (weights 1). A fit that
minimises relative error gives up absolute error where the errors are largest, so its
plain R^2 can be negative while it beats every constant under its own weighting (measured
on the shipped cubic-pendulum checkpoint, 2e4 samples: relative fit, degrees 1/2/3, plain
R^2 -0.36/-0.24/0.03, weighted 0.19/0.28/0.38; the absolute fit: plain 0.40/0.53/0.58).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_choice, check_finite, check_int

__all__ = [
    "ErrorSamplingConfig",
    "PredictionErrorModel",
    "fit_error_model",
    "polynomial_exponents",
    "polynomial_features",
    "r2_score",
    "relative_weights",
    "sample_prediction_errors",
    "sample_x_last",
]

_SUPPORTED_DEGREES = (1, 2, 3)
WEIGHTINGS = ("relative", "plain")
"""How the error fit weights its samples (module docstring, "Weighting"); ``--fit-weighting``."""
WEIGHTING_ALIASES = {"absolute": "plain"}
"""Older names of a weighting, read as the current one."""
_WEIGHT_BINS = 20  # relative weighting: quantile bins of ||x||
_GRID_R = 48  # monotonicity grid: log-spaced and evenly spaced r points each
_GRID_BETA_PER_STEP = 4  # monotonicity grid: beta points per unit of AoI


@functools.lru_cache(maxsize=None)
def polynomial_exponents(degree: int) -> tuple[tuple[int, int], ...]:
    """The (power of r, power of beta) pairs of the features, in feature order (cached)."""
    check_choice("degree", degree, _SUPPORTED_DEGREES)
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
        raise ConfigError(f"x_norm {r.shape} and beta {b.shape}: accepted 1-D arrays of the same length (N,)")
    exps = polynomial_exponents(degree)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.stack([r**i * b**j for i, j in exps], axis=1)


def _dot_rows(features: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """``features @ coefficients`` for (N, F) and (F,), accumulated column by column in
    order: each row's value the same bits whatever N (BLAS's matrix-vector kernels
    round a row differently with the number of rows: measured, 5 rows against 30)."""
    out = features[:, 0] * coefficients[0]
    for k in range(1, features.shape[1]):
        out = out + features[:, k] * coefficients[k]
    return out


def _feature_matrix(r: np.ndarray, b: np.ndarray, exps: tuple[tuple[int, int], ...]) -> np.ndarray:
    """:func:`polynomial_features` on 1-D float arrays of equal length, the same bits: every
    column is ``r**i * b**j`` as there, each distinct power computed once (the same
    operation on the same input gives the same value), filled into a C-ordered (N, F)
    array as ``np.stack(..., axis=1)`` builds it. A pure power (j = 0 or i = 0) is copied
    as it is: its other factor, x**0, is 1.0 for every x, and times 1.0 is exact. No
    checks (the caller's)."""
    out = np.empty((r.shape[0], len(exps)))
    pr: dict[int, np.ndarray] = {}
    pb: dict[int, np.ndarray] = {}
    for k, (i, j) in enumerate(exps):
        ri = pr.get(i)
        if ri is None and i:
            ri = pr[i] = r**i
        bj = pb.get(j)
        if bj is None and j:
            bj = pb[j] = b**j
        if ri is None or bj is None:
            out[:, k] = 1.0 if ri is None and bj is None else (ri if bj is None else bj)
        else:
            np.multiply(ri, bj, out=out[:, k])
    return out


def _derivative_features(x_norm: np.ndarray, beta: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, F) matrices whose product with the coefficients is dE/dr and dE/dbeta."""
    r = np.asarray(x_norm, dtype=float)
    b = np.asarray(beta, dtype=float)
    exps = polynomial_exponents(degree)
    d_r = np.stack([i * r ** max(i - 1, 0) * b**j if i else np.zeros_like(r) for i, j in exps], axis=1)
    d_b = np.stack([j * r**i * b ** max(j - 1, 0) if j else np.zeros_like(r) for i, j in exps], axis=1)
    return d_r, d_b


def _range_pair(name: str, value: Any, low: float) -> tuple[float, float] | None:
    if value is None:
        return None
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigError(f"{name}={value!r}: accepted None or a pair (low, high)")
    lo, hi = float(value[0]), float(value[1])
    check_finite(f"{name}[0]", lo, low=low)
    check_finite(f"{name}[1]", hi, low=lo)
    return lo, hi


@dataclass(frozen=True)
class PredictionErrorModel:
    """E_hat(r, beta) = coefficients . features(clamp(r), clamp(beta)); see the module docstring.

    Attributes:
        degree: total polynomial degree, 1, 2 or 3.
        coefficients: (F,) feature weights in feature order.
        holdout_rmse: degree -> held-out RMSE of that degree's fit (error units).
        holdout_r2: degree -> held-out coefficient of determination.
        holdout_score: degree -> held-out weighted RMSE, the degree-selection score
            (equal to ``holdout_rmse`` for ``weighting="plain"``).
        holdout_r2_weighted: degree -> held-out coefficient of determination under the
            fit's own weights (against the best weighted constant); equal to
            ``holdout_r2`` for ``weighting="plain"``.
        n_samples: number of samples the model was fitted on (0 if built by hand).
        x_norm_range: (0, r_max), the range of ||x_last|| the fit is constrained
            monotone on; r is clamped into it (None: no clamping).
        beta_range: (1, beta_max), likewise for the AoI (steps).
        weighting: "relative" or "plain" (module docstring); "" if built by hand.
    """

    degree: int
    coefficients: tuple[float, ...]
    holdout_rmse: dict[int, float] = field(default_factory=dict)
    holdout_r2: dict[int, float] = field(default_factory=dict)
    n_samples: int = 0
    x_norm_range: tuple[float, float] | None = None
    beta_range: tuple[float, float] | None = None
    holdout_score: dict[int, float] = field(default_factory=dict)
    weighting: str = ""
    holdout_r2_weighted: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_choice("degree", self.degree, _SUPPORTED_DEGREES)
        coeffs = tuple(float(c) for c in self.coefficients)
        n_f = len(polynomial_exponents(self.degree))
        if len(coeffs) != n_f:
            raise ConfigError(
                f"coefficients has {len(coeffs)} entries: accepted {n_f} for degree {self.degree}"
            )
        for k, c in enumerate(coeffs):
            check_finite(f"coefficients[{k}]", c)
        check_int("n_samples", self.n_samples, low=0)
        object.__setattr__(self, "weighting", WEIGHTING_ALIASES.get(self.weighting, self.weighting))
        check_choice("weighting", self.weighting, ("",) + WEIGHTINGS)
        object.__setattr__(self, "coefficients", coeffs)
        object.__setattr__(self, "x_norm_range", _range_pair("x_norm_range", self.x_norm_range, 0.0))
        object.__setattr__(self, "beta_range", _range_pair("beta_range", self.beta_range, 0.0))

    @property
    def exponents(self) -> tuple[tuple[int, int], ...]:
        """(power of r, power of beta) per feature."""
        return polynomial_exponents(self.degree)

    def features(self, x_norm: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """(N, F) feature matrix for (N,) norms and (N,) ages (no clamping)."""
        return polynomial_features(x_norm, beta, self.degree)

    def clamp(self, x_norm: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r, beta) clamped into the fitted range (unchanged where a range is None)."""
        r = np.asarray(x_norm, dtype=float)
        b = np.asarray(beta, dtype=float)
        if self.x_norm_range is not None:
            r = np.clip(r, *self.x_norm_range)
        if self.beta_range is not None:
            b = np.clip(b, *self.beta_range)
        return r, b

    def predict(self, x_norm: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """(N,) predicted error >= 0 for (N,) norms and ages (broadcast; scalars give a scalar).

        Edge value carried beyond the fitted range; never NaN (non-finite input or
        overflow -> +inf).
        """
        r = np.asarray(x_norm, dtype=float)
        b = np.asarray(beta, dtype=float)
        scalar = r.ndim == 0 and b.ndim == 0
        if r.ndim != 1 or b.shape != r.shape:
            r, b = np.broadcast_arrays(np.atleast_1d(r), np.atleast_1d(b))
        finite = np.isfinite(r)
        finite &= np.isfinite(b)
        bad = None if finite.all() else ~finite
        if bad is not None:
            r, b = np.where(bad, 0.0, r), np.where(bad, 1.0, b)
        r_c, b_c = self.clamp(r, b)
        with np.errstate(over="ignore", invalid="ignore"):
            out = _dot_rows(_feature_matrix(r_c, b_c, self.exponents), self._coefficient_array)
        unusable = np.isnan(out) if bad is None else np.isnan(out) | bad
        out = np.where(unusable, np.inf, np.maximum(out, 0.0))
        return out[0] if scalar else out

    @property
    def _coefficient_array(self) -> np.ndarray:
        """``coefficients`` as a float64 array, built once (the dataclass is frozen)."""
        arr = self.__dict__.get("_coef_arr")
        if arr is None:
            arr = np.asarray(self.coefficients)
            object.__setattr__(self, "_coef_arr", arr)
        return arr

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (keys of the per-degree maps become strings)."""
        return {
            "kind": "polynomial_prediction_error",
            "degree": self.degree,
            "exponents": [list(e) for e in self.exponents],
            "coefficients": list(self.coefficients),
            "holdout_rmse": {str(k): float(v) for k, v in self.holdout_rmse.items()},
            "holdout_r2": {str(k): float(v) for k, v in self.holdout_r2.items()},
            "holdout_score": {str(k): float(v) for k, v in self.holdout_score.items()},
            "holdout_r2_weighted": {str(k): float(v) for k, v in self.holdout_r2_weighted.items()},
            "n_samples": int(self.n_samples),
            "x_norm_range": None if self.x_norm_range is None else list(self.x_norm_range),
            "beta_range": None if self.beta_range is None else list(self.beta_range),
            "weighting": self.weighting,
            "beyond_range": "edge value carried upward (r, beta clamped into the ranges)",
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PredictionErrorModel":
        """Inverse of :meth:`to_dict`; raises ConfigError on a malformed dict."""
        if not isinstance(data, dict) or data.get("kind") != "polynomial_prediction_error":
            raise ConfigError("error model dict has no kind='polynomial_prediction_error'")
        try:
            degree = int(data["degree"])
            xr, br = data.get("x_norm_range"), data.get("beta_range")
            model = cls(
                degree=degree,
                coefficients=tuple(data["coefficients"]),
                holdout_rmse={int(k): float(v) for k, v in data.get("holdout_rmse", {}).items()},
                holdout_r2={int(k): float(v) for k, v in data.get("holdout_r2", {}).items()},
                n_samples=int(data.get("n_samples", 0)),
                x_norm_range=None if xr is None else tuple(xr),
                beta_range=None if br is None else tuple(br),
                holdout_score={int(k): float(v) for k, v in data.get("holdout_score", {}).items()},
                weighting=str(data.get("weighting", "")),
                holdout_r2_weighted={int(k): float(v)
                                     for k, v in data.get("holdout_r2_weighted", {}).items()},
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"error model dict is malformed: {exc!r}") from None
        if "exponents" in data and [tuple(e) for e in data["exponents"]] != list(model.exponents):
            raise ConfigError(f"error model dict has exponents {data['exponents']}: expected {model.exponents}")
        return model


# ---------------------------------------------------------------------------- fitting
def monotonicity_grid_axes(r_max: float, beta_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The grid's (Gr,) r points and (Gb,) beta points (module docstring)."""
    r_pts = np.unique(np.concatenate([
        [0.0],
        np.geomspace(max(r_max * 1e-6, 1e-300), r_max, _GRID_R) if r_max > 0 else [],
        np.linspace(0.0, r_max, _GRID_R),
    ]))
    n_b = max(int(round((beta_max - 1.0) * _GRID_BETA_PER_STEP)) + 1, 2)
    return r_pts, np.linspace(1.0, max(beta_max, 1.0), n_b)


def _constrained_lstsq(
    feats: np.ndarray, y: np.ndarray, w: np.ndarray, degree: int, r_max: float, beta_max: float
) -> np.ndarray:
    """argmin_c sum_i w_i (feats_i c - y_i)^2 s.t. E_hat non-decreasing on [0, r_max] x [1, beta_max].

    The gradient is constrained at the grid points with a curvature margin, which makes
    it non-negative on the whole rectangle, not only at the points: each partial
    derivative q is a quadratic in (r, beta) (degree 3; linear for degree <= 2), and on a
    grid cell of widths (h_r, h_b) q >= min over the cell's corners - (H_rr+ h_r^2 +
    H_bb+ h_b^2) / 8 (the bilinear interpolant is exact for 1, r, b, r b), with H the
    second derivatives of q (6 c_r3, 2 c_rb2 for dE/dr; 2 c_r2b, 6 c_b3 for dE/dbeta) and
    H+ = max(H, 0), bounded by auxiliary variables. Plus E_hat(0, 1) >= 0. Column-scaled
    and reduced by a QR factorisation to an F-variable problem (cvxpy, Clarabel).
    """
    import cvxpy as cp  # kept local: cvxpy loads only when a model is fitted

    scale = np.max(np.abs(feats), axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    sw = np.sqrt(w)
    q, rmat = np.linalg.qr(feats / scale * sw[:, None])
    target = q.T @ (y * sw)
    r_pts, b_pts = monotonicity_grid_axes(r_max, beta_max)
    rr, bb = np.meshgrid(r_pts, b_pts, indexing="ij")
    hr = np.meshgrid(_local_width(r_pts), b_pts, indexing="ij")[0].reshape(-1)
    hb = np.meshgrid(r_pts, _local_width(b_pts), indexing="ij")[1].reshape(-1)
    d_r, d_b = _derivative_features(rr.reshape(-1), bb.reshape(-1), degree)
    c = cp.Variable(feats.shape[1])
    coef = cp.multiply(1.0 / scale, c)  # the unscaled coefficients
    cons = []
    at_origin = polynomial_features(np.zeros(1), np.ones(1), degree)[0]
    if np.any(at_origin):
        cons.append((at_origin / scale) @ c >= 0)
    exps = polynomial_exponents(degree)
    curv = {"r3": 0.0, "rb2": 0.0, "r2b": 0.0, "b3": 0.0}
    if degree == 3:
        t = cp.Variable(4, nonneg=True)
        pos = {e: k for k, e in enumerate(exps)}
        cons += [t[0] >= 6 * coef[pos[(3, 0)]], t[1] >= 2 * coef[pos[(1, 2)]],
                 t[2] >= 2 * coef[pos[(2, 1)]], t[3] >= 6 * coef[pos[(0, 3)]]]
        curv = {"r3": t[0], "rb2": t[1], "r2b": t[2], "b3": t[3]}
    for m_d, (h_r_term, h_b_term) in ((d_r, ("r3", "rb2")), (d_b, ("r2b", "b3"))):
        rows = m_d / scale
        norm = np.linalg.norm(rows, axis=1)
        keep = norm > 0
        margin = (hr[keep] ** 2 * curv[h_r_term] + hb[keep] ** 2 * curv[h_b_term]) / 8.0
        lhs = rows[keep] @ c
        cons.append(cp.multiply(1.0 / norm[keep], lhs - margin) >= 0)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(rmat @ c - target)), cons)
    prob.solve(solver="CLARABEL")
    if c.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        raise ConfigError(f"the monotone error-model fit ended with cvxpy status {prob.status!r}: accepted optimal")
    return np.asarray(c.value, dtype=float) / scale


def _local_width(pts: np.ndarray) -> np.ndarray:
    """(G,) the larger of the two grid intervals next to each point (0 for one point)."""
    if pts.size < 2:
        return np.zeros_like(pts)
    gaps = np.diff(pts)
    return np.maximum(np.concatenate([[0.0], gaps]), np.concatenate([gaps, [0.0]]))


def relative_weights(x_norm: np.ndarray, error: np.ndarray, bins: int = _WEIGHT_BINS) -> np.ndarray:
    """(N,) weights, mean 1: 1 / (mean squared error of the sample's quantile bin of ||x||).

    The ||x|| samples are cut into ``bins`` bins of equal count; each bin's weight is
    the inverse of its mean squared error (floored at 1e-12 of the overall one), so each
    bin contributes alike, relative to its own error scale.
    """
    r = np.asarray(x_norm, dtype=float)
    e2 = np.asarray(error, dtype=float) ** 2
    edges = np.quantile(r, np.linspace(0.0, 1.0, bins + 1)[1:-1])
    idx = np.searchsorted(edges, r, side="right")
    ms = np.bincount(idx, weights=e2, minlength=bins) / np.maximum(np.bincount(idx, minlength=bins), 1)
    floor = 1e-12 * max(float(np.mean(e2)), 1e-300)
    w = 1.0 / np.maximum(ms[idx], floor)
    return w / np.mean(w)


def r2_score(residual: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None) -> float:
    """Coefficient of determination 1 - sum w res^2 / sum w (y - mean_w y)^2 of (N,)
    residuals (prediction - y) for (N,) targets y under (N,) weights (None: all 1): below 0
    exactly when the prediction does worse than the best constant under the same weights.
    1 for a perfect fit of a constant target, -inf for an imperfect one."""
    res = np.asarray(residual, dtype=float)
    y = np.asarray(target, dtype=float)
    w = np.ones_like(y) if weights is None else np.asarray(weights, dtype=float)
    ss_res = float(np.sum(w * res**2))
    ss_tot = float(np.sum(w * (y - np.sum(w * y) / np.sum(w)) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else float("-inf"))


def fit_error_model(
    x_norm: np.ndarray,
    beta: np.ndarray,
    error: np.ndarray,
    degrees: Sequence[int] = (1, 2, 3),
    rng: np.random.Generator | None = None,
    holdout_fraction: float = 0.2,
    rmse_tolerance: float = 0.01,
    weighting: str = "relative",
) -> PredictionErrorModel:
    """Fit a monotone E_hat by constrained least squares and pick the degree by held-out error.

    The samples are split at random (``rng``) into a fit set and a held-out set of
    ``holdout_fraction``; each degree is fitted on the fit set (monotone on the grid over
    the whole sample's range, see the module docstring) and scored on the held-out set
    by its weighted RMSE (``weighting``). The chosen degree is the lowest one whose score
    is within ``rmse_tolerance`` (relative, plus 1e-9 of the error's spread) of the best,
    so an exact lower-degree law is not displaced by a higher degree fitting noise. The
    chosen degree is then refitted on all samples.

    Args:
        x_norm: (N,) ||x_last|| (state units); beta: (N,) ages (steps); error: (N,)
            measured errors (state units).
        degrees: candidate total degrees (subset of 1, 2, 3).
        rng: generator for the split (required: same seed, same split).
        holdout_fraction: in (0, 1).
        rmse_tolerance: >= 0, relative.
        weighting: "relative" (:func:`relative_weights`) or "plain" (1; "absolute" is read as it).
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng={rng!r}: accepted a numpy.random.Generator, passed explicitly")
    r = np.asarray(x_norm, dtype=float)
    b = np.asarray(beta, dtype=float)
    e = np.asarray(error, dtype=float)
    if r.ndim != 1 or b.shape != r.shape or e.shape != r.shape:
        raise ConfigError(f"x_norm {r.shape}, beta {b.shape}, error {e.shape}: accepted 1-D arrays of equal length")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(b)) and np.all(np.isfinite(e))):
        raise ConfigError("x_norm, beta and error have non-finite entries: accepted finite samples "
                          "(drop diverged samples before fitting)")
    if np.any(r < 0) or np.any(b < 1):
        raise ConfigError("x_norm or beta out of range: accepted x_norm >= 0 and beta >= 1")
    if not isinstance(degrees, (tuple, list)) or not degrees:
        raise ConfigError(f"degrees={degrees!r}: accepted a non-empty subset of {_SUPPORTED_DEGREES}")
    for d in degrees:
        check_choice("degrees entry", d, _SUPPORTED_DEGREES)
    degrees = tuple(int(d) for d in degrees)
    check_finite("holdout_fraction", holdout_fraction, low=0.0, high=1.0, low_open=True)
    if holdout_fraction >= 1.0:
        raise ConfigError(f"holdout_fraction={holdout_fraction!r}: accepted a number in (0, 1)")
    check_finite("rmse_tolerance", rmse_tolerance, low=0.0)
    weighting = WEIGHTING_ALIASES.get(weighting, weighting)
    check_choice("weighting", weighting, WEIGHTINGS)
    n = r.shape[0]
    n_hold = int(round(holdout_fraction * n))
    n_fit = n - n_hold
    max_f = max(len(polynomial_exponents(d)) for d in degrees)
    if n_hold < 1 or n_fit < max_f:
        raise ConfigError(f"{n} samples are too few: accepted >= {max_f} to fit and >= 1 held out")
    r_max, b_max = float(np.max(r)), float(np.max(b))
    w = relative_weights(r, e) if weighting == "relative" else np.ones_like(r)
    perm = rng.permutation(n)
    fit_idx, hold_idx = perm[:n_fit], perm[n_fit:]
    rmse: dict[int, float] = {}
    score: dict[int, float] = {}
    r2: dict[int, float] = {}
    r2w: dict[int, float] = {}
    e_hold = e[hold_idx]
    for d in sorted(set(degrees)):
        coef = _constrained_lstsq(polynomial_features(r[fit_idx], b[fit_idx], d), e[fit_idx], w[fit_idx],
                                  d, r_max, b_max)
        resid = polynomial_features(r[hold_idx], b[hold_idx], d) @ coef - e_hold
        ss_res = float(np.sum(resid**2))
        rmse[d] = math.sqrt(ss_res / resid.size)
        score[d] = math.sqrt(float(np.sum(w[hold_idx] * resid**2) / np.sum(w[hold_idx])))
        r2[d] = r2_score(resid, e_hold)
        r2w[d] = r2_score(resid, e_hold, w[hold_idx])
    best = min(score.values())
    limit = best * (1.0 + rmse_tolerance) + 1e-9 * float(np.std(e))
    chosen = min(d for d, v in score.items() if v <= limit)
    coef_all = _constrained_lstsq(polynomial_features(r, b, chosen), e, w, chosen, r_max, b_max)
    return PredictionErrorModel(
        degree=chosen,
        coefficients=tuple(float(c) for c in coef_all),
        holdout_rmse=rmse,
        holdout_r2=r2,
        n_samples=n,
        x_norm_range=(0.0, r_max),
        beta_range=(1.0, b_max),
        holdout_score=score,
        weighting=weighting,
        holdout_r2_weighted=r2w,
    )


# ---------------------------------------------------------------------------- sampling
class _Controller(Protocol):
    def reset(self, x_initial: np.ndarray) -> None: ...
    def observe(self, x: np.ndarray, delivered: np.ndarray) -> np.ndarray: ...
    def plan(self, horizon: int) -> np.ndarray: ...
    def advance(self, u: np.ndarray) -> None: ...


@dataclass(frozen=True)
class ErrorSamplingConfig:
    """How x_last is drawn for the prediction-error samples.

    Rule: a share ``box_share`` of the states is uniform in the plant's initial-state box
    (``plant.sample_initial_states``: where every evaluation starts). The rest is
    x0 + s d: d = x_box - x0 for a fresh state x_box of the box (the directions the loop
    starts in), pushed radially onto the divergence bound (``plant.divergence_bound``: the
    largest |d_i| / bound_i becomes 1), times a scale s log-uniform in [``scale_min``, 1].
    So every decade of ||x - x0|| from near the target (where the converged loop spends
    most steps) out to the divergence bound gets the same number of samples, with the same
    mix of directions at every radius (E_hat sees only the norm).

    Attributes:
        box_share: in [0, 1], share of x_last drawn from the initial-state box.
        scale_min: in (0, 1], the smallest scale s (relative to the divergence bound).
    """

    box_share: float = 0.5
    scale_min: float = 1e-4

    def __post_init__(self) -> None:
        check_finite("box_share", self.box_share, low=0.0, high=1.0)
        check_finite("scale_min", self.scale_min, low=0.0, high=1.0, low_open=True)

    def to_dict(self) -> dict[str, Any]:
        """The rule and its parameters, for ``error_model.json``."""
        return {
            "rule": "box_share of x_last uniform in the initial-state box; the rest x0 + s d, d a box "
                    "direction pushed radially onto the divergence bound, s log-uniform in [scale_min, 1]",
            "box_share": float(self.box_share),
            "scale_min": float(self.scale_min),
        }


def sample_x_last(plant: Any, rng: np.random.Generator, n: int,
                  config: ErrorSamplingConfig = ErrorSamplingConfig()) -> np.ndarray:
    """(n, D) states x_last by ``config``'s rule (state units).

    The first round(box_share n) rows come from the initial-state box, the rest from the
    log-scaled divergence box; the order is shuffled with ``rng``.
    """
    if not isinstance(config, ErrorSamplingConfig):
        raise ConfigError(f"config={config!r}: accepted an ErrorSamplingConfig")
    n_box = int(round(config.box_share * n))
    x0 = np.asarray(plant.target_state, dtype=float)
    box = plant.sample_initial_states(rng, n_box)
    bound = np.asarray(plant.divergence_bound, dtype=float)
    d = plant.sample_initial_states(rng, n - n_box) - x0  # directions as the box draws them
    d = d / np.max(np.abs(d) / bound, axis=1, keepdims=True).clip(min=1e-300)  # onto the bound
    s = np.exp(rng.uniform(math.log(config.scale_min), 0.0, size=(n - n_box, 1)))
    x = np.concatenate([box, x0 + s * d], axis=0)
    return x[rng.permutation(n)]


def sample_prediction_errors(
    controller: _Controller,
    plant: Any,
    n: int,
    max_beta: int,
    rng: np.random.Generator,
    chunk: int = 5000,
    progress: bool = False,
    sampling: ErrorSamplingConfig = ErrorSamplingConfig(),
    with_saturation: bool = False,
) -> tuple[np.ndarray, ...]:
    """Draw ``n`` prediction-error samples for ``controller`` on ``plant``.

    Args:
        controller: implements reset / observe / plan / advance (docs/interfaces.md).
        plant: the plant (sample_initial_states, divergence_bound, target_state, rollout).
        n: number of samples (>= 1); max_beta: largest AoI (>= 2; max_beta - 1 prediction steps).
        rng: the generator of the states x_last; same seed -> same samples.
        chunk: simulations per batch.
        sampling: how x_last is drawn (:class:`ErrorSamplingConfig`).
        with_saturation: also return ``saturated`` (M,) bool: every planned action
            component sat at ``plant.control_low/high`` or at the monotone branch's
            limits ``plant.monotone_control_low/high`` over all beta - 1 prediction
            steps (the whole window driven by the same bang input).

    From ceil(n / (max_beta - 1)) states x_last (:func:`sample_x_last`) the controller plans
    max_beta - 1 actions (reset at x_last, then ``plan``); its own open-loop belief under
    those actions (``advance`` without delivered states) gives x_hat, MuJoCo
    (``plant.rollout``) the true x under the same actions. Each trajectory gives one sample
    per AoI beta = 2..max_beta (after beta - 1 prediction steps), so M >= n before dropping.

    Returns:
        (x_norm (M,), beta (M,), error (M,)): ||x_last - x0||, the AoI beta in 2..max_beta,
        and ||x_hat - x|| after beta - 1 prediction steps; samples with a non-finite true
        state are dropped; with ``with_saturation`` a fourth array ``saturated`` (M,) bool.
    """
    from wncs_mj.progress import progress as tqdm

    check_int("samples n", n, low=1)
    check_int("max_beta", max_beta, low=2)
    check_int("chunk", chunk, low=1)
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng={rng!r}: accepted a numpy.random.Generator")
    max_beta = int(max_beta)
    steps = max_beta - 1
    n_traj = -(-int(n) // steps)
    x_last = sample_x_last(plant, rng, n_traj, sampling)
    D = plant.state_dim
    err = np.empty((n_traj, steps))
    sat = np.zeros((n_traj, steps), dtype=bool)
    # the limits a plan can sit at: the admissible range, and the monotone branch of h
    # (where a controller clips to it)
    limits = [(np.asarray(getattr(plant, f"{k}_low"), float), np.asarray(getattr(plant, f"{k}_high"), float))
              for k in ("control", "monotone_control") if hasattr(plant, f"{k}_low")]
    with tqdm(total=n_traj, desc="prediction errors", unit="traj", disable=not progress, fine=True) as bar:
        for s in range(0, n_traj, chunk):
            xs = x_last[s : s + chunk]
            m = xs.shape[0]
            controller.reset(xs)
            u = np.asarray(controller.plan(steps), dtype=np.float64)  # (m, steps, D')
            x_hat = np.empty((m, steps, D))
            none = np.zeros(m, dtype=bool)
            for k in range(steps):
                controller.advance(u[:, k])
                x_hat[:, k] = controller.observe(xs, none)
            x_true = plant.rollout(xs, u)[:, 1:]
            if limits:
                at_limit = np.all(np.any([(np.abs(u - lo) <= 1e-9 * np.maximum(hi - lo, 1.0))
                                          | (np.abs(u - hi) <= 1e-9 * np.maximum(hi - lo, 1.0))
                                          for lo, hi in limits], axis=0), axis=2)  # (m, steps)
                sat[s : s + m] = np.logical_and.accumulate(at_limit, axis=1)
            with np.errstate(invalid="ignore", over="ignore"):
                err[s : s + m] = np.linalg.norm(x_hat - x_true, axis=2)
            bar.update(m)
    x_norm = np.repeat(np.linalg.norm(x_last - plant.target_state, axis=1), steps)
    beta = np.tile(np.arange(2, max_beta + 1, dtype=np.float64), n_traj)
    err = err.reshape(-1)
    keep = np.isfinite(err) & np.isfinite(x_norm)
    if with_saturation:
        return x_norm[keep], beta[keep], err[keep], sat.reshape(-1)[keep]
    return x_norm[keep], beta[keep], err[keep]
