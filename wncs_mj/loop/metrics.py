"""Per-method summary numbers of a closed-loop trace.

Each metric is computed per simulation and then averaged over the N simulations.
A diverged simulation is frozen (see :mod:`wncs_mj.loop.trace`): its time averages run
over the steps it ran (``diverged_at`` of them), its counts over those steps, it is
never stabilised, and it is counted in ``diverged``. A simulation that diverged before
its first step contributes zero to counts and is left out of the time averages.

Keys (units):
    total_cost: the paper's eq. (mainProblem), (1/T)(sum_t J_t + lambda sum_t a_t),
        J_t on (x_tilde, u_applied).
    control_cost: (1/T) sum_t J_t.
    true_cost: (1/T) sum_t of the stage cost on the true state x_t and u_applied.
    sc_scheduled: number of steps with a_t = 1 per simulation.
    sc_delivered: number of state packets received per simulation.
    aoi_mean, aoi_var: time mean and time variance of the AoI beta_t (steps).
    peak_aoi_mean, peak_aoi_var: mean and variance of the AoI just before each
        delivery (beta_{t-1} at delivered steps, i.e. the inter-delivery interval);
        the quantity the paper's AoI table reports (its mean ~ T / deliveries).
    ca_failures: number of command packets lost per simulation.
    stabilised_fraction: fraction of simulations with ``plant.is_stabilised`` and not
        diverged.
    diverged: number of diverged simulations (not averaged).
    battery_min: the lowest battery level (J) over the run.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wncs_mj.loop.trace import Trace

METRIC_KEYS: tuple[str, ...] = (
    "total_cost", "control_cost", "true_cost", "sc_scheduled", "sc_delivered",
    "aoi_mean", "aoi_var", "peak_aoi_mean", "peak_aoi_var", "ca_failures",
    "stabilised_fraction", "diverged", "battery_min",
)


def _nanmean(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


def compute_metrics(trace: Trace, lam: float, stage_cost_true: np.ndarray,
                    stabilised: np.ndarray) -> dict[str, float]:
    """Summarise one method's trace.

    Args:
        trace: the method's arrays.
        lam: lambda, the weight of the transmission count in the total cost.
        stage_cost_true: (N, T) stage cost on (x_true[:, :T], u_applied), NaN where
            not run.
        stabilised: (N,) bool ``plant.is_stabilised(trace.x_true)``.

    Returns:
        ``{key: value}`` for every key in :data:`METRIC_KEYS`.
    """
    ran = trace.ran_mask()
    n_run = trace.steps_run()
    has = n_run > 0
    denom = np.maximum(n_run, 1).astype(float)

    cost = np.where(ran, trace.cost, 0.0)
    sched = trace.scheduled & ran
    deliv = trace.sc_delivered & ran
    ca_fail = (~trace.ca_delivered) & ran
    true_c = np.where(ran, stage_cost_true, 0.0)

    control = cost.sum(1) / denom
    total = (cost.sum(1) + lam * sched.sum(1)) / denom
    true = true_c.sum(1) / denom

    aoi = np.where(ran, trace.aoi, np.nan)
    with np.errstate(invalid="ignore"):
        aoi_mean = np.nanmean(np.where(has[:, None], aoi, 0.0), axis=1)
        aoi_var = np.nanvar(np.where(has[:, None], aoi, 0.0), axis=1)
    # AoI just before each delivery: beta_{t-1}, with beta_{-1} = 1 (the sensor's start).
    prev = np.concatenate([np.ones((trace.sims, 1)), trace.aoi[:, :-1]], axis=1)
    peak_means, peak_vars = [], []
    for n in range(trace.sims):
        vals = prev[n][deliv[n]]
        if vals.size:
            peak_means.append(vals.mean())
            peak_vars.append(vals.var())

    diverged = trace.diverged_at >= 0
    battery_min = np.nanmin(trace.battery_j, axis=1)

    return {
        "total_cost": _nanmean(total[has]),
        "control_cost": _nanmean(control[has]),
        "true_cost": _nanmean(true[has]),
        "sc_scheduled": float(sched.sum(1).mean()),
        "sc_delivered": float(deliv.sum(1).mean()),
        "aoi_mean": _nanmean(aoi_mean[has]),
        "aoi_var": _nanmean(aoi_var[has]),
        "peak_aoi_mean": _nanmean(np.asarray(peak_means)),
        "peak_aoi_var": _nanmean(np.asarray(peak_vars)),
        "ca_failures": float(ca_fail.sum(1).mean()),
        "stabilised_fraction": float(np.mean(np.asarray(stabilised, bool) & ~diverged)),
        "diverged": float(diverged.sum()),
        "battery_min": _nanmean(battery_min),
    }


def per_simulation(trace: Trace, lam: float, first_steps: int = 30,
                   window_steps: int = 300) -> dict[str, Any]:
    """Per-simulation numbers of one method's trace (the experiments' input).

    Args:
        trace: one method's trace (arrays of shape (N, T) / (N, T+1)).
        lam: the total cost's weight lambda of the transmission count.
        first_steps: how many initial steps of ``scheduled`` to keep per step.

    Returns:
        ``sims``, ``steps`` and per-simulation lists: ``steps_run_per_sim`` (T, or
        fewer for a diverged simulation), ``sc_rate_per_sim`` (transmissions per step
        run), ``control_cost_per_sim``
        (mean J_t over the steps run), ``total_cost_per_sim`` (control cost + lam
        times transmissions per step), ``sc_count_per_sim``, ``sc_energy_j_per_sim``
        (sum of a_t p_SC: battery energy spent on SC transmissions, J),
        ``sc_packet_power_w`` (mean per-packet transmit power, W, NaN if none sent),
        ``battery_empty_fraction`` (sims whose battery fell below one packet's
        energy), and ``scheduled_first`` (fraction of sims with a_t = 1 for
        t < first_steps), ``aoi_all_mean``/``aoi_all_var`` (AoI over every step run),
        and simulation 0's first ``window_steps`` steps for the a_vs_time figure:
        ``window_scheduled`` (a_t, 0/1), ``window_delivered`` (SC packet delivered,
        0/1), ``window_aoi`` (beta_t, steps) and ``window_diverged_at`` (its
        divergence step, -1 if none).
    """
    cost = np.asarray(trace.cost, float)
    sched = np.asarray(trace.scheduled, bool)
    n, t = sched.shape
    ran = np.arange(t)[None, :] < np.where(np.asarray(trace.diverged_at) < 0, t,
                                           np.asarray(trace.diverged_at))[:, None]
    steps_run = np.maximum(ran.sum(axis=1), 1)
    ctrl = np.where(ran, cost, 0.0).sum(axis=1) / steps_run
    sc_count = (sched & ran).sum(axis=1)
    total = ctrl + lam * sc_count / steps_run
    power = np.asarray(trace.sc_power_w, float)
    sent = sched & ran & np.isfinite(power)
    energy = np.where(sent, power, 0.0).sum(axis=1)
    packet_power = float(power[sent].mean()) if sent.any() else float("nan")
    battery = np.asarray(trace.battery_j, float)
    bmin = np.nanmin(battery, axis=1)
    thresh = packet_power if math.isfinite(packet_power) else 0.0
    k = min(first_steps, t)
    return {
        "sims": int(n),
        "steps": int(t),
        "control_cost_per_sim": ctrl.tolist(),
        "total_cost_per_sim": total.tolist(),
        "sc_count_per_sim": sc_count.astype(int).tolist(),
        "steps_run_per_sim": ran.sum(axis=1).astype(int).tolist(),
        "sc_rate_per_sim": (sc_count / steps_run).tolist(),
        "sc_energy_j_per_sim": energy.tolist(),
        "sc_packet_power_w": packet_power,
        "battery_empty_fraction": float(np.mean(bmin < thresh)) if thresh > 0 else 0.0,
        "scheduled_first": sched[:, :k].mean(axis=0).tolist(),
        "aoi_all_mean": float(np.nanmean(np.where(ran, trace.aoi, np.nan))),
        "aoi_all_var": float(np.nanvar(np.where(ran, trace.aoi, np.nan))),
        "window_scheduled": sched[0, :window_steps].astype(int).tolist(),
        "window_delivered": np.asarray(trace.sc_delivered, bool)[0, :window_steps].astype(int).tolist(),
        "window_aoi": np.asarray(trace.aoi, float)[0, :window_steps].tolist(),
        "window_diverged_at": int(np.asarray(trace.diverged_at)[0]),
    }
