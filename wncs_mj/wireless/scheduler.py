"""Lyapunov drift-plus-penalty scheduler of the sensor-controller link.

Paper section IV-B, eq. ``final_problem``. Each step and each simulation solve

    minimise   f(a, G) = V G + Q (a - G) - p_b (a p_SC + p_s) + beta_{t-1} (1 - a)
    over       a in {0, 1},  a <= G <= 1
    subject to (1 - a) E_hat(||x_last||, beta_t) <= delta,   a p_SC <= p_b,

with beta_t = 1 + (1 - a) beta_{t-1}; so the error constraint only binds a = 0, where
it reads E_hat(||x_last||, beta_{t-1} + 1) <= delta (the caller passes that value as
``error_if_skip``). lambda is a cost weight of the evaluation, not part of this.

Exact solver (:meth:`LyapunovScheduler.schedule`, vectorised; its terms come from
:func:`decision_terms`, which the multi-loop scheduler shares): f is linear in G, so
for each a the best G in [a, 1] is an end point:

    a = 0:  G = 0 if V - Q >= 0 else 1;   f0 = min(0, V - Q) + beta_{t-1} - p_b p_s
    a = 1:  G = 1;                        f1 = V - p_b (p_SC + p_s)

The comparison is exact, on the difference written so that the common terms cancel
before rounding:

    f0 - f1 = (min(0, V - Q) + beta_{t-1} - V) + p_b p_SC

(p_b p_s is in both and drops out). The bracket is exact for the integer AoI and a queue
at or below V, so a term p_b p_SC as small as the smallest positive double still decides
(a tolerance would have to stay below it: the old relative 1e-9 (1 + |f0| + |f1|), about
2e-8, exceeded p_b p_SC <= 3.4e-8 W and flipped decisions, and so the period, with
p_SC). Only an exact tie f0 = f1 goes to a = 0, and ties in G (V = Q) to the smaller G:
never spend energy or queue service for nothing. If neither a is feasible
(the error bound needs a transmission the battery cannot pay for) the fallback is
a = 0 with its best G, flagged ``infeasible``: nothing can be sent.

Reference (:meth:`LyapunovScheduler.schedule_cvxpy`, one instance, cvxpy with DPP
parameters built once): the paper's relaxation a in [0, 1], G in [a, 1]. The error
constraint at fractional a uses the paper's substitution beta_t(a) = 1 + (1 - a) beta,
beta = beta_{t-1}: with the degree-2 model E_hat = alpha . [r, b, r^2, b^2, r b],
g(a) = E_hat(r, beta_t(a)) - delta = c1 a^2 + c2 a + c3 with

    c1 = alpha4 beta^2
    c2 = -beta (alpha2 + 2 alpha4 (1 + beta) + alpha5 r)
    c3 = E_hat(r, 1 + beta) - delta.

g(1) = E_hat(r, 1) - delta, but at a = 1 the binary constraint is void (the state is
delivered, the error is 0); to make the relaxation contain both binary points we add
the linear term -a max(0, g(1)) (i.e. c2 -= max(0, g(1))), which changes nothing where
the one-step error E_hat(r, 1) already meets delta. If c1 >= 0 the constraint is convex
and used as is (c1 a^2 via cp.square). If c1 < 0 it is the paper's LMI/SDP form: lift
A ~ a^2 with [[A, a], [a, 1]] >= 0 (PSD, i.e. A >= a^2) and A <= a (valid on [0, 1]),
and impose c1 A + c2 a + c3 <= 0; its feasible a are exactly those under the secant of
g on [0, 1], the convex hull of {a in [0, 1] : g(a) <= 0}. Degrees 1 and 3 use the
secant through the binary end points (c1 = 0), as does a degree-2 model queried beyond
its fitted range. The battery constraint is a <= p_b/p_SC.

How the two relate: the relaxed objective is linear in (a, G) and the relaxed feasible
a form an interval I containing every binary-feasible a, so its optimum lies at an end
point of I and is a lower bound of the binary optimum. If both a = 0 and a = 1 are
feasible, I = [0, 1] and the optima coincide (same a, same objective). The relaxed a
is fractional only when a constraint cuts [0, 1]: the error bound (I = [r0, 1]) or the
battery (I = [0, p_b/p_SC]); the binary solution is then the one feasible binary
end point (rounding rule: round to the feasible binary vertex; none -> fallback).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_finite

if TYPE_CHECKING:  # pragma: no cover
    from wncs_mj.koopman.error_model import PredictionErrorModel

__all__ = [
    "DecisionTerms",
    "LyapunovScheduler",
    "RelaxedDecision",
    "ScheduleDecision",
    "SchedulerConfig",
    "decision_terms",
    "error_constraint_coefficients",
    "SlackBoundPrediction",
    "slack_bound_prediction",
]


@dataclass(frozen=True)
class SchedulerConfig:
    """Drift-plus-penalty weights.

    Attributes:
        V: penalty weight V >= 0 on E[Gamma] (paper: 10).
        delta: prediction-error threshold delta > 0 (state-norm units; paper: 0.3).
    """

    V: float = 10.0
    delta: float = 0.3

    def __post_init__(self) -> None:
        check_finite("V", self.V, low=0.0)
        check_finite("delta", self.delta, low=0.0, low_open=True)


@dataclass(frozen=True)
class RowWeights:
    """Drift-plus-penalty weights per simulation, (N,) float64 each, for evaluations of
    different V or delta stacked into one batch (:func:`wncs_mj.loop.closed_loop.run_stacked`):
    row i decides exactly as a :class:`SchedulerConfig` with V[i], delta[i] would."""

    V: np.ndarray
    delta: np.ndarray

    @classmethod
    def of(cls, configs: list[SchedulerConfig], rows: list[int]) -> "RowWeights":
        """configs[k]'s weights on rows[k] consecutive simulations."""
        return cls(V=np.concatenate([np.full(n, float(c.V)) for c, n in zip(configs, rows)]),
                   delta=np.concatenate([np.full(n, float(c.delta)) for c, n in zip(configs, rows)]))


