"""Many control loops, one channel: K loops in lockstep sharing the SC link's capacity.

A scenario is K loops (each a plant with its own controller: ``PLANT:METHOD``; the same
plant may appear more than once) and a channel that carries at most C sensor packets
per step. Every loop keeps its own sensor (battery, AoI, virtual queue), actuator cache,
error model and controller belief, exactly as in the single-loop evaluation
(:mod:`wncs_mj.loop.stepper`, whose step rules hold per loop); what they share is the
medium access (:mod:`wncs_mj.wireless.link`, ``MultiLoopConfig.mac``). Under
``scheduled`` (default) a joint scheduler decides every loop's a_k, Gamma_k each step
subject to sum_k a_k <= C (:mod:`wncs_mj.wireless.joint_scheduler`: ``lyapunov``, the
joint drift-plus-penalty, or the ``round-robin``, ``random`` and ``greedy-aoi``
baselines); ``tdma`` gives fixed slots; under ``slotted-aloha`` and ``csma`` each loop
decides alone and contends for one of C sub-channels (collided packets are paid for and
lost; CSMA's deferred loops pay nothing). The random access's draws come from
per-(loop, simulation) streams ``SeedSequence(seed, spawn_key=(ACCESS_KEY, k, i))``.
The CA link is per loop (each controller's commands go to its own actuator) and is not
capacity-limited; both links keep the single-loop fading model and powers.

Batching: loops with the same plant and method form one group, stacked into one batch
of (loops in group) x N simulations: one :class:`wncs_mj.loop.stepper.LoopStepper`, one
controller and one ``plant.step`` per group and step, so the per-step Python work grows
with the number of distinct (plant, method) pairs, not with K, and the joint scheduler is
one vectorised call over (N, K) arrays. Row j N + i of a group is simulation i of the
group's j-th loop.

Randomness: loop k of simulation i draws its initial state, fading, noise and packet
delays (``sc_delay_steps`` / ``ca_delay_steps`` apply to every loop; the joint scheduler
grants a packet at its send step) from
:func:`wncs_mj.loop.closed_loop.simulation_streams` (loop 0: the single-loop run's
``SeedSequence(seed).spawn(N)[i]``; loop k >= 1: its own spawn key), so adding a loop
changes no other loop's draws, and a scenario of one loop with C >= 1 and the
``lyapunov`` scheduler reproduces the single-loop evaluation of the same settings bit
for bit (the joint scheduler equals the per-loop one wherever capacity does not bind).
The ``random`` scheduler's keys come from ``SeedSequence(seed, spawn_key=(SCHEDULER_KEY,
k, i))``. Learned controllers of a group see a bigger batch than in a single-loop run;
float32 inference can round differently with the batch size, so a loop that shares its
group with other loops may differ from its separate run in the last bits.

Metrics: per loop, everything the single-loop evaluation reports
(:func:`wncs_mj.loop.metrics.compute_metrics`); aggregated (:data:`AGGREGATE_KEYS`):
the mean over loops of each metric, the worst loop, Jain's fairness index of the loops'
mean AoI, the stabilised share of all loop-simulations, the channel utilisation and the
count of forced transmissions the capacity could not grant.
"""

from __future__ import annotations

import dataclasses
import re
import time
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from wncs_mj.control import Controller
from wncs_mj.control.base import clip_limits
from wncs_mj.control.registry import check_method, plant_checkpoints, registered_methods
from wncs_mj.errors import ConfigError
from wncs_mj.loop.closed_loop import (LinkSetup, Randomness, build_loop_controller, checkpoint_label,
                                      draw_randomness, link_setup, loop_controller_key,
                                      settings_dict, single_thread_torch)
from wncs_mj.loop.config import EvaluationConfig
from wncs_mj.loop.metrics import METRIC_KEYS, compute_metrics, delivery_share, per_simulation, time_averages
from wncs_mj.loop.stepper import LoopStepper
from wncs_mj.loop.trace import Trace
from wncs_mj.plants import Plant, load_plant
from wncs_mj.progress import progress as tqdm
from wncs_mj.validation import check_int
from wncs_mj.wireless.joint_scheduler import SCHEDULERS
from wncs_mj.plugins import MEDIUM_ACCESS as MEDIUM_ACCESS_REGISTRY
from wncs_mj.plugins import entry_identity, plugin_identity
from wncs_mj.wireless.link import (DEFAULT_BACKOFF_WINDOW, SCHEDULER_KEY, AccessDraws, AccessOutcome,
                                   AccessRequests, MediumAccessConfig, channel_utilisation, draw_access)

