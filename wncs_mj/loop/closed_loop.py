"""The batched closed-loop evaluation: N simulations in lockstep, one method at a time.

The step itself is :class:`wncs_mj.loop.stepper.LoopStepper` (the scheduler sits between
its two calls, so that :mod:`wncs_mj.loop.multi_loop` can put one joint scheduler over
several loops there); this module builds the setup, runs it and merges blocks.

The step's rules sit beside the code that runs them: the order of a step, CA feedback,
error-forced transmissions and divergence in :mod:`wncs_mj.loop.stepper`; fading, packet
delays, ``perfect_comms`` and the forced CA failures in :mod:`wncs_mj.wireless.link`;
the battery, AoI and queue in :mod:`wncs_mj.wireless.sensor`; the actuator's policies in
:mod:`wncs_mj.wireless.actuator`.

Divergence cost (``EvaluationConfig.divergence_cost``): see :mod:`wncs_mj.loop.metrics`;
``Trace.tail_cost`` is the stage cost of each diverged simulation's last finite true
state (u = 0), charged per remaining step under ``hold``.

Parts by name (:mod:`wncs_mj.plugins`): the controllers (``config.methods``), the
sensor policy (``config.sensor_policy``) and the channel (``config.channel``) come from
their registries, built-ins and plug-ins alike; a controller is checked against the
:class:`~wncs_mj.control.Controller` protocol when the setup is prepared.

Transmit powers (``config.power``): each link uses the channel's least power meeting the
outage threshold (``least``, :func:`wncs_mj.wireless.channel.transmit_power_w`) or
``tx_power_w`` (``fixed``); one SC transmission costs p_SC J of battery (power x one
step, the paper's convention).

Randomness (common random numbers): simulation i draws everything it needs from
``SeedSequence(seed).spawn(sims)[i]``, split into child streams (initial state,
SC fading, CA fading, plant noise, SC delays, CA delays: ``spawn(6)``, whose first four
are ``spawn(4)``'s, so the delay streams change no earlier draw), each drawn in one call
for all T steps at the start; a link's delays are drawn only when its delay is non-zero
(``Randomness.sc_delay``/``ca_delay`` are None otherwise). So the same seed gives the same run, simulation i's randomness does not depend
on N, and every method sees the same initial states, fading and noise. A block of
simulations [a, b) (``prepare_evaluation(config, sim_range=(a, b))``) draws exactly
those streams, ``spawn(sims)[a:b]``; :func:`merge_results` joins block results into the
result of the whole run, bit for bit (executors split runs this way). Anything
random in building a controller (the oracle's error-model samples) uses
``SeedSequence(seed, spawn_key=(CONTROLLER_KEY, method index))``.

Frozen simulations: a simulation whose state leaves the plant's divergence bound (or
turns non-finite) is frozen (not stepped again; see :mod:`wncs_mj.loop.trace`) and
counted; the run never crashes on it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from wncs_mj.progress import progress as tqdm

from wncs_mj.control import Controller
from wncs_mj.control.base import build_controller, clip_limits
from wncs_mj.control.interface import check_controller
from wncs_mj.control.oracle import DEFAULT_ERROR_SAMPLES, DEFAULT_MAX_BETA
from wncs_mj.control.registry import LEARNED_METHODS, METHODS, learned, plant_checkpoints
from wncs_mj.errors import ConfigError
from wncs_mj.loop.config import EvaluationConfig
from wncs_mj.loop.metrics import compute_metrics, delivery_share
from wncs_mj.loop.trace import Trace
from wncs_mj.plants import Plant, load_plant
from wncs_mj.loop.stepper import LoopStepper, nonaffine_controls, tail_costs  # noqa: F401 (re-exported)
from wncs_mj.plugins import CHANNELS as CHANNEL_REGISTRY
from wncs_mj.plugins import CONTROLLERS as CONTROLLER_REGISTRY
from wncs_mj.plugins import SENSOR_POLICIES as SENSOR_POLICY_REGISTRY
from wncs_mj.plugins import plugin_identity
from wncs_mj.wireless.channel import draw_link_gains, reference_power_w, transmit_power_w
from wncs_mj.wireless.sensor_policy import LyapunovPolicy, as_send_decision

OnBlock = Callable[[str, int, int, Mapping[str, np.ndarray]], None]
"""``on_block(method, start, stop, arrays)``: arrays are :meth:`Trace.slice_steps`."""

CONTROLLER_KEY: int = 2**31 - 1
"""Spawn-key prefix of the controllers' construction streams (away from sim indices)."""

LOOP_KEY: int = 2**31 - 2
"""Spawn-key prefix of the simulation streams of loops k >= 1 (:func:`simulation_streams`)."""