class ScheduleDecision(NamedTuple):
    """Per-simulation decision, each (N,).

    a: bool, schedule the SC transmission. gamma: Gamma_t in [a, 1].
    objective: f(a, Gamma) of the chosen point. infeasible: no a met both constraints
    (the fallback a = 0 was taken). unbounded_a: the a the scheduler would choose with
    the error constraint removed (E_hat := 0), so ``a & ~unbounded_a`` are the
    transmissions the error bound forced (None where not computed).
    """

    a: np.ndarray
    gamma: np.ndarray
    objective: np.ndarray
    infeasible: np.ndarray
    unbounded_a: np.ndarray | None = None


class RelaxedDecision(NamedTuple):
    """cvxpy reference for one instance. a, gamma in [0, 1]; status is cvxpy's."""

    a: float
    gamma: float
    objective: float
    status: str


def error_constraint_coefficients(
    model: "PredictionErrorModel", x_norm: float, aoi_prev: float, delta: float
) -> tuple[float, float, float]:
    """(c1, c2, c3) of the relaxed error constraint c1 a^2 + c2 a + c3 <= 0 (module doc).

    For the degree-2 model these are the paper's coefficients of
    E_hat(r, 1 + (1 - a) beta) - delta (with the a = 1 correction); for other degrees,
    and for a degree-2 model queried beyond its fitted range (where E_hat carries its
    edge value and is no longer the polynomial), the secant through a = 0 and a = 1 (c1 = 0).
    """
    r = float(x_norm)
    beta = float(aoi_prev)
    g0 = float(model.predict(np.array([r]), np.array([1.0 + beta]))[0]) - delta
    g1 = float(model.predict(np.array([r]), np.array([1.0]))[0]) - delta
    inside = (model.x_norm_range is None or r <= model.x_norm_range[1]) and (
        model.beta_range is None or 1.0 + beta <= model.beta_range[1])
    if model.degree == 2 and inside:
        al1, al2, al3, al4, al5 = model.coefficients
        c1 = al4 * beta**2
        c2 = -beta * (al2 + 2.0 * al4 * (1.0 + beta) + al5 * r)
        # exact polynomial (not clipped at 0) so c1 + c2 + c3 = poly(r, 1) - delta
        c3 = al1 * r + al2 * (1 + beta) + al3 * r**2 + al4 * (1 + beta) ** 2 + al5 * r * (1 + beta) - delta
        g1_poly = c1 + c2 + c3
        c2 -= max(0.0, g1_poly)
        return c1, c2, c3
    g1c = min(g1, 0.0)
    return 0.0, g1c - g0, g0


