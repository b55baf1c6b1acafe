"""Per-method summary numbers of a closed-loop trace.

Each metric is computed per simulation and then averaged over the N simulations.
A diverged simulation is frozen (see :mod:`wncs_mj.loop.trace`), never stabilised, and
counted in ``diverged``; its counts run over the steps it ran and rates (per step) are
divided by the steps it ran. Its cost time averages depend on ``divergence_cost``
(EvaluationConfig):

- ``hold`` (default): each of the T - steps_run remaining steps costs
  ``trace.tail_cost``, the stage cost of its last finite true state with u = 0, and
  no transmission; every cost average is (1/T) sum over all T steps. So divergence
  costs what the state it reached costs, for the rest of the horizon.
- ``steps_run``: the old averaging over the steps it ran only (a simulation that
  diverged before its first step is left out); this caps a diverging method's cost.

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
        diverged: the settle test (the last 10% of the states within the settle
        tolerance), stricter than the paper's "stable".
    bounded_fraction: fraction of simulations that never left the divergence bound over
        the T steps (not diverged): the paper's "stable" (bounded state and cost), the
        share every "stabilises / stays stable" verdict is judged on.
    diverged: number of diverged simulations (not averaged).
    battery_min: the lowest battery level (J) over the run.
    sc_per_step: transmissions a_t = 1 per step run, averaged over simulations.
    error_bound_share: share of all steps run where E_hat > delta forced the
        transmission (``trace.error_forced``): how often the paper's error constraint
        bound.
    nonaffine_share: share of all applied control entries with
        |h(u) - h'(0) u| > 5% of |h'(0) u| (``trace.nonaffine``): how often the
        control left h's affine range.
    clip_share: share of all applied steps (steps run) on which some entry of the
        applied control sits at its clip bound (``clip_bounds``: the controllers' clip
        under EvaluationConfig ``clip``), i.e. the clip changed the controller's u
        (saturation); NaN without ``clip_bounds``.
    x_norm_median: median of ||x_t - x0|| over every step run of every simulation
        (state units; NaN unless the target x0 is given): the closed loop's typical
        state size, the scale on which the error model's E_hat is read.
    sc_outage_rate: share of scheduled state packets (a_t = 1, steps run) that faded
        out (NaN if none was scheduled): the SC link's measured outage
        (``trace.sc_delay`` < 0 at a scheduled step; a late packet is not lost).
    ca_outage_rate: share of steps run whose command packet was lost (fading, forced
        failures, or with CA delay N_c or more steps late: ``trace.ca_delay`` < 0):
        the CA link's measured outage.
    ca_failures_covered: number of CA-failure steps per simulation on which the
        actuator applied a non-zero action (the planned cache within N_c, or B2's held
        action; B1 and an exhausted cache give zero): ca_failures_covered / ca_failures
        is the cache's use share.
    sc_late_share: share of the state packets that reached the controller (fresh or
        stale, pooled over simulations) that came one step late or more (NaN if none
        arrived; 0 without SC delay).
    sc_stale_share: share of the state packets that reached the controller that were
        discarded as stale (``trace.sc_stale``: older than a sample already received
        or arriving with a newer one).
    sc_delay_mean: mean delay (steps) of the state packets that reached the
        controller, pooled (NaN if none).
    ca_delay_mean: mean delay (steps) of the command packets that reached the
        actuator (within N_c steps), pooled (NaN if none).

With packet delays (:mod:`wncs_mj.loop.closed_loop`, "Packet delays") the per-step
receive flags change meaning as follows (without delay they are what they were):
``sc_delivered`` counts the fresh state packets the controller used, at the step they
arrived (not the step they were sent), and the AoI resets to the packet's age + 1 there,
so ``aoi_mean`` and ``peak_aoi_*`` measure the age of the belief's sample; ``ca_failures``
and ``ca_failures_covered`` count the steps on which no fresh command packet arrived (the
actuator fell back on its policy), which with CA delay includes the first delay steps
and reordered packets, while ``ca_outage_rate`` and ``sc_outage_rate`` count packets
lost at send time.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wncs_mj.loop.trace import Trace

METRIC_KEYS: tuple[str, ...] = (
    "total_cost", "control_cost", "true_cost", "sc_scheduled", "sc_delivered",
    "aoi_mean", "aoi_var", "peak_aoi_mean", "peak_aoi_var", "ca_failures",
    "stabilised_fraction", "bounded_fraction", "diverged", "battery_min", "sc_per_step", "error_bound_share",
    "nonaffine_share", "clip_share", "x_norm_median", "sc_outage_rate", "ca_outage_rate", "ca_failures_covered",
    "sc_late_share", "sc_stale_share", "sc_delay_mean", "ca_delay_mean",
)

def metric_descriptions() -> dict[str, str]:
    """``{metric key: its description}`` for every key of :data:`METRIC_KEYS`, read from
    this module's docstring ("Keys (units)", the one place each metric is described; the
    documentation's metrics table is generated from it). A key sharing an entry with
    another (``aoi_mean, aoi_var: ...``) gets that entry."""
    import re

    text = (__doc__ or "").split("Keys (units):", 1)[1].split("\n\n", 1)[0]
    out: dict[str, str] = {}
    key = r"[a-z][a-z0-9_]*(?:, [a-z][a-z0-9_]*)*"
    for m in re.finditer(rf"^    ({key}): (.*?)(?=^    {key}: |\Z)", text, re.S | re.M):
        desc = " ".join(m.group(2).split())
        for key in (k.strip() for k in m.group(1).split(",")):
            out[key] = desc
    missing = [k for k in METRIC_KEYS if k not in out]
    if missing:  # pragma: no cover  (tests/test_loop.py keeps the docstring complete)
        raise RuntimeError(f"metrics without a description in wncs_mj.loop.metrics: {missing}")
    return {k: out[k] for k in METRIC_KEYS}


DIVERGENCE_COST_MODES: tuple[str, ...] = ("hold", "steps_run")
"""Accepted ``divergence_cost`` values (see the module docstring)."""


def _check_mode(divergence_cost: str) -> None:
    if divergence_cost not in DIVERGENCE_COST_MODES:
        from wncs_mj.errors import ConfigError
        raise ConfigError(f"divergence_cost={divergence_cost!r}: accepted are "
                          f"{', '.join(DIVERGENCE_COST_MODES)}")


def summed_steps(stored: int, horizon: int) -> int:
    """The L, ``stored`` <= L <= ``horizon``, for which numpy's row sum of L steps is the
    row sum of all ``horizon`` bit for bit where the steps past ``stored`` hold zeros.

    numpy sums a contiguous row pairwise: a row of n > 128 entries is split at
    n // 2 rounded down to a multiple of 8 and the halves are summed apart. The leading
    block that holds the first ``stored`` entries sums alone, and every block after it
    adds an exact zero. (A test checks this against the full sums, so a numpy that sums
    otherwise shows.)"""
    n = int(horizon)
    while n > 128:
        half = n // 2
        half -= half % 8
        if stored > half:
            break
        n = half
    return n


def over_horizon(trace: Trace, per_step: np.ndarray, fill: float | np.ndarray) -> np.ndarray:
    """(N, L, ...) ``per_step`` (N, S, ...) of a trace storing S < T steps, ``fill`` (a
    scalar, or (N,) one per simulation) appended to :func:`summed_steps` L steps: its row
    sums, means and variances over the steps (NaN ``fill`` for the nan* ones) are those of
    the T-step trace bit for bit. ``per_step`` itself where all T are stored."""
    s, t = trace.stored_steps, trace.steps
    if s == t:
        return per_step
    per_step = np.asarray(per_step)
    fill = np.asarray(fill, dtype=per_step.dtype).reshape((-1, 1) + (1,) * (per_step.ndim - 2))
    extra = np.broadcast_to(fill, (per_step.shape[0], summed_steps(s, t) - s) + per_step.shape[2:])
    return np.concatenate([per_step, extra], axis=1)


def time_averages(trace: Trace, per_step: np.ndarray, divergence_cost: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-simulation time average of a per-step cost and which simulations count.

    Args:
        trace: the trace (its ``diverged_at``, ``tail_cost``).
        per_step: (N, S) cost per step over the S stored steps (NaN where not run).
        divergence_cost: ``hold`` or ``steps_run`` (module docstring).

    Returns:
        ((N,) averages, (N,) bool: the simulation enters the mean over simulations).
    """
    _check_mode(divergence_cost)
    ran = trace.ran_mask()
    n_run = trace.steps_run()
    run_sum = over_horizon(trace, np.where(ran, per_step, 0.0), 0.0).sum(axis=1)
    if divergence_cost == "steps_run":
        return run_sum / np.maximum(n_run, 1), n_run > 0
    tail = np.where(n_run < trace.steps, np.asarray(trace.tail_cost, float) * (trace.steps - n_run), 0.0)
    return (run_sum + tail) / trace.steps, np.ones(trace.sims, dtype=bool)