@dataclass(frozen=True)
class LinkSetup:
    """The wireless constants of one evaluation (both links share them).

    Attributes:
        sc_power_w: SC transmit power (W), also the battery energy of one SC
            transmission (J per step).
        ca_power_w: CA transmit power (W).
        reference_power_w: gamma0 N0 W L (W): success iff p |h|^2 >= this.
        noise_psd_dbm_per_hz, bandwidth_hz: channel constants used.
        los_phase_rad: the Rician LOS phase (None for a channel without one).
        channel: the channel's registered name. power: the power mode (least | fixed).
    """

    sc_power_w: float
    ca_power_w: float
    reference_power_w: float
    noise_psd_dbm_per_hz: float
    bandwidth_hz: float
    los_phase_rad: float | None
    channel: str = "rician"
    power: str = "least"


@dataclass(frozen=True)
class Randomness:
    """Pre-drawn per-simulation randomness, shared by every method.

    Attributes:
        x_init: (N, D) initial states.
        sc_gain, ca_gain: (N, T) fading power gains |h|^2 of the SC and CA links.
        noise: (N, T, D) plant noise, already scaled by ``noise_std`` (state units).
        sc_delay, ca_delay: (N, T) int64 delays (steps) of the packet each link would
            send at step t; None where the link's delay is zero (nothing drawn).
    """

    x_init: np.ndarray
    sc_gain: np.ndarray
    ca_gain: np.ndarray
    noise: np.ndarray
    sc_delay: np.ndarray | None = None
    ca_delay: np.ndarray | None = None

    def rows(self, index: slice | np.ndarray) -> "Randomness":
        """The simulations ``index`` selects (a link without delay stays None)."""
        return Randomness(*(None if v is None else v[index]
                            for v in (getattr(self, f.name) for f in dataclasses.fields(self))))

    @staticmethod
    def concatenate(parts: "list[Randomness]") -> "Randomness":
        """The simulations of ``parts`` one after the other (links without delay stay None)."""
        return Randomness(*(None if getattr(parts[0], f.name) is None
                            else np.concatenate([getattr(p, f.name) for p in parts], axis=0)
                            for f in dataclasses.fields(Randomness)))


@dataclass(frozen=True)
class EvaluationSetup:
    """Everything one evaluation runs on, built once by :func:`prepare_evaluation`.

    :func:`run_evaluation` simulates it, :class:`wncs_mj.recording.RunRecorder`
    records it; neither rebuilds any part.

    Attributes:
        config: the settings.
        plant: the plant evaluated.
        controllers: method -> ready controller, in ``config.methods`` order.
        policies: method -> its sensor policy (``config.sensor_policy``, one instance per
            method; reset at the start of each run where it has ``reset``).
        links: the wireless constants.
        randomness: every simulation's initial state, fading and noise.
        checkpoint_hashes: method -> the sha256 of the checkpoint its controller was
            loaded from (``"<method> (no checkpoint)"`` where there is none).
        settings: the JSON ``config`` block (:func:`settings_dict`).
    """

    config: EvaluationConfig
    plant: Plant
    controllers: Mapping[str, Controller]
    links: LinkSetup
    randomness: Randomness
    checkpoint_hashes: Mapping[str, str]
    settings: Mapping[str, Any]
    sim_start: int = 0
    """Index of the first simulation drawn (0 unless a block of :func:`prepare_evaluation`)."""
    policies: Mapping[str, Any] = field(default_factory=dict)

    @property
    def sims(self) -> int:
        """Simulations run by this setup (``config.sims``, or the block's size)."""
        return int(self.randomness.x_init.shape[0])

    @property
    def methods(self) -> tuple[str, ...]:
        """The methods evaluated, in order."""
        return self.config.methods

    @property
    def delta(self) -> float:
        """The scheduler's prediction-error threshold (state units)."""
        return float(self.config.delta)


@dataclass
class EvaluationResult:
    """What :func:`run_evaluation` returns.

    Attributes:
        config: the settings.
        dt_s: the plant's control period (s).
        plant_name, plant_sha256: the plant evaluated.
        links: the wireless constants used.
        metrics: method -> {metric key: value} (see :mod:`wncs_mj.loop.metrics`).
        traces: method -> :class:`Trace`.
        wall_s: method -> wall-clock seconds of its closed loop (not of building it).
        checkpoint_hashes: method -> checkpoint identity, for records.
        settings: the JSON ``config`` block (:func:`settings_dict`).
        sim_start: index of the first simulation (0 unless a block's result).
        true_cost: method -> (N, S) stage cost on the true state over the trace's S
            stored steps (NaN where not run).
        stabilised: method -> (N,) bool ``plant.is_stabilised`` of each simulation.
        target_state: (D,) the plant's target x0 (for ``x_norm_median``).
        clip_bounds: (low (D',), high (D',)) the controllers' clip bounds under
            ``config.clip`` (:func:`wncs_mj.control.base.clip_limits`; for ``clip_share``).
    """

    config: EvaluationConfig
    dt_s: float
    plant_name: str
    plant_sha256: str
    links: LinkSetup
    settings: Mapping[str, Any]
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    traces: dict[str, Trace] = field(default_factory=dict)
    wall_s: dict[str, float] = field(default_factory=dict)
    checkpoint_hashes: dict[str, str] = field(default_factory=dict)
    sim_start: int = 0
    true_cost: dict[str, np.ndarray] = field(default_factory=dict)
    stabilised: dict[str, np.ndarray] = field(default_factory=dict)
    target_state: np.ndarray | None = None
    clip_bounds: tuple[np.ndarray, np.ndarray] | None = None

    def config_dict(self) -> dict[str, Any]:
        """Every setting used: the config plus dt, plant identity and link constants."""
        return dict(self.settings)

    def to_json_dict(self) -> dict[str, Any]:
        """``{"schema_version": 1, "config": {"dt": ..., ...}, "methods": {name: {metric: value}}}``."""
        from wncs_mj import OUTPUT_SCHEMA_VERSION

        return {"schema_version": OUTPUT_SCHEMA_VERSION, "config": self.config_dict(),
                "methods": {m: dict(v) for m, v in self.metrics.items()}}