class DecisionTerms(NamedTuple):
    """Both candidate points of eq. final_problem, elementwise (any common shape).

    gamma0: the best Gamma at a = 0 (0 if V >= Q, else 1). f0, f1: f at (0, gamma0) and
    at (1, 1). gain: f0 - f1 written so that the common terms cancel before rounding
    (module doc); a = 1 is strictly better iff gain > 0. ok0: a = 0 meets the error
    bound (error_if_skip <= delta). ok1: a = 1 is affordable (p_SC <= p_b).
    """

    gamma0: np.ndarray
    f0: np.ndarray
    f1: np.ndarray
    gain: np.ndarray
    ok0: np.ndarray
    ok1: np.ndarray

    def decision(self, a: np.ndarray) -> ScheduleDecision:
        """The decision that sends where ``a`` (bool, same shape): Gamma = 1 and f1 there,
        gamma0 and f0 elsewhere; ``infeasible`` where neither a meets both constraints."""
        return ScheduleDecision(a=a, gamma=np.where(a, 1.0, self.gamma0), objective=np.where(a, self.f1, self.f0),
                                infeasible=~self.ok0 & ~self.ok1)


def decision_terms(
    queue: np.ndarray,
    battery_j: np.ndarray,
    aoi_prev: np.ndarray,
    sc_power_w: np.ndarray,
    sensing_j: np.ndarray,
    error_if_skip: np.ndarray,
    config: SchedulerConfig | RowWeights,
) -> DecisionTerms:
    """:class:`DecisionTerms` of already validated float arrays of one broadcast shape
    (units and meanings as in :meth:`LyapunovScheduler.schedule`); ``config`` a
    :class:`SchedulerConfig`, or :class:`RowWeights` (V and delta per simulation)."""
    q, pb, beta, p_sc, p_s = queue, battery_j, aoi_prev, sc_power_w, sensing_j
    V = config.V if isinstance(config, RowWeights) else float(config.V)
    slope = V - q  # coefficient of Gamma
    gamma0 = np.where(slope >= 0, 0.0, 1.0)
    f0 = np.minimum(slope, 0.0) + beta - pb * p_s
    f1 = V - pb * (p_sc + p_s)
    gain = (np.minimum(slope, 0.0) + beta - V) + pb * p_sc  # f0 - f1, exactly (module doc)
    return DecisionTerms(gamma0=gamma0, f0=f0, f1=f1, gain=gain, ok0=error_if_skip <= config.delta, ok1=p_sc <= pb)


class SlackBoundPrediction(NamedTuple):
    """What eq. final_problem implies where the error bound never binds
    (:func:`slack_bound_prediction`).

    send_age: k, the AoI beta_{t-1} at which the sensor sends (steps). period_steps: the
    mean steps between deliveries, k - 1 + 1/(1 - O). peak_aoi_mean, peak_aoi_var: the AoI
    just before a delivery (steps, steps^2): the period's mean and variance
    O / (1 - O)^2. sends_per_step: transmissions per step, (1/(1 - O)) / period.
    """

    send_age: int
    period_steps: float
    peak_aoi_mean: float
    peak_aoi_var: float
    sends_per_step: float