def shares(trace: Trace) -> tuple[np.ndarray, np.ndarray]:
    """Per-simulation (N,) ``error_bound_share`` (forced steps / steps run) and
    ``nonaffine_share`` (non-affine control entries / applied entries); NaN where a
    simulation ran no step."""
    ran = trace.ran_mask()
    n_run = trace.steps_run().astype(float)
    du = trace.nonaffine.shape[2]
    with np.errstate(invalid="ignore", divide="ignore"):
        forced = (trace.error_forced & ran).sum(axis=1) / n_run
        nonaff = (trace.nonaffine & ran[:, :, None]).sum(axis=(1, 2)) / (n_run * du)
    return np.where(n_run > 0, forced, np.nan), np.where(n_run > 0, nonaff, np.nan)


def delivery_share(trace: Trace) -> float:
    """The share of steps run, over all simulations, on which a state reached the
    controller (``sc_delivered``): the link the settle test's noise floor is judged over
    (:meth:`wncs_mj.plants.plant.Plant.settle_noise_floor`). 1.0 where no step ran."""
    ran = trace.ran_mask()
    steps = int(ran.sum())
    return float((trace.sc_delivered[:, :ran.shape[1]] & ran).sum()) / steps if steps else 1.0


CLIP_RTOL: float = 1e-6
"""An applied entry within this relative distance of its clip bound counts as clipped
(the controllers clip in float32; the bounds are float64)."""