def settings_dict(config: EvaluationConfig, dt_s: float, plant_name: str, plant_sha256: str,
                  links: LinkSetup) -> dict[str, Any]:
    """The JSON ``config`` block: ``{"dt": s, **config, plant identity, link constants}``.

    Units: dt in s, powers in W, battery and sensing in J, snr_db and path_loss_db in
    dB, noise_psd in dBm/Hz, bandwidth in Hz, noise_std in state units.
    """
    out: dict[str, Any] = {"dt": float(dt_s)}
    out.update(config.to_dict())
    out["checkpoints"] = str(resolve_checkpoints(config, plant_name))
    out["plant_name"] = plant_name
    out["plant_sha256"] = plant_sha256
    out["sc_power_w"] = links.sc_power_w
    out["ca_power_w"] = links.ca_power_w
    out["noise_psd_dbm_per_hz"] = links.noise_psd_dbm_per_hz
    out["bandwidth_hz"] = links.bandwidth_hz
    out["los_phase_rad"] = links.los_phase_rad
    if "oracle" in config.methods:  # the oracle's construction constants
        out["oracle_error_samples"] = DEFAULT_ERROR_SAMPLES
        out["oracle_error_max_beta"] = DEFAULT_MAX_BETA
    out["plugin_identity"] = plugin_identity(config)
    return out


def resolve_checkpoints(config: EvaluationConfig, plant_name: str) -> Path:
    """The checkpoints folder: ``config.checkpoints`` or the registry's folder of the plant."""
    return Path(config.checkpoints) if config.checkpoints is not None else plant_checkpoints(None, plant_name)


def builtin_controller(plant: Plant, config: EvaluationConfig, *, name: str, rng: np.random.Generator,
                       error_model: Any = None) -> Controller:
    """Factory of the shipped controllers (:func:`wncs_mj.control.build_controller`) with
    ``config``'s checkpoints, N_c, clip, decode and feed-forward."""
    return build_controller(name, plant, resolve_checkpoints(config, plant.name), config.nc, rng,
                            clip=config.clip, decode=config.decode, feedforward=config.feedforward,
                            error_model=error_model)


for _method in METHODS:  # the built-ins, through the registry users register with
    CONTROLLER_REGISTRY.register(_method, builtin_controller, builtin=True, learned=_method in LEARNED_METHODS)


def link_setup(config: EvaluationConfig, plant: Plant | None = None) -> tuple[LinkSetup, Any]:
    """The channel of both links (``config.channel``, from the channel registry, built for
    ``plant``) and their transmit power (``config.power``: the least power meeting
    ``config.outage``, or ``config.tx_power_w``).

    Raises:
        ConfigError: the channel cannot give the power mode (no outage inverse), or its
            factory refuses its options.
    """
    ch = CHANNEL_REGISTRY.build(config.channel, plant, config)
    reference = reference_power_w(config.snr_db, config.noise_psd_dbm_per_hz, config.bandwidth_hz,
                                  config.path_loss_db)
    p = transmit_power_w(ch, reference, config.power, config.outage, config.tx_power_w, config.channel)
    phase = getattr(ch, "los_phase_rad", None)
    return LinkSetup(sc_power_w=p, ca_power_w=p, reference_power_w=reference,
                     noise_psd_dbm_per_hz=float(config.noise_psd_dbm_per_hz), bandwidth_hz=float(config.bandwidth_hz),
                     los_phase_rad=None if phase is None else float(phase), channel=config.channel,
                     power=config.power), ch


def check_sim_range(config: EvaluationConfig, sim_range: tuple[int, int] | None) -> tuple[int, int]:
    """``sim_range`` as (a, b) with 0 <= a < b <= config.sims; None -> (0, config.sims)."""
    if sim_range is None:
        return 0, config.sims
    ok = (isinstance(sim_range, (tuple, list)) and len(sim_range) == 2
          and all(isinstance(v, int) and not isinstance(v, bool) for v in sim_range)
          and 0 <= sim_range[0] < sim_range[1] <= config.sims)
    if not ok:
        raise ConfigError(f"sim_range={sim_range!r}: expected (a, b) with 0 <= a < b <= sims = {config.sims}")
    return int(sim_range[0]), int(sim_range[1])