def slack_bound_prediction(V: float, loss: float, battery_times_power: float = 0.0) -> SlackBoundPrediction:
    """The paper's scheduler in closed form with the error bound slack (E_hat <= delta).

    Sending needs Gamma = 1, so the queue Q_{t+1} = max(Q_t - Gamma_t, 0) + a_t never
    exceeds 1 and, for V >= 1, drops out (min(0, V - Q) = 0). The choice is then a = 1
    iff f0 - f1 = beta_{t-1} - V + p_b p_SC > 0 (module doc): the sensor sends once the AoI
    reaches k, the least integer above V - p_b p_SC, and again every step until a packet
    arrives. With each packet lost independently with probability O, a period between
    deliveries is k - 1 + G steps, G ~ Geometric(1 - O) sends (renewal-reward gives the
    rate). So N ~ T (1/(1 - O)) / (k - 1 + 1/(1 - O)): V = 20, T = 1000 gives 50 at O -> 0
    and 55.2 at O = 0.1, the AoI just before a delivery ~ k - 1 + 1/(1 - O).

    Args:
        V: penalty weight (>= 1).
        loss: O in [0, 1), the probability a sent packet is lost.
        battery_times_power: p_b p_SC in [0, 1] (the battery term, J x W). 0 (default)
            stands for the limit p_b p_SC -> 0+ of the paper's tiny SC power: the send age
            is then V for an integer V (beta > V - eps), floor(V) + 1 otherwise.
    """
    V = check_finite("V", V, 1.0)
    O = check_finite("loss", loss, 0.0, 1.0, high_open=True)
    c = check_finite("battery_times_power", battery_times_power, 0.0, 1.0)
    threshold = V - c
    k = int(math.floor(threshold)) + 1
    if c == 0.0 and float(threshold).is_integer():
        k = int(threshold)  # p_b p_SC -> 0+: beta > V - eps, so beta = V sends
    sends = 1.0 / (1.0 - O)
    period = k - 1 + sends
    return SlackBoundPrediction(send_age=k, period_steps=period, peak_aoi_mean=period,
                                peak_aoi_var=O / (1.0 - O) ** 2, sends_per_step=sends / period)