def clipped_steps(trace: Trace, clip_bounds: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(N, T) bool: the applied control ``trace.u_applied`` (N, T, D') has an entry at its
    clip bound (low (D',) or high (D',), within :data:`CLIP_RTOL`) on a step run."""
    low, high = (np.asarray(b, dtype=np.float64) for b in clip_bounds)
    u = trace.u_applied
    with np.errstate(invalid="ignore"):
        at = ((u <= low + CLIP_RTOL * np.maximum(1.0, np.abs(low)))
              | (u >= high - CLIP_RTOL * np.maximum(1.0, np.abs(high))))
    return at.any(axis=2) & trace.ran_mask()


def arrived_packets(delay: np.ndarray, steps_run: np.ndarray) -> np.ndarray:
    """(N, T) bool: the packet sent at step t (``delay`` (N, T) >= 0, -1 none sent)
    arrived at step t + delay while its simulation still ran (``steps_run`` (N,))."""
    t = np.arange(delay.shape[1])[None, :]
    return (delay >= 0) & (t + delay < np.asarray(steps_run)[:, None])


def _share(part: float, whole: float) -> float:
    return float(part) / float(whole) if whole else float("nan")


def _nanmean(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


def compute_metrics(trace: Trace, lam: float, stage_cost_true: np.ndarray,
                    stabilised: np.ndarray, divergence_cost: str = "hold",
                    target: np.ndarray | None = None,
                    clip_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, float]:
    """Summarise one method's trace.

    Args:
        trace: the method's arrays.
        lam: lambda, the weight of the transmission count in the total cost.
        stage_cost_true: (N, S) stage cost on (x_true[:, :S], u_applied) over the S
            stored steps (S = T unless every simulation froze early), NaN where not run.
        stabilised: (N,) bool ``plant.is_stabilised(trace.x_true, noise_std)``.
        divergence_cost: ``hold`` (default) or ``steps_run`` (module docstring).
        target: (D,) the target state x0 for ``x_norm_median`` (None: NaN).
        clip_bounds: (low (D',), high (D',)) the controllers' clip bounds for
            ``clip_share`` (None: NaN).

    Returns:
        ``{key: value}`` for every key in :data:`METRIC_KEYS`: on a trace that stores
        S < T steps (:mod:`wncs_mj.loop.trace`, "Stored steps") the same numbers bit for
        bit as on its :meth:`Trace.padded` T steps, read from the S (:func:`over_horizon`).
    """
    ran = trace.ran_mask()
    n_run = trace.steps_run()
    has = n_run > 0
    denom = np.maximum(n_run, 1).astype(float)

    sched = trace.scheduled & ran
    deliv = trace.sc_delivered & ran
    ca_fail = (~trace.ca_delivered) & ran

    control, counts = time_averages(trace, trace.cost, divergence_cost)
    true, _ = time_averages(trace, stage_cost_true, divergence_cost)
    horizon = denom if divergence_cost == "steps_run" else float(trace.steps)
    total = control + lam * sched.sum(1) / horizon
    run_total = float(n_run.sum())

    aoi = np.where(ran, trace.aoi, np.nan)
    aoi_rows = over_horizon(trace, np.where(has[:, None], aoi, 0.0), np.where(has, np.nan, 0.0))
    with np.errstate(invalid="ignore"):
        aoi_mean = np.nanmean(aoi_rows, axis=1)
        aoi_var = np.nanvar(aoi_rows, axis=1)
    # AoI just before each delivery: beta_{t-1}, with beta_{-1} = 1 (the sensor's start).
    prev = np.concatenate([np.ones((trace.sims, 1)), trace.aoi[:, :-1]], axis=1)[:, :trace.stored_steps]
    peak_means, peak_vars = [], []
    for n in range(trace.sims):
        vals = prev[n][deliv[n]]
        if vals.size:
            peak_means.append(vals.mean())
            peak_vars.append(vals.var())

    diverged = trace.diverged_at >= 0
    x_med = float("nan")
    if target is not None and ran.any():
        with np.errstate(over="ignore", invalid="ignore"):
            norms = np.linalg.norm(trace.x_true[:, :-1][ran] - np.asarray(target, float), axis=1)
        x_med = float(np.median(norms))
    battery_min = np.nanmin(trace.battery_j, axis=1)
    sc_in = arrived_packets(trace.sc_delay, n_run)
    ca_in = arrived_packets(trace.ca_delay, n_run)
    n_sc_in = float(sc_in.sum())

    return {
        "total_cost": _nanmean(total[counts]),
        "control_cost": _nanmean(control[counts]),
        "true_cost": _nanmean(true[counts]),
        "sc_scheduled": float(sched.sum(1).mean()),
        "sc_delivered": float(deliv.sum(1).mean()),
        "aoi_mean": _nanmean(aoi_mean[has]),
        "aoi_var": _nanmean(aoi_var[has]),
        "peak_aoi_mean": _nanmean(np.asarray(peak_means)),
        "peak_aoi_var": _nanmean(np.asarray(peak_vars)),
        "ca_failures": float(ca_fail.sum(1).mean()),
        "stabilised_fraction": float(np.mean(np.asarray(stabilised, bool) & ~diverged)),
        "bounded_fraction": float(np.mean(~diverged)),
        "diverged": float(diverged.sum()),
        "battery_min": _nanmean(battery_min),
        "sc_per_step": _nanmean((sched.sum(1) / denom)[has]),
        "error_bound_share": (float((trace.error_forced & ran).sum()) / run_total
                              if run_total else float("nan")),
        "nonaffine_share": (float((trace.nonaffine & ran[:, :, None]).sum())
                            / (run_total * trace.nonaffine.shape[2]) if run_total else float("nan")),
        "clip_share": (float(clipped_steps(trace, clip_bounds).sum()) / run_total
                       if clip_bounds is not None and run_total else float("nan")),
        "x_norm_median": x_med,
        "sc_outage_rate": _share((sched & (trace.sc_delay < 0)).sum(), sched.sum()),
        "ca_outage_rate": _share((ran & (trace.ca_delay < 0)).sum(), run_total),
        "ca_failures_covered": float((ca_fail & np.any(trace.u_applied != 0, axis=2)).sum(1).mean()),
        "sc_late_share": _share((sc_in & (trace.sc_delay >= 1)).sum(), n_sc_in),
        "sc_stale_share": _share(np.where(ran, trace.sc_stale, 0).sum(), n_sc_in),
        "sc_delay_mean": float(trace.sc_delay[sc_in].mean()) if sc_in.any() else float("nan"),
        "ca_delay_mean": float(trace.ca_delay[ca_in].mean()) if ca_in.any() else float("nan"),
    }


def per_simulation(trace: Trace, lam: float, first_steps: int = 30,
                   divergence_cost: str = "hold", window_steps: int = 300) -> dict[str, Any]:
    """Per-simulation numbers of one method's trace (the experiments' input).

    Args:
        trace: one method's trace (arrays of shape (N, T) / (N, T+1)).
        lam: the total cost's weight lambda of the transmission count.
        first_steps: how many initial steps of ``scheduled`` to keep per step.
        divergence_cost: ``hold`` (default) or ``steps_run``: how the cost averages
            treat a diverged simulation (module docstring).

    Returns:
        ``sims``, ``steps`` and per-simulation lists: ``steps_run_per_sim`` (T, or
        fewer for a diverged simulation), ``sc_rate_per_sim`` (transmissions per step
        run), ``control_cost_per_sim`` (time mean of J_t, see ``divergence_cost``),
        ``total_cost_per_sim`` (control cost + lam times
        transmissions over the same horizon), ``error_bound_share_per_sim``,
        ``nonaffine_share_per_sim`` (:func:`shares`), ``sc_count_per_sim``, ``sc_energy_j_per_sim``
        (sum of a_t p_SC: battery energy spent on SC transmissions, J),
        ``sc_packet_power_w`` (mean per-packet transmit power, W, NaN if none sent),
        ``battery_empty_fraction`` (sims whose battery fell below one packet's
        energy), and ``scheduled_first`` (fraction of sims with a_t = 1 for
        t < first_steps), ``aoi_all_mean``/``aoi_all_var`` (AoI over every step run),
        and simulation 0's first ``window_steps`` steps for the a_vs_time figure:
        ``window_scheduled`` (a_t, 0/1), ``window_delivered`` (SC packet delivered,
        0/1), ``window_aoi`` (beta_t, steps) and ``window_diverged_at`` (its
        divergence step, -1 if none).

    A trace that stores fewer than T steps is written out to T first (:meth:`Trace.padded`:
    the windows and the whole-array AoI moments read all T).
    """
    trace = trace.padded()
    cost = np.asarray(trace.cost, float)
    sched = np.asarray(trace.scheduled, bool)
    n, t = sched.shape
    ran = np.arange(t)[None, :] < np.where(np.asarray(trace.diverged_at) < 0, t,
                                           np.asarray(trace.diverged_at))[:, None]
    steps_run = np.maximum(ran.sum(axis=1), 1)
    ctrl, _ = time_averages(trace, cost, divergence_cost)
    sc_count = (sched & ran).sum(axis=1)
    horizon = steps_run if divergence_cost == "steps_run" else t
    total = ctrl + lam * sc_count / horizon
    forced_share, nonaff_share = shares(trace)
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
        "error_bound_share_per_sim": forced_share.tolist(),
        "nonaffine_share_per_sim": nonaff_share.tolist(),
        "diverged_per_sim": (np.asarray(trace.diverged_at) >= 0).tolist(),
        "window_scheduled": sched[0, :window_steps].astype(int).tolist(),
        "window_delivered": np.asarray(trace.sc_delivered, bool)[0, :window_steps].astype(int).tolist(),
        "window_aoi": np.asarray(trace.aoi, float)[0, :window_steps].tolist(),
        "window_diverged_at": int(np.asarray(trace.diverged_at)[0]),
    }