def simulation_streams(seed: int, sims: int, loop_index: int = 0) -> list[np.random.SeedSequence]:
    """The per-simulation streams of one loop: ``SeedSequence(seed).spawn(sims)`` for loop 0
    (the single-loop evaluation's), ``SeedSequence(seed, spawn_key=(LOOP_KEY, k)).spawn(sims)``
    for loop k >= 1 of a multi-loop scenario, so that adding a loop changes no other loop's
    draws and loop 0 of a scenario draws what a single-loop run draws."""
    if loop_index == 0:
        return np.random.SeedSequence(seed).spawn(sims)
    return np.random.SeedSequence(seed, spawn_key=(LOOP_KEY, int(loop_index))).spawn(sims)


def draw_randomness(config: EvaluationConfig, plant: Plant, channel: Any,
                    sim_range: tuple[int, int] | None = None, loop_index: int = 0) -> Randomness:
    """Draw every simulation's randomness from its own stream (see module docstring);
    initial states from the plant's box scaled by ``config.initial_box_scale`` about x0.

    ``sim_range`` (a, b): only simulations a..b-1, from ``spawn(config.sims)[a:b]``
    (the same numbers the whole run draws for them); arrays have b - a rows.
    ``loop_index``: which loop of a multi-loop scenario (:func:`simulation_streams`).
    """
    a, b = check_sim_range(config, sim_range)
    n, t, d = b - a, config.steps, plant.state_dim
    x_init = np.empty((n, d))
    sc = np.empty((n, t))
    ca = np.empty((n, t))
    noise = np.empty((n, t, d))
    sc_spec, ca_spec = config.sc_delay, config.ca_delay
    sc_delay = None if sc_spec.is_zero else np.empty((n, t), dtype=np.int64)
    ca_delay = None if ca_spec.is_zero else np.empty((n, t), dtype=np.int64)
    scale = float(config.initial_box_scale)
    x0 = np.asarray(plant.target_state, dtype=np.float64)
    lo = x0 + scale * (np.asarray(plant.initial_state_low, dtype=np.float64) - x0)
    hi = x0 + scale * (np.asarray(plant.initial_state_high, dtype=np.float64) - x0)
    for i, ss in enumerate(simulation_streams(config.seed, config.sims, loop_index)[a:b]):
        # spawn(6)[:4] == spawn(4): the delay streams leave the first four unchanged
        s_init, s_sc, s_ca, s_noise, s_sc_delay, s_ca_delay = ss.spawn(6)
        if scale == 1.0:  # the plant's own sampler (bit-identical to earlier runs)
            x_init[i] = plant.sample_initial_states(np.random.default_rng(s_init), 1)[0]
        else:
            x_init[i] = np.random.default_rng(s_init).uniform(lo, hi, size=(1, d))[0]
        sc[i] = draw_link_gains(channel, np.random.default_rng(s_sc), t, config.channel)
        ca[i] = draw_link_gains(channel, np.random.default_rng(s_ca), t, config.channel)
        noise[i] = np.random.default_rng(s_noise).standard_normal((t, d)) * config.noise_std
        if sc_delay is not None:
            # capped at T + 1 (no later packet arrives in the run): the SC ring then needs
            # at most T + 2 slots whatever the law's maximum
            sc_delay[i] = sc_spec.sample(np.random.default_rng(s_sc_delay), t, cap=t + 1)
        if ca_delay is not None:
            # N_c or more steps late is lost either way: the cap keeps that and t + d in int64
            ca_delay[i] = ca_spec.sample(np.random.default_rng(s_ca_delay), t, cap=max(t + 1, config.nc))
    return Randomness(x_init, sc, ca, noise, sc_delay, ca_delay)


def controller_rng(seed: int, method: str) -> np.random.Generator:
    """The generator a method's controller is built with (independent of N): spawn key
    (CONTROLLER_KEY, k), k the built-in's index in :data:`METHODS`, or for a plug-in
    len(METHODS) + a 31-bit CRC of its name (so two plug-ins draw different streams)."""
    if method in METHODS:
        k = METHODS.index(method)
    else:
        k = len(METHODS) + (zlib.crc32(method.encode()) & 0x7FFFFFFF)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(CONTROLLER_KEY, k)))


def build_loop_controller(config: EvaluationConfig, plant: Plant, method: str,
                          error_model: Any = None) -> Controller:
    """The controller ``config`` runs ``method`` with on ``plant``: the one place a loop's
    controller is built from its settings (the single loop, the many loops, the experiments
    and the benches all call it).

    It reads the checkpoints folder (:func:`resolve_checkpoints`), ``nc``, the method's
    generator (:func:`controller_rng` of ``seed``), ``clip``, ``decode`` and ``feedforward``; a setting that
    changes the controller joins here and in :func:`loop_controller_key`. ``error_model``: the
    oracle's, fitted by an earlier build with the same key (:func:`wncs_mj.control.build_controller`).

    The controller comes from the controller registry (:data:`wncs_mj.plugins.CONTROLLERS`):
    a built-in through :func:`wncs_mj.control.build_controller`, a plug-in through its own
    factory (called with ``rng``, ``error_model`` and its ``options`` where it takes them).
    Either is checked against the Controller protocol
    (:func:`wncs_mj.control.interface.check_controller`).

    Raises:
        ConfigError, CheckpointError: as :func:`wncs_mj.control.build_controller`, or a
            controller that lacks a method or attribute the loop calls.
    """
    ctrl = CONTROLLER_REGISTRY.build(method, plant, config, rng=controller_rng(config.seed, method),
                                     error_model=error_model)
    check_controller(ctrl, method, delayed=not config.sc_delay.is_zero)
    return ctrl