class LyapunovScheduler:
    """Exact vectorised drift-plus-penalty scheduler, with a cvxpy reference."""

    def __init__(self, config: SchedulerConfig) -> None:
        if not isinstance(config, SchedulerConfig):
            raise ConfigError(f"config={config!r} is not a SchedulerConfig")
        self.config = config
        self._cvx: dict[str, object] | None = None

    # -- exact ------------------------------------------------------------------
    def schedule(
        self,
        queue: np.ndarray,
        battery_j: np.ndarray,
        aoi_prev: np.ndarray,
        sc_power_w: np.ndarray | float,
        sensing_j: np.ndarray | float,
        error_if_skip: np.ndarray,
    ) -> ScheduleDecision:
        """Exact solution of eq. final_problem for N simulations.

        Args:
            queue: (N,) Q_t >= 0.
            battery_j: (N,) p_b,t >= 0 (J).
            aoi_prev: (N,) beta_{t-1} >= 1 (steps).
            sc_power_w: scalar or (N,) p_SC,t >= 0, the energy of one SC transmission (J).
            sensing_j: scalar or (N,) p_s >= 0 (J).
            error_if_skip: (N,) E_hat(||x_last||, beta_{t-1} + 1); +inf forces a = 1.
        """
        q0 = np.asarray(queue, dtype=float)
        if q0.ndim != 1:
            raise ConfigError(f"queue has shape {q0.shape}; accepted: (N,)")
        n = q0.shape[0]
        q = _vec("queue", q0, n)
        pb = _vec("battery_j", battery_j, n)
        beta = _vec("aoi_prev", aoi_prev, n)
        p_sc = _vec("sc_power_w", sc_power_w, n)
        p_s = _vec("sensing_j", sensing_j, n)
        err = np.asarray(error_if_skip, dtype=float)
        if err.shape != (n,):
            raise ConfigError(f"error_if_skip has shape {err.shape}; accepted: ({n},)")
        if np.isnan(err).any():
            raise ConfigError("error_if_skip has NaN entries; accepted: numbers or +inf")
        t = decision_terms(q, pb, beta, p_sc, p_s, err, self.config)
        prefer1 = t.gain > 0.0  # f0 - f1 > 0, exactly (module doc)
        a = t.ok1 & (~t.ok0 | prefer1)
        # without the error constraint a = 0 is always allowed (delta > 0 = E_hat)
        return t.decision(a)._replace(unbounded_a=t.ok1 & prefer1)

    # -- cvxpy reference ---------------------------------------------------------
    def _build_cvxpy(self) -> dict[str, object]:
        import cvxpy as cp

        def build(sdp: bool) -> dict[str, object]:
            a = cp.Variable(name="a")
            g = cp.Variable(name="gamma")
            p = {
                "c_gamma": cp.Parameter(name="c_gamma"),
                "c_a": cp.Parameter(name="c_a"),
                "const": cp.Parameter(name="const"),
                "a_max": cp.Parameter(name="a_max"),
                "c2": cp.Parameter(name="c2"),
                "c3": cp.Parameter(name="c3"),
            }
            cons = [a >= 0, a <= 1, g >= a, g <= 1, a <= p["a_max"]]
            if sdp:
                p["c1"] = cp.Parameter(name="c1", nonpos=True)
                lift = cp.Variable((2, 2), symmetric=True, name="lift")  # [[A, a], [a, 1]]
                cons += [lift >> 0, lift[0, 1] == a, lift[1, 1] == 1, lift[0, 0] <= a]
                cons += [p["c1"] * lift[0, 0] + p["c2"] * a + p["c3"] <= 0]
            else:
                p["c1"] = cp.Parameter(name="c1", nonneg=True)
                cons += [p["c1"] * cp.square(a) + p["c2"] * a + p["c3"] <= 0]
            obj = cp.Minimize(p["c_gamma"] * g + p["c_a"] * a + p["const"])
            prob = cp.Problem(obj, cons)
            if not prob.is_dcp(dpp=True):  # a programming error, not a user error
                raise RuntimeError("scheduler reference problem is not DPP")
            return {"problem": prob, "a": a, "gamma": g, "params": p}

        return {"convex": build(False), "sdp": build(True)}

    def schedule_cvxpy(
        self,
        queue: float,
        battery_j: float,
        aoi_prev: float,
        sc_power_w: float,
        sensing_j: float,
        x_norm: float,
        error_model: "PredictionErrorModel",
        solver: str = "CLARABEL",
    ) -> RelaxedDecision:
        """Solve the relaxed problem for one instance with cvxpy (reference, ~ms).

        The error constraint is c1 a^2 + c2 a + c3 <= 0 from
        :func:`error_constraint_coefficients`; convex form if c1 >= 0, the paper's
        SDP (LMI) form if c1 < 0. Infeasible instances return NaNs and cvxpy's status.
        """
        if self._cvx is None:
            self._cvx = self._build_cvxpy()
        V = float(self.config.V)
        q, pb, beta = float(queue), float(battery_j), float(aoi_prev)
        p_sc, p_s = float(sc_power_w), float(sensing_j)
        c1, c2, c3 = error_constraint_coefficients(error_model, x_norm, beta, self.config.delta)
        form = self._cvx["sdp" if c1 < 0 else "convex"]
        params = form["params"]
        params["c_gamma"].value = V - q
        params["c_a"].value = q - pb * p_sc - beta
        params["const"].value = beta - pb * p_s
        params["a_max"].value = 1.0 if p_sc <= pb else pb / p_sc
        params["c1"].value = c1
        params["c2"].value = c2
        params["c3"].value = c3
        prob = form["problem"]
        prob.solve(solver=solver)
        if prob.status not in ("optimal", "optimal_inaccurate"):
            return RelaxedDecision(float("nan"), float("nan"), float("nan"), str(prob.status))
        return RelaxedDecision(float(form["a"].value), float(form["gamma"].value), float(prob.value), str(prob.status))


def _vec(name: str, value: np.ndarray | float, n: int) -> np.ndarray | np.float64:
    """``value`` checked finite and >= 0: an (N,) float array, or a numpy float64 scalar for
    a Python number (it broadcasts in the arithmetic to the same values a broadcast array
    gives, and its comparisons give numpy bools; the loop passes the link energies as
    scalars, and ``np.broadcast_to`` plus array checks cost more than the decision itself
    at N = 100)."""
    if isinstance(value, (float, int)) and not isinstance(value, bool):
        v = float(value)
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"{name} has negative or non-finite entries; accepted: finite numbers >= 0")
        return np.float64(v)
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        try:
            arr = np.broadcast_to(arr, (n,))
        except ValueError:
            raise ConfigError(f"{name} has shape {arr.shape}; accepted: a scalar or ({n},)") from None
    # min() is NaN if any entry is NaN; finite and >= 0 iff 0 <= min and max < inf.
    if n and not (arr.min() >= 0 and arr.max() < np.inf):
        raise ConfigError(f"{name} has negative or non-finite entries; accepted: finite numbers >= 0")
    return arr