__all__ = ["AGGREGATE_KEYS", "LoopSpec", "MultiLoopConfig", "MultiLoopResult", "MultiLoopSetup",
           "SCHEDULER_KEY", "aggregate_metrics", "jain_index", "parse_loops", "prepare_multi_loop",
           "run_multi_loop"]

LOOPS_FORMS = "PLANT:METHOD[*COUNT],PLANT:METHOD[*COUNT],..."

_ENTRY = re.compile(r"^(?P<plant>.+):(?P<method>[A-Za-z0-9_-]+)(?:\*(?P<count>\d+))?$")


@dataclass(frozen=True)
class LoopSpec:
    """One control loop of a scenario: a plant (registered name or MJCF path) and the
    method that controls it."""

    plant: str
    method: str

    def __post_init__(self) -> None:
        if not isinstance(self.plant, str) or not self.plant:
            raise ConfigError(f"loop plant={self.plant!r}: expected a plant name or MJCF path")
        check_method(self.method)

    def __str__(self) -> str:
        return f"{self.plant}:{self.method}"


def parse_loops(text: str) -> tuple[LoopSpec, ...]:
    """``"PLANT:METHOD,PLANT:METHOD*3,..."`` -> the loops (``*COUNT`` repeats an entry).

    Raises:
        ConfigError: one line naming the bad entry and the accepted form.
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"--loops {text!r}: expected {LOOPS_FORMS}")
    loops: list[LoopSpec] = []
    for raw in text.split(","):
        entry = raw.strip()
        m = _ENTRY.match(entry)
        if m is None:
            raise ConfigError(f"--loops entry {entry!r}: expected PLANT:METHOD[*COUNT] with METHOD one of "
                              f"{', '.join(registered_methods())}")
        count = int(m.group("count") or 1)
        if count < 1:
            raise ConfigError(f"--loops entry {entry!r}: COUNT must be >= 1")
        method = m.group("method")
        if method not in registered_methods():
            raise ConfigError(f"--loops entry {entry!r}: method {method!r} is not one of "
                              f"{', '.join(registered_methods())} (a plug-in's controller: --plugin FILE)")
        loops.extend([LoopSpec(m.group("plant").strip(), method)] * count)
    return tuple(loops)


@dataclass(frozen=True)
class MultiLoopConfig:
    """A scenario of K loops sharing one channel.

    Attributes:
        loops: the K >= 1 loops, in order (loop k's streams: module docstring).
        evaluation: every other setting (sims, steps, seed, outage, snr_db, kappa, V,
            lam, delta, nc, battery, actuator, clip, ca_feedback, ...), shared by all
            loops. Its ``plant`` and ``methods`` are set to loop 0's, so loop 0 of the
            scenario is the single-loop evaluation of this config. ``perfect_comms``
            is refused (a shared channel is the point); ``checkpoints`` only with a
            single distinct plant (several plants: ``checkpoints_root``).
        channels: C >= 1, SC packets the channel carries per step.
        scheduler: one of :data:`wncs_mj.wireless.joint_scheduler.SCHEDULERS`, the joint
            scheduler of ``mac = scheduled``; the other MACs take ``lyapunov`` (each
            loop's own rule).
        mac: the medium access, a registered one (:data:`wncs_mj.plugins.MEDIUM_ACCESS`;
            built in :data:`wncs_mj.wireless.link.MEDIUM_ACCESS`):
            ``scheduled`` (default: a central joint scheduler grants at most C loops,
            collision-free), ``tdma`` (fixed slots, loop (t C + j) mod K), ``slotted-aloha``
            (each loop decides alone, picks one of C sub-channels; two or more senders
            collide) or ``csma`` (as ALOHA plus a back-off in W mini-slots: the earliest
            sends, ties collide, the rest defer).
        backoff_window: W >= 1, the mini-slots of a CSMA back-off (default 8).
        checkpoints_root: a folder holding ``<plant>/<method>/`` for every plant of the
            scenario (``wncs reproduce --checkpoints DIR``); None: the shipped
            checkpoints (or ``evaluation.checkpoints`` for a single plant).
    """

    loops: tuple[LoopSpec, ...]
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    channels: int = 1
    scheduler: str = "lyapunov"
    mac: str = "scheduled"
    backoff_window: int = DEFAULT_BACKOFF_WINDOW
    checkpoints_root: str | None = None

    def __post_init__(self) -> None:
        loops = tuple(self.loops)
        if not loops or not all(isinstance(s, LoopSpec) for s in loops):
            raise ConfigError(f"loops={self.loops!r}: expected at least one LoopSpec ({LOOPS_FORMS})")
        object.__setattr__(self, "loops", loops)
        if not isinstance(self.evaluation, EvaluationConfig):
            raise ConfigError(f"evaluation={self.evaluation!r}: expected an EvaluationConfig")
        check_int("channels", self.channels, 1)
        if self.scheduler not in SCHEDULERS:
            raise ConfigError(f"scheduler={self.scheduler!r}: accepted are {', '.join(SCHEDULERS)}")
        MEDIUM_ACCESS_REGISTRY.entry(self.mac, "mac")  # a built-in or a registered plug-in
        _ = self.access_config  # validates the combination (a joint scheduler only under scheduled)
        ev = self.evaluation
        if ev.sensor_policy != "lyapunov":
            raise ConfigError(f"sensor_policy={ev.sensor_policy!r} with loops: on a shared channel the medium "
                              "access decides who sends (--mac; the random accesses use each loop's Lyapunov "
                              "rule); accepted: the default lyapunov, or a medium-access plug-in")
        if ev.perfect_comms:
            raise ConfigError("perfect_comms=True with loops: a shared channel with every packet "
                              "delivered is not a scenario; drop one of them")
        if ev.checkpoints is not None and len({s.plant for s in loops}) > 1:
            raise ConfigError(f"checkpoints={str(ev.checkpoints)!r} with {len({s.plant for s in loops})} "
                              "different plants: one folder cannot hold every plant's checkpoints; "
                              "accepted: checkpoints_root (a folder of <plant>/<method>/), or neither")
        if self.checkpoints_root is not None:
            if ev.checkpoints is not None:
                raise ConfigError("checkpoints and checkpoints_root both given: accepted one of them")
            if not isinstance(self.checkpoints_root, str) or not self.checkpoints_root:
                raise ConfigError(f"checkpoints_root={self.checkpoints_root!r}: expected a folder path")
        object.__setattr__(self, "evaluation", dataclasses.replace(
            ev, plant=loops[0].plant, methods=(loops[0].method,)))

    @property
    def n_loops(self) -> int:
        """K, the number of loops."""
        return len(self.loops)

    @property
    def access_config(self) -> MediumAccessConfig:
        """The :class:`MediumAccessConfig` of this scenario."""
        ev = self.evaluation
        return MediumAccessConfig(name=self.mac, channels=self.channels, scheduler=self.scheduler, V=ev.V,
                                  delta=ev.delta, backoff_window=self.backoff_window)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings: the shared evaluation settings (without plant and
        methods), the loops as ``PLANT:METHOD`` strings, channels, scheduler, mac and
        backoff_window."""
        out = {k: v for k, v in self.evaluation.to_dict().items() if k not in ("plant", "methods")}
        out["loops"] = [str(s) for s in self.loops]
        out["channels"] = self.channels
        out["scheduler"] = self.scheduler
        out["mac"] = self.mac
        out["backoff_window"] = self.backoff_window
        if self.checkpoints_root is not None:
            out["checkpoints_root"] = self.checkpoints_root
        return out


@dataclass(frozen=True)
class LoopGroup:
    """The loops of one (plant, method), stacked into one batch.

    Attributes:
        plant, method, controller: shared by the group's loops.
        loop_indices: the scenario indices k of its loops, in row order.
        randomness: (len(loop_indices) * N) rows: loop j's simulations at rows
            j N .. (j + 1) N - 1.
        checkpoint_hash: the controller's checkpoint identity.
    """

    plant: Plant
    method: str
    controller: Controller
    loop_indices: tuple[int, ...]
    randomness: Randomness
    checkpoint_hash: str


@dataclass(frozen=True)
class MultiLoopSetup:
    """Everything a scenario runs on, built once by :func:`prepare_multi_loop`.

    Attributes:
        config: the scenario.
        groups: the loop groups (module docstring, "Batching").
        links: the wireless constants (shared by every loop).
        draws: the medium access's pre-drawn randomness, each (N, T, K)
            (:func:`wncs_mj.wireless.link.draw_access`).
        settings: the JSON ``config`` block.
    """

    config: MultiLoopConfig
    groups: tuple[LoopGroup, ...]
    links: LinkSetup
    draws: AccessDraws
    settings: Mapping[str, Any]

    @property
    def priority(self) -> np.ndarray:
        """(N, T, K) the ``random`` scheduler's keys in [0, 1) (zeros for the others)."""
        return self.draws.priority

    @property
    def sims(self) -> int:
        return self.config.evaluation.sims


@dataclass
class MultiLoopResult:
    """What :func:`run_multi_loop` returns.

    Attributes:
        config, settings: the scenario and its JSON ``config`` block.
        loops: per loop k: ``{"plant", "method", "metrics"}``.
        traces: per loop k, its :class:`Trace` (N simulations).
        true_cost, stabilised: per loop k, (N, T) true-state stage cost and (N,) bool.
        grants: (N, T, K) bool, a_k,t: loop k sent its SC packet at step t (granted by
            the scheduler, or its own choice under a random access; collided ones too).
        unserved: (N, T, K) bool, the error bound forced a transmission the capacity
            did not grant.
        aggregate: :func:`aggregate_metrics`.
        wall_s: seconds of the closed loop.
        collided: (N, T, K) bool, the loop sent and its packet collided.
        deferred: (N, T, K) bool, the loop wanted to send and deferred (CSMA).
    """

    config: MultiLoopConfig
    settings: Mapping[str, Any]
    loops: list[dict[str, Any]]
    traces: list[Trace]
    true_cost: list[np.ndarray]
    stabilised: list[np.ndarray]
    grants: np.ndarray
    unserved: np.ndarray
    aggregate: dict[str, float]
    wall_s: float
    collided: np.ndarray | None = None
    deferred: np.ndarray | None = None

    def summary(self) -> dict[str, Any]:
        """:meth:`to_json_dict` (its loops as a list) plus, per loop, per-simulation lists (what experiments
        and executors pass around instead of the traces): ``stabilised`` (bool, and not
        diverged), ``true_cost`` (time mean of the true-state stage cost), ``total_cost``, ``sc_energy_j`` and ``diverged`` from
        :func:`wncs_mj.loop.metrics.per_simulation`, ``aoi_mean`` (time mean of
        beta_t over the steps run), ``delivered`` (SC packets that reached the
        controller) and ``collisions`` (SC packets sent that collided)."""
        out = self.to_json_dict()
        out["loops"] = list(out["loops"].values())  # in memory a list, in --loops order
        ev = self.config.evaluation
        for k, (d, tr, stab, tc) in enumerate(zip(out["loops"], self.traces, self.stabilised, self.true_cost)):
            per = per_simulation(tr, ev.lam, divergence_cost=ev.divergence_cost)
            true_cost, _ = time_averages(tr, tc, ev.divergence_cost)
            with np.errstate(invalid="ignore"):
                aoi = np.nanmean(np.where(tr.ran_mask(), tr.aoi, np.nan), axis=1)
            diverged = np.asarray(per["diverged_per_sim"], bool)
            d["per_sim"] = {"stabilised": (np.asarray(stab, bool) & ~diverged).tolist(),
                            "total_cost": per["total_cost_per_sim"], "true_cost": true_cost.tolist(),
                            "sc_energy_j": per["sc_energy_j_per_sim"],
                            "diverged": diverged.tolist(), "aoi_mean": aoi.tolist(),
                            "delivered": tr.sc_delivered.sum(axis=1).tolist(),
                            "collisions": (np.zeros(tr.sims, int) if self.collided is None
                                           else self.collided[:, :, k].sum(axis=1)).tolist()}
        return out

    def to_json_dict(self) -> dict[str, Any]:
        """``{"schema_version", "config": ..., "loops": {"0": {"plant", "method", "metrics",
        "medium_access"}, "1": ...}, "aggregate": {...}}``: loops keyed by their index in
        ``--loops`` (as text, in that order), so that ``pandas.read_json`` reads the file with
        no arguments, as it does the single-loop one (``medium_access``: the loop's
        ``collisions``, packets sent that collided, summed over simulations, and
        ``collision_share`` of its packets sent)."""
        from wncs_mj import OUTPUT_SCHEMA_VERSION

        return {"schema_version": OUTPUT_SCHEMA_VERSION, "config": dict(self.settings),
                "loops": {str(k): {"plant": d["plant"], "method": d["method"], "metrics": dict(d["metrics"]),
                                   "medium_access": dict(d.get("medium_access", {}))}
                          for k, d in enumerate(self.loops)},
                "aggregate": dict(self.aggregate)}


def controller_key(config: MultiLoopConfig, spec: LoopSpec, plant_name: str | None = None) -> tuple[Any, ...]:
    """What a loop's controller depends on (:func:`wncs_mj.loop.closed_loop.loop_controller_key`
    of its :func:`loop_evaluation`; ``plant_name`` as there); a controller built for one key
    serves every scenario with that key (it is reset at the start of each run)."""
    return loop_controller_key(loop_evaluation(config, spec.plant, plant_name), spec.plant, spec.method)


def loop_evaluation(config: MultiLoopConfig, plant_spec: str, plant_name: str | None = None) -> EvaluationConfig:
    """The evaluation settings a loop of ``plant_spec`` runs under: the scenario's, with
    the checkpoints of its plant (``<checkpoints_root>/<plant name>``) where
    ``checkpoints_root`` is set."""
    ev = config.evaluation
    if config.checkpoints_root is None:
        return ev
    name = plant_name if plant_name is not None else load_plant(plant_spec).name
    return dataclasses.replace(ev, checkpoints=plant_checkpoints(config.checkpoints_root, name))


def prepare_multi_loop(config: MultiLoopConfig, plants: dict[str, Plant] | None = None,
                       controllers: dict[tuple[Any, ...], Controller] | None = None) -> MultiLoopSetup:
    """Load every plant once, build one controller per (plant, method), draw every loop's
    randomness. Raises before any simulation runs on a missing checkpoint.

    Args:
        config: the scenario.
        plants: plant spec -> loaded plant, used and filled (a cache shared by scenarios).
        controllers: :func:`controller_key` -> controller, used and filled (likewise).
    """
    if not isinstance(config, MultiLoopConfig):
        raise ConfigError(f"config={config!r}: expected a MultiLoopConfig")
    ev = config.evaluation
    plants = {} if plants is None else plants
    controllers = {} if controllers is None else controllers
    for spec in config.loops:
        if spec.plant not in plants:
            plants[spec.plant] = load_plant(spec.plant)
    links, channel = link_setup(ev, plants[config.loops[0].plant])
    mac = build_access(config, plants[config.loops[0].plant])
    dts = {plants[spec.plant].control_period_s for spec in config.loops}  # this scenario's plants only
    if len(dts) != 1:
        raise ConfigError(f"loops run in lockstep but their plants' control periods differ: "
                          f"{sorted(dts)} s; accepted: plants with one control period")
    members: dict[tuple[str, str], list[int]] = {}
    for k, spec in enumerate(config.loops):
        members.setdefault((spec.plant, spec.method), []).append(k)
    groups: list[LoopGroup] = []
    for (plant_key, method), ks in members.items():
        plant = plants[plant_key]
        ckey = controller_key(config, LoopSpec(plant_key, method), plant.name)
        if ckey not in controllers:
            controllers[ckey] = build_loop_controller(loop_evaluation(config, plant_key, plant.name), plant, method)
        ctrl = controllers[ckey]
        if ctrl.error_model is None:
            raise ConfigError(f"controller for {method!r} on {plant.name} has no error_model: "
                              "the scheduler needs one")
        parts = [draw_randomness(ev, plant, channel, loop_index=k) for k in ks]
        rnd = Randomness.concatenate(parts)
        groups.append(LoopGroup(plant=plant, method=method, controller=ctrl, loop_indices=tuple(ks),
                                randomness=rnd, checkpoint_hash=checkpoint_label(method, ctrl)))
    draws = draw_access(config.access_config, ev.seed, ev.sims, ev.steps, config.n_loops,
                        random_access=bool(getattr(mac, "random_access", False)))
    settings: dict[str, Any] = {"dt": None}
    settings.update(config.to_dict())
    settings["dt"] = float(dts.pop())
    settings["plants"] = {spec.plant: {"plant_name": plants[spec.plant].name,
                                       "plant_sha256": plants[spec.plant].file_sha256}
                          for spec in config.loops}
    settings["checkpoint_sha256"] = {f"{g.plant.name}:{g.method}": g.checkpoint_hash for g in groups}
    one = settings_dict(ev, settings["dt"], plants[config.loops[0].plant].name,
                        plants[config.loops[0].plant].file_sha256, links)
    for key in ("sc_power_w", "ca_power_w", "noise_psd_dbm_per_hz", "bandwidth_hz", "los_phase_rad"):
        settings[key] = one[key]
    settings["plugin_identity"] = scenario_plugin_identity(config)
    return MultiLoopSetup(config=config, groups=tuple(groups), links=links, draws=draws, settings=settings)


def run_multi_loop(setup: MultiLoopSetup, progress: bool = True) -> MultiLoopResult:
    """Run the scenario's K loops in lockstep under the medium access (each step: the
    loops' requests, the medium access's step, each loop's links and the rest of its
    step, :class:`LoopStepper`).

    Returns:
        :class:`MultiLoopResult` with per-loop metrics and traces, the grants and the
        aggregate metrics.
    """
    if not isinstance(setup, MultiLoopSetup):
        raise ConfigError(f"setup={setup!r}: expected a MultiLoopSetup from prepare_multi_loop")
    # the whole run under the loop's torch threads, as the single loop's (closed_loop): a
    # stepper resets its controller, and the encoder's float32 rounding of a batch depends
    # on the intra-op thread count (with the process's default, one loop's belief
    # differed from the single-loop run's)
    with single_thread_torch():
        return _run_multi_loop(setup, progress)


def _run_multi_loop(setup: MultiLoopSetup, progress: bool) -> MultiLoopResult:
    """:func:`run_multi_loop`'s body (run under its single torch thread)."""
    config, ev, links = setup.config, setup.config.evaluation, setup.links
    n, T, K = ev.sims, ev.steps, config.n_loops
    mac = build_access(config, setup.groups[0].plant)
    steppers = [LoopStepper(ev, g.plant, g.controller, links.sc_power_w, links.ca_power_w,
                            links.reference_power_w, g.randomness.x_init, g.randomness.sc_gain,
                            g.randomness.ca_gain, g.randomness.noise,
                            label=f"{g.plant.name}/{g.method}", sc_delay=g.randomness.sc_delay,
                            ca_delay=g.randomness.ca_delay) for g in setup.groups]
    cols = [np.asarray(g.loop_indices) for g in setup.groups]
    queue, battery, aoi, err = (np.empty((n, K)) for _ in range(4))
    active = np.empty((n, K), dtype=bool)
    grants = np.zeros((n, T, K), dtype=bool)
    unserved = np.zeros((n, T, K), dtype=bool)
    collided = np.zeros((n, T, K), dtype=bool)
    deferred = np.zeros((n, T, K), dtype=bool)
    capacity_bound = np.zeros((n, T), dtype=bool)

    def to_cols(values: np.ndarray, c: np.ndarray) -> np.ndarray:
        return values.reshape(len(c), n).T  # rows j N + i -> [i, j]

    def to_rows(values: np.ndarray, c: np.ndarray) -> np.ndarray:
        return values[:, c].T.reshape(-1)  # [i, c_j] -> row j N + i

    what = config.scheduler if config.mac == "scheduled" else config.mac
    random_access = bool(getattr(mac, "random_access", False))
    trusted = MEDIUM_ACCESS_REGISTRY.entry(config.mac).builtin  # a plug-in's steps are checked
    bar = tqdm(total=T, desc=f"{K} loops / {what} / C={config.channels}", unit="step",
               disable=not progress, leave=False, dynamic_ncols=True, fine=True)
    t0 = time.perf_counter()
    try:
        for t in range(T):
            for st, c in zip(steppers, cols):
                inp = st.begin_step()
                queue[:, c] = to_cols(inp.queue, c)
                battery[:, c] = to_cols(inp.battery_j, c)
                aoi[:, c] = to_cols(inp.aoi_prev, c)
                err[:, c] = to_cols(inp.error_if_skip, c)
                active[:, c] = to_cols(inp.active, c)
            out = mac.access(AccessRequests(queue, battery, aoi, err, active, links.sc_power_w,
                                            ev.sensing_j), t, setup.draws)
            if not trusted:
                check_access(out, (n, K), config.mac)
            grants[:, t] = out.sent & active
            unserved[:, t] = out.unserved & active
            collided[:, t] = out.collided & active
            deferred[:, t] = out.deferred & active
            capacity_bound[:, t] = out.demand.sum(axis=1) > config.channels
            for st, c in zip(steppers, cols):
                st.end_step(to_rows(out.sent, c), to_rows(out.gamma, c), to_rows(out.error_forced, c),
                            collided=to_rows(out.collided, c) if random_access else None)
            bar.update(1)
    finally:
        bar.close()
    wall = time.perf_counter() - t0

    traces: list[Trace | None] = [None] * K
    true_costs: list[np.ndarray | None] = [None] * K
    stabilised: list[np.ndarray | None] = [None] * K
    metrics: list[dict[str, float] | None] = [None] * K
    for g, st in zip(setup.groups, steppers):
        whole = st.finish().padded()  # all T steps: the loops' summaries and recordings read them
        for j, k in enumerate(g.loop_indices):
            tr = whole.select_sims(slice(j * n, (j + 1) * n))
            with np.errstate(invalid="ignore", over="ignore"):
                tc = g.plant.stage_cost(tr.x_true[:, :-1], tr.u_applied)
            stab = np.asarray(g.plant.is_stabilised(tr.x_true, ev.noise_std, delivery_share(tr)), bool)
            traces[k], true_costs[k], stabilised[k] = tr, tc, stab
            metrics[k] = compute_metrics(tr, ev.lam, tc, stab, divergence_cost=ev.divergence_cost,
                                         target=np.asarray(g.plant.target_state, dtype=np.float64),
                                         clip_bounds=clip_limits(g.plant, ev.clip))
    loops = [{"plant": spec.plant, "method": spec.method, "metrics": metrics[k],
              "medium_access": collision_counts(grants[:, :, k], collided[:, :, k])}
             for k, spec in enumerate(config.loops)]
    agg = aggregate_metrics([m for m in metrics if m is not None], grants, unserved, config.channels,
                            capacity_bound, collided=collided, deferred=deferred)
    return MultiLoopResult(config=config, settings=setup.settings, loops=loops,
                           traces=[t for t in traces if t is not None],
                           true_cost=[c for c in true_costs if c is not None],
                           stabilised=[s for s in stabilised if s is not None],
                           grants=grants, unserved=unserved, aggregate=agg, wall_s=wall,
                           collided=collided, deferred=deferred)


def scenario_plugin_identity(config: MultiLoopConfig, builtins: bool = True) -> dict[str, Any]:
    """:func:`wncs_mj.plugins.plugin_identity` of a scenario: its loops' controllers, the
    channel, and the medium access (``builtins=False``: the plug-ins only, for cache keys)."""
    ev = config.evaluation
    identity = plugin_identity(dataclasses.replace(ev, methods=tuple(dict.fromkeys(s.method for s in config.loops))),
                               builtins=builtins)
    entry = MEDIUM_ACCESS_REGISTRY.entry(config.mac)
    if builtins or not entry.builtin:
        identity["medium_access"] = {config.mac: entry_identity(entry)}
    return identity


def build_access(config: MultiLoopConfig, plant: Plant) -> Any:
    """The medium access ``config.mac`` from the medium-access registry (built-in or
    plug-in), called as ``factory(plant, config, loops=K, access_config=...)``.

    Raises:
        ConfigError: its factory refuses, or the object has no ``access``.
    """
    mac = MEDIUM_ACCESS_REGISTRY.build(config.mac, plant, config, loops=config.n_loops,
                                       access_config=config.access_config)
    if not callable(getattr(mac, "access", None)):
        raise ConfigError(f"medium access {config.mac!r} ({type(mac).__name__}) has no access(requests, t, draws); "
                          "accepted: an object with that method returning an AccessOutcome")
    return mac


def check_access(out: Any, shape: tuple[int, int], name: str) -> AccessOutcome:
    """A medium access's step checked: an :class:`AccessOutcome` whose sent, collided,
    deferred, error_forced, unserved and demand are (N, K) bool and gamma (N, K) floats.

    Raises:
        ConfigError: naming the medium access and the bad field.
    """
    if not isinstance(out, AccessOutcome):
        raise ConfigError(f"medium access {name!r}: access returned {type(out).__name__}; accepted an "
                          "AccessOutcome (wncs_mj.wireless.link)")
    for f in AccessOutcome._fields:
        v = np.asarray(getattr(out, f))
        want_bool = f != "gamma"
        if v.shape != shape or (want_bool and v.dtype != np.bool_):
            raise ConfigError(f"medium access {name!r}: AccessOutcome.{f} has shape {v.shape} dtype {v.dtype}; "
                              f"accepted {shape} {'bool' if want_bool else 'floats'}")
    return out


def collision_counts(sent: np.ndarray, collided: np.ndarray) -> dict[str, float]:
    """``{"collisions": packets sent that collided, "collision_share": that over the
    packets sent (NaN if none)}`` of bool arrays of one shape (summed over all)."""
    total = int(np.sum(sent))
    hit = int(np.sum(collided))
    return {"collisions": float(hit), "collision_share": hit / total if total else float("nan")}


AGGREGATE_KEYS: tuple[str, ...] = (
    "stabilised_share", "bounded_share", "aoi_fairness_jain", "channel_utilisation", "capacity_bound_share",
    "unserved_forced", "unserved_forced_share", "collisions", "collision_share", "deferred_share",
    "worst_total_cost", "worst_true_cost", "worst_aoi_mean",
    "worst_stabilised_fraction",
) + tuple(f"mean_{k}" for k in METRIC_KEYS)
"""Keys of :func:`aggregate_metrics`, in order."""


def jain_index(values: np.ndarray) -> float:
    """Jain's fairness index (sum x)^2 / (K sum x^2) of K >= 1 non-negative values: 1 when
    all are equal, 1/K when one loop has everything; NaN if any is NaN or all are 0."""
    x = np.asarray(values, dtype=float)
    if x.size == 0 or np.any(~np.isfinite(x)):
        return float("nan")
    s2 = float(np.sum(x * x))
    return float(np.sum(x)) ** 2 / (x.size * s2) if s2 > 0 else float("nan")


def aggregate_metrics(per_loop: list[Mapping[str, float]], grants: np.ndarray, unserved: np.ndarray,
                      channels: int, capacity_bound: np.ndarray | None = None, *,
                      collided: np.ndarray | None = None, deferred: np.ndarray | None = None) -> dict[str, float]:
    """Scenario-level numbers (:data:`AGGREGATE_KEYS`).

    Args:
        per_loop: K metric dicts (:func:`compute_metrics`).
        grants, unserved: (N, T, K) bool.
        channels: C.
        capacity_bound: (N, T) bool, the scheduler's demand exceeded C: for ``lyapunov``
            its decisions without the capacity, for a baseline (which would send every
            loop it may) the active loops whose battery can pay (None: NaN).
        collided, deferred: (N, T, K) bool, packets sent that collided, and loops that
            deferred (None: none).

    Keys: ``stabilised_share`` (mean over loops of ``stabilised_fraction``, i.e. the share
    of all K N loop-simulations stabilised), ``bounded_share`` (the same of
    ``bounded_fraction``: the share that never left the divergence bound, the paper's
    "stable"), ``aoi_fairness_jain`` (Jain's index of the
    loops' ``aoi_mean``), ``channel_utilisation`` (packets sent without collision / (C N T)),
    ``unserved_forced`` (loop-steps where the error bound demanded a transmission the
    capacity did not grant, summed over simulations) and its share of all loop-steps,
    ``collisions`` (packets sent that collided, summed) and ``collision_share`` (of the
    packets sent), ``deferred_share`` (loop-steps a loop wanted to send and deferred,
    of all loop-steps), ``worst_*`` (the worst loop: largest cost or AoI, smallest stabilised fraction) and
    ``mean_<metric>`` (the mean over loops of each per-loop metric).
    """
    def col(key: str) -> np.ndarray:
        return np.array([m.get(key, float("nan")) for m in per_loop], dtype=float)

    n, T, K = grants.shape
    out: dict[str, float] = {
        "stabilised_share": float(np.mean(col("stabilised_fraction"))),
        "bounded_share": float(np.mean(col("bounded_fraction"))),
        "aoi_fairness_jain": jain_index(col("aoi_mean")),
        "channel_utilisation": channel_utilisation(grants, collided, channels),
        "capacity_bound_share": float(np.mean(capacity_bound)) if capacity_bound is not None else float("nan"),
        "unserved_forced": float(unserved.sum()),
        "unserved_forced_share": float(unserved.sum()) / float(n * T * K),
        **collision_counts(grants, np.zeros_like(grants) if collided is None else collided),
        "deferred_share": 0.0 if deferred is None else float(deferred.sum()) / float(n * T * K),
        "worst_total_cost": float(np.max(col("total_cost"))),
        "worst_true_cost": float(np.max(col("true_cost"))),
        "worst_aoi_mean": float(np.max(col("aoi_mean"))),
        "worst_stabilised_fraction": float(np.min(col("stabilised_fraction"))),
    }
    for key in METRIC_KEYS:
        vals = col(key)
        finite = vals[np.isfinite(vals)]
        out[f"mean_{key}"] = float(finite.mean()) if finite.size else float("nan")
    return out