def loop_controller_key(config: EvaluationConfig, plant_name: str, method: str) -> tuple[Any, ...]:
    """What :func:`build_loop_controller` reads, as a hashable key: (plant, method,
    checkpoints, N_c, seed, clip, decode, feedforward). Two settings with one key get the same controller.

    A reference method (the oracle: LQR on the plant's linearisation) is built from the
    plant, its generator (the seed) and the clip bounds only, so its key is (plant, method,
    seed, clip): settings that differ in what it ignores (checkpoints, N_c, decode,
    feed-forward) share one build and its error-model fit. A plug-in controller may read any
    setting, so its key is every setting but the run's size (sims, steps)."""
    if method not in METHODS:
        settings = {k: v for k, v in config.to_dict().items() if k not in ("sims", "steps", "methods")}
        return (plant_name, method, json.dumps(settings, sort_keys=True, default=str))
    if not learned((method,)):
        return (plant_name, method, config.seed, config.clip)
    return (plant_name, method, None if config.checkpoints is None else str(config.checkpoints), config.nc,
            config.seed, config.clip, config.decode, config.feedforward)


def checkpoint_label(method: str, controller: Controller) -> str:
    """The checkpoint identity recorded for a method: its controller's
    ``checkpoint_sha256``, or ``"<method> (no checkpoint)"`` where it has none."""
    sha = getattr(controller, "checkpoint_sha256", None)
    return sha if sha is not None else f"{method} (no checkpoint)"


def prepare_evaluation(config: EvaluationConfig, controllers: Mapping[str, Controller] | None = None,
                       plant: Plant | None = None,
                       sim_range: tuple[int, int] | None = None) -> EvaluationSetup:
    """Build everything ``config`` evaluates: plant, controllers, links, randomness.

    Args:
        config: the settings.
        controllers: method -> a ready controller to use instead of building one
            (tests, benches; checked against the Controller protocol too); the others
            are built with :func:`build_loop_controller`.
        plant: a loaded plant to use instead of ``load_plant(config.plant)``.
        sim_range: (a, b): prepare only simulations a..b-1 of the ``config.sims`` (a
            block; see :func:`merge_results`). Default: all.

    Raises:
        ConfigError: bad arguments, a controller that lacks a method or attribute the
            loop calls, or one without an error model where the sensor policy reads
            the predicted error (each in one line, before any simulation runs).
        CheckpointError: a learned method's checkpoint is missing or belongs to another
            plant (raised before any simulation runs).
    """
    if not isinstance(config, EvaluationConfig):
        raise ConfigError(f"config={config!r}: expected an EvaluationConfig")
    start, _ = check_sim_range(config, sim_range)
    if plant is None:
        plant = load_plant(config.plant)
    links, channel = link_setup(config, plant)
    given = dict(controllers or {})
    built: dict[str, Controller] = {}
    policies: dict[str, Any] = {}
    for m in config.methods:  # build all first: a missing checkpoint fails before any run
        if m in given:
            built[m] = given[m]
            check_controller(built[m], m, delayed=not config.sc_delay.is_zero)
        else:
            built[m] = build_loop_controller(config, plant, m)
        policies[m] = build_sensor_policy(config, plant)
        if built[m].error_model is None and getattr(policies[m], "needs_error_model", False):
            raise ConfigError(f"controller {m!r} has no error_model and sensor policy {config.sensor_policy!r} "
                              "reads the predicted error; accepted: a controller with an error model, or a "
                              "policy that does not read predicted_error (--sensor-policy)")
    return EvaluationSetup(
        config=config, plant=plant, controllers=built, links=links,
        randomness=draw_randomness(config, plant, channel, sim_range),
        checkpoint_hashes={m: checkpoint_label(m, c) for m, c in built.items()},
        settings=settings_dict(config, plant.control_period_s, plant.name, plant.file_sha256, links),
        sim_start=start, policies=policies)


def build_sensor_policy(config: EvaluationConfig, plant: Plant) -> Any:
    """A fresh sensor policy ``config.sensor_policy`` for ``plant`` (the sensor-policy
    registry, :mod:`wncs_mj.wireless.sensor_policy`).

    Raises:
        ConfigError: its factory refuses, or the policy has no ``decide``.
    """
    policy = SENSOR_POLICY_REGISTRY.build(config.sensor_policy, plant, config)
    if not callable(getattr(policy, "decide", None)):
        raise ConfigError(f"sensor policy {config.sensor_policy!r} ({type(policy).__name__}) has no decide(view); "
                          "accepted: an object with decide(view) -> bool array (N,)")
    return policy


def run_evaluation(setup: EvaluationSetup, on_block: OnBlock | None = None,
                   block_steps: int = 50, progress: bool = True) -> EvaluationResult:
    """Run every method of ``setup`` in closed loop and summarise it.

    Args:
        setup: what to run (:func:`prepare_evaluation`).
        on_block: called as ``on_block(method, start, stop, arrays)`` after every
            ``block_steps`` steps (and the last, shorter block), arrays being
            :meth:`Trace.slice_steps` of the method's trace (steps [start, stop)).
        block_steps: steps per block (>= 1).
        progress: show a tqdm bar over steps per method.

    Returns:
        :class:`EvaluationResult` with metrics and traces per method.

    Raises:
        ConfigError: bad arguments.
    """
    if not isinstance(setup, EvaluationSetup):
        raise ConfigError(f"setup={setup!r}: expected an EvaluationSetup from prepare_evaluation")
    if isinstance(block_steps, bool) or not isinstance(block_steps, int) or block_steps < 1:
        raise ConfigError(f"block_steps={block_steps!r}: expected an integer >= 1")
    plant = setup.plant
    result = _empty_result(setup)
    for m in setup.controllers:
        t0 = time.perf_counter()
        with single_thread_torch():
            trace = _simulate(setup, m, on_block, block_steps, progress)
        _add_method(result, plant, m, trace, time.perf_counter() - t0)
    return result


def _empty_result(setup: EvaluationSetup) -> EvaluationResult:
    """The :class:`EvaluationResult` of ``setup`` before any method has run."""
    plant, config = setup.plant, setup.config
    return EvaluationResult(config=config, dt_s=float(plant.control_period_s), plant_name=plant.name,
                            plant_sha256=plant.file_sha256, links=setup.links,
                            settings=setup.settings, checkpoint_hashes=dict(setup.checkpoint_hashes),
                            sim_start=setup.sim_start,
                            target_state=np.asarray(plant.target_state, dtype=np.float64),
                            clip_bounds=clip_limits(plant, config.clip))


def _add_method(result: EvaluationResult, plant: Plant, method: str, trace: Trace, wall_s: float) -> None:
    """Method ``method``'s finished trace into ``result``: its true cost, settle test and
    metrics (the one place a trace becomes a method's numbers)."""
    config = result.config
    result.wall_s[method] = wall_s
    result.traces[method] = trace
    with np.errstate(invalid="ignore", over="ignore"):
        true_cost = plant.stage_cost(trace.x_true[:, :-1], trace.u_applied)
    result.true_cost[method] = true_cost
    result.stabilised[method] = np.asarray(plant.is_stabilised(trace.x_true, config.noise_std,
                                                               delivery_share(trace)), bool)
    result.metrics[method] = compute_metrics(trace, config.lam, true_cost, result.stabilised[method],
                                             divergence_cost=config.divergence_cost,
                                             target=result.target_state, clip_bounds=result.clip_bounds)


STACKABLE_SETTINGS: tuple[str, ...] = ("seed", "initial_box_scale", "noise_std", "sims", "snr_db",
                                       "path_loss_db", "outage", "kappa", "tx_power_w",
                                       "noise_psd_dbm_per_hz", "bandwidth_hz", "V", "delta", "lam",
                                       "ca_failure_start", "force_ca_failures")
"""The settings in which evaluations may differ and still run as one batch
(:func:`run_stacked`). The seed, the initial box and the noise level shape only the
pre-drawn randomness (:func:`draw_randomness`: initial states, fading, noise, delays),
which the loop takes per simulation (the settle test reads ``noise_std`` afterwards, per
evaluation); the SNR threshold, path loss, outage target, K-factor, transmit power, noise
density and bandwidth shape the fading draws and the links' three powers
(:func:`link_setup`), which the links and the sensor policy take per simulation
(:func:`wncs_mj.wireless.link.link_constant`); the built-in sensor policy's V and delta
act per simulation (:meth:`wncs_mj.wireless.sensor_policy.LyapunovPolicy.stacked`), and
lambda enters only the metrics, per evaluation; the CA link takes its forced failure
window per simulation. The seed also seeds a reference
controller's error-model fit, so stacked evaluations must share one controller object.
Every other setting (the channel and power mode, the sensor policy, the battery, the
actuator policy, the delays' laws, perfect communication) is one value per batch."""


def stack_signature(config: EvaluationConfig) -> str:
    """What evaluations must share to run as one batch: every setting but
    :data:`STACKABLE_SETTINGS`, as canonical JSON."""
    d = {k: v for k, v in config.to_dict().items() if k not in STACKABLE_SETTINGS}
    return json.dumps(d, sort_keys=True, default=str)


def run_stacked(setups: list[EvaluationSetup], progress: bool = False) -> list[EvaluationResult]:
    """Run evaluations of one method that differ only in :data:`STACKABLE_SETTINGS` as
    one batch: their simulations' randomness and link powers concatenated in order, one
    :class:`LoopStepper` and one controller over all rows (the per-step Python work paid
    once instead of once per evaluation), the trace split back into each evaluation's
    rows and each summarised as its own run (:func:`run_evaluation`): a row's trace is
    the one its evaluation alone gives, bit for bit (a row's bits do not depend on its
    batch: :data:`wncs_mj.koopman.models.MIN_BATCH_ROWS`, the error model's fixed-order
    sum; tests check it), and each part stores the steps its own run would ("Stored
    steps", :mod:`wncs_mj.loop.trace`). ``wall_s`` is the batch's wall time shared by rows.

    Args:
        setups: :func:`prepare_evaluation` results, each of one and the same method with
            the same controller object, plant and :func:`stack_signature`.

    Raises:
        ConfigError: no setups, or setups that do not stack (names the first that differs).
    """
    if not setups:
        raise ConfigError("run_stacked: no setups")
    first = setups[0]
    methods = tuple(first.controllers)
    if len(methods) != 1:
        raise ConfigError(f"run_stacked: each setup runs one method; the first runs {list(methods)}")
    m = methods[0]
    signature = stack_signature(first.config)
    for i, s in enumerate(setups[1:], 1):
        why = (None if tuple(s.controllers) == methods else f"methods {list(s.controllers)}")
        why = why or (None if s.controllers[m] is first.controllers[m] else "another controller object")
        why = why or (None if s.plant is first.plant else "another plant object")
        why = why or (None if stack_signature(s.config) == signature else "settings beyond "
                      f"{', '.join(STACKABLE_SETTINGS)}")
        if why is not None:
            raise ConfigError(f"run_stacked: setup {i} does not stack with the first: {why}")
    rows = [s.randomness.x_init.shape[0] for s in setups]
    parts = [s.randomness for s in setups]
    randomness = Randomness(*(None if getattr(parts[0], f.name) is None
                              else np.concatenate([getattr(r, f.name) for r in parts], axis=0)
                              for f in dataclasses.fields(Randomness)))

    def per_row(field: str) -> np.ndarray:
        return np.concatenate([np.full(n, float(getattr(s.links, field))) for s, n in zip(setups, rows)])

    powers = (per_row("sc_power_w"), per_row("ca_power_w"), per_row("reference_power_w"))
    same = all(s.links == first.links for s in setups)  # one value each: today's scalars
    windows = [(s.config.ca_failure_start, s.config.force_ca_failures) for s in setups]
    failures = None if len(set(windows)) == 1 else (
        np.concatenate([np.full(n, w[0], dtype=np.int64) for w, n in zip(windows, rows)]),
        np.concatenate([np.full(n, w[1], dtype=np.int64) for w, n in zip(windows, rows)]))
    policy = _stacked_policy([s.policies.get(m) for s in setups], [s.config for s in setups], rows)
    t0 = time.perf_counter()
    with single_thread_torch():
        trace = _simulate(dataclasses.replace(first, randomness=randomness, policies={m: policy}), m, None, 50,
                          progress, powers=None if same else powers, ca_failures=failures)
    wall = time.perf_counter() - t0
    out, at = [], 0
    for s, n in zip(setups, rows):
        part = trace.select_sims(slice(at, at + n))
        at += n
        own = own_stored_steps(part)
        if own < part.stored_steps:
            part = part.resized(own, horizon_steps=part.steps)
        result = _empty_result(s)
        _add_method(result, s.plant, m, part, wall * n / max(sum(rows), 1))
        out.append(result)
    return out


def _stacked_policy(policies: list[Any], configs: list[EvaluationConfig], rows: list[int]) -> Any:
    """The sensor policy of a stacked batch: the first setup's where every setup decides
    with the same V and delta, else the built-in Lyapunov policy with V and delta per
    simulation (a policy of another kind must not differ: ConfigError)."""
    first = policies[0]
    if all((c.V, c.delta) == (configs[0].V, configs[0].delta) for c in configs):
        return first
    if not all(type(p) is LyapunovPolicy for p in policies):
        raise ConfigError("run_stacked: setups with different V or delta stack under the built-in lyapunov "
                          "sensor policy only")
    return LyapunovPolicy.stacked(policies, rows)


def own_stored_steps(trace: Trace) -> int:
    """The steps a run of ``trace``'s simulations alone stores: T while any of them runs
    to the end, else the step from which all of them were frozen
    (:mod:`wncs_mj.loop.trace`, "Stored steps")."""
    div = trace.diverged_at
    if div.size == 0 or bool(np.any(div < 0)):
        return trace.steps
    return int(div.max())


def merge_results(blocks: list[EvaluationResult]) -> EvaluationResult:
    """Join results of simulation blocks (:func:`prepare_evaluation` ``sim_range``) into
    the result of the whole run.

    Per-simulation arrays (traces, true cost, stabilised) are concatenated in simulation
    order and every population metric is recomputed from them with
    :func:`compute_metrics`, so the merge equals the single-block run bit for bit.
    ``wall_s`` sums the blocks' times. Methods: those of the first block, which every
    block must have.

    Raises:
        ConfigError: no blocks, blocks of different runs, or blocks that do not tile
            [0, config.sims) exactly.
    """
    if not blocks:
        raise ConfigError("merge_results: no blocks to merge")
    blocks = sorted(blocks, key=lambda r: r.sim_start)
    first = blocks[0]
    config = first.config
    at = 0
    for r in blocks:
        if r.config != config:
            raise ConfigError("merge_results: blocks come from different evaluation configs")
        if r.sim_start != at:
            raise ConfigError(f"merge_results: blocks do not tile [0, {config.sims}): a block starts "
                              f"at {r.sim_start}, expected {at}")
        at += next(iter(r.traces.values())).sims
    if at != config.sims:
        raise ConfigError(f"merge_results: blocks cover {at} simulations, expected {config.sims}")
    out = EvaluationResult(config=config, dt_s=first.dt_s, plant_name=first.plant_name,
                           plant_sha256=first.plant_sha256, links=first.links,
                           settings=first.settings, checkpoint_hashes=dict(first.checkpoint_hashes),
                           target_state=first.target_state, clip_bounds=first.clip_bounds)
    for m in first.traces:
        trace = Trace.concatenate([r.traces[m] for r in blocks])
        out.traces[m] = trace
        # a block that stores fewer steps: its true cost of the steps no simulation ran is NaN
        s = trace.stored_steps
        out.true_cost[m] = np.concatenate(
            [np.pad(r.true_cost[m], ((0, 0), (0, s - r.true_cost[m].shape[1])), constant_values=np.nan)
             for r in blocks], axis=0)
        out.stabilised[m] = np.concatenate([r.stabilised[m] for r in blocks], axis=0)
        out.wall_s[m] = float(sum(r.wall_s[m] for r in blocks))
        out.metrics[m] = compute_metrics(trace, config.lam, out.true_cost[m], out.stabilised[m],
                                         divergence_cost=config.divergence_cost,
                                         target=out.target_state, clip_bounds=out.clip_bounds)
    return out


@contextlib.contextmanager
def single_thread_torch() -> Iterator[None]:
    """Run torch single-threaded inside the block (restored after), if torch is loaded.

    The loop's inference batches are tiny (N x 128 per layer): intra-op threads only
    add synchronisation, and on a busy machine they cost 100x (measured here: a
    100 x 128 x 128 linear layer 36 us on one thread, 2.7 ms on two with the cores
    shared).
    """
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _simulate(setup: EvaluationSetup, method: str, on_block: OnBlock | None, block_steps: int,
              progress: bool, powers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
              ca_failures: tuple[np.ndarray, np.ndarray] | None = None) -> Trace:
    """One method's closed loop over all N simulations (see module docstring): a
    :class:`LoopStepper` with the sensor policy (``config.sensor_policy``) between its
    two calls. ``powers``: (SC, CA, reference) powers (N,) per simulation instead of
    ``setup.links``'; ``ca_failures``: (start, count) (N,) per simulation instead of the
    config's (stacked evaluations, :func:`run_stacked`)."""
    config, plant = setup.config, setup.plant
    links, rnd = setup.links, setup.randomness
    p_sc, p_ca, p_ref = powers if powers is not None else (links.sc_power_w, links.ca_power_w,
                                                           links.reference_power_w)
    stepper = LoopStepper(config, plant, setup.controllers[method], p_sc, p_ca, p_ref, rnd.x_init, rnd.sc_gain,
                          rnd.ca_gain, rnd.noise, label=method, sc_delay=rnd.sc_delay,
                          ca_delay=rnd.ca_delay, ca_failures=ca_failures)
    policy = setup.policies.get(method)
    if policy is None:  # a setup made by hand without policies
        policy = build_sensor_policy(config, plant)
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset(stepper.n)
    label = config.sensor_policy
    sc_power = np.array(np.broadcast_to(p_sc, (stepper.n,)), dtype=np.float64)
    sc_power.flags.writeable = False
    T = config.steps
    bar = tqdm(total=T, desc=f"{plant.name}/{method}", unit="step", disable=not progress,
               leave=False, dynamic_ncols=True, fine=True)
    block_start = 0
    try:
        while stepper.t < T:
            t = stepper.t
            if not stepper.active.any():  # all frozen: on to the block's end, nothing written
                stepper.skip_frozen(min(T, block_start + block_steps) if on_block is not None else T)
            else:
                inp = stepper.begin_step()
                if config.perfect_comms:
                    stepper.end_step(None, None, None)
                else:
                    view = stepper.sensor_view(inp, sc_power)
                    dec = as_send_decision(policy.decide(view), stepper.n, label)
                    stepper.end_step(dec.send, dec.gamma, dec.error_forced)
            bar.update(stepper.t - t)
            if on_block is not None and (stepper.t - block_start >= block_steps or stepper.t == T):
                on_block(method, block_start, stepper.t, stepper.recorded(block_start, stepper.t))
                block_start = stepper.t
    finally:
        bar.close()
    return stepper.finish()
