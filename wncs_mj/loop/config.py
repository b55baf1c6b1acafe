"""The evaluation's one configuration dataclass.

Defaults are the paper's parameter table (Table "Simulation parameter values") where it
gives one: V = 10, lambda = 1, delta = 0.3, N_c = 10, kappa = 10, outage threshold 1e-3,
SNR threshold gamma0 = 20 dB, sensing power p_s = 1e-5 per step, initial battery
p_b,0 = 1, 100 simulations of 1000 steps. What the paper leaves open is documented
here: plant noise std (``noise_std``), the step at which forced CA failures start
(``ca_failure_start``), and the path loss (``path_loss_db``, 0 dB as in DESIGN).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wncs_mj.control.base import CLIP_CHOICES, DECODE_CHOICES, FEEDFORWARDS
from wncs_mj.control.interface import REPLAN_MODES
from wncs_mj.control.registry import LEARNED_METHODS, METHODS, check_method
from wncs_mj.plugins import CHANNELS as CHANNEL_REGISTRY
from wncs_mj.plugins import SENSOR_POLICIES as SENSOR_POLICY_REGISTRY
from wncs_mj.plugins import canonical_options, load_plugins
from wncs_mj.wireless.channel import BUILTIN_CHANNELS, POWER_MODES
from wncs_mj.loop.metrics import DIVERGENCE_COST_MODES
from wncs_mj.validation import check_finite, check_int
from wncs_mj.errors import ConfigError
from wncs_mj.wireless.actuator import ACTUATOR_POLICIES
from wncs_mj.wireless.delay import DelaySpec, parse_delay

__all__ = ["ACTUATOR_POLICIES", "CA_FEEDBACK_MODES", "CLIP_CHOICES", "DECODE_CHOICES", "DIVERGENCE_COST_MODES",
           "CHANNELS", "EvaluationConfig", "FEEDFORWARDS", "POWER_MODES", "SENSOR_POLICIES", "REPLAN_MODES", "LEARNED_METHODS", "METHODS", "canonical_delay"]


VALUE_RANGES: dict[str, tuple[float, float, str]] = {
    "snr_db": (-100.0, 200.0, "dB"),
    "path_loss_db": (0.0, 300.0, "dB"),
    "kappa": (0.0, 1e6, "(K-factor, linear)"),
    "noise_std": (0.0, 1e3, "state units per step"),
    "V": (0.0, 1e12, "(penalty weight)"),
    "lam": (0.0, 1e12, "(cost weight)"),
    "delta": (0.0, 1e12, "state units"),
    "battery_j": (0.0, 1e12, "J"),
    "sensing_j": (0.0, 1e12, "J"),
    "initial_box_scale": (0.0, 1e6, "x the plant's initial box"),
    "nc": (1, 100_000, "steps"),
}
"""The range of each numeric setting, beyond which its derived quantities (10^(dB/10),
the least power, the plan's memory) overflow or mean nothing: a value outside is refused
in one line naming the flag and its unit, before any work."""

MIN_OUTAGE: float = 1e-12
"""The smallest outage threshold accepted (the Rician quantile's least power stays finite)."""

SENSOR_POLICIES: tuple[str, ...] = ("lyapunov",)
"""The built-in sensor policies (:mod:`wncs_mj.wireless.sensor_policy`; plug-ins add theirs)."""

CHANNELS: tuple[str, ...] = tuple(BUILTIN_CHANNELS)
"""The built-in channels (:mod:`wncs_mj.wireless.channel`; plug-ins add theirs)."""

CA_FEEDBACK_MODES: tuple[str, ...] = ("none", "piggyback", "ack")
"""What the controller learns of the actions the actuator applied (see
:mod:`wncs_mj.loop.closed_loop`, "CA feedback")."""

@dataclass(frozen=True)
class EvaluationConfig:
    """Every setting of one batched closed-loop evaluation.

    Attributes:
        plant: registered plant name or path to an MJCF file.
        methods: controllers to evaluate, each in :data:`METHODS`, no repeats.
        actuator: CA-failure policy, one of :data:`ACTUATOR_POLICIES`.
        checkpoints: folder holding ``<method>/`` checkpoint folders; ``None``: the
            shipped ``checkpoints/<plant name>/``.
        sims: number of simulations N run in lockstep (>= 1).
        steps: control steps T per simulation (>= 1).
        seed: root seed; simulation i uses ``SeedSequence(seed).spawn(sims)[i]``.
        outage: outage-probability threshold O~ in (0, 1), both links.
        snr_db: SNR threshold gamma0 in dB.
        kappa: Rician K-factor (>= 0), both links.
        V: drift-plus-penalty weight (>= 0).
        lam: weight lambda of the transmission count in the total cost (>= 0).
        delta: prediction-error threshold of the scheduler (> 0), in state units.
        nc: number N_c of planned actions sent per command packet (>= 1).
        path_loss_db: extra path loss (>= 0 dB) the transmit powers must overcome.
        battery_j: initial (and recharged) battery p_b,0 in J (> 0).
        sensing_j: sensing energy p_s per step in J (>= 0).
        recharge_steps: battery recharge period T' in steps (>= 1), ``None``: never.
        perfect_comms: every state and every command delivered (a_t = 1 each step;
            the battery and queue still follow their recursions with a_t = 1);
            forced CA failures still apply.
        force_ca_failures: K >= 0 consecutive CA failures on every simulation for
            steps ``ca_failure_start .. ca_failure_start + K - 1``.
        ca_failure_start: first step of the forced CA failures (default 50).
        noise_std: std of the i.i.d. Gaussian plant noise n_t ~ N(0, noise_std^2 I)
            added to every state entry after each control period (state units;
            default 1e-4: small against the divergence bounds, non-zero so the
            predictor is never exact).
        clip: what the controllers clip their planned u to, one of
            :data:`CLIP_CHOICES`: ``range`` (default) the plant's admissible control
            range (MJCF ctrlrange, ``plant.control_low/high``); ``monotone`` the
            transmission's monotone branch inside it (``plant.monotone_control_low/
            high``: |u| <= 1 for the cubic u - u^3/3), prior knowledge of h.
        ca_feedback: what the controller learns of the applied actions, one of
            :data:`CA_FEEDBACK_MODES`: ``none`` it advances its belief with the
            action it sent; ``piggyback`` each SC packet carries the actions applied
            since the last delivery (identical to ``none``: the delivered x_t
            already contains them, with or without SC delay); ``ack`` a per-step
            acknowledgement on the reverse CA link in the same fading block
            (reciprocal channel: it arrives iff the command did; with CA delay a
            zero-delay report of the applied action), so the controller advances its
            belief with the action the actuator applied (default).
        initial_box_scale: the initial states are drawn uniformly from the plant's
            initial-state box scaled about the target x0 by this factor (> 0; default
            1, the MJCF box): x0 + s (box - x0). Larger boxes take the controls out of
            h's affine range.
        divergence_cost: how a diverged simulation enters the time averages, one of
            :data:`DIVERGENCE_COST_MODES`: ``hold`` (default) each remaining step costs
            the stage cost of its last finite true state (u = 0) and every time
            average is over T; ``steps_run`` the old averaging over the steps run.
        sc_delay_steps: delay of each SC (sensor -> controller) packet in control
            steps: ``0`` (default, none), ``d`` (fixed), ``geometric(p)`` (P(k) =
            (1 - p)^k p, k = 0, 1, ...) or ``uniform(a, b)`` (inclusive); stored in
            canonical form. A state sent at step s arrives at s + d_s (rules in
            :mod:`wncs_mj.loop.closed_loop`, "Packet delays").
        ca_delay_steps: delay of each CA (controller -> actuator) command packet, same
            forms; a packet delayed N_c steps or more is dropped.
        decode: how the learned controllers decode the latent LQR's control, one of
            :data:`DECODE_CHOICES`: ``network`` (default, the paper's u = clip(g_rho(w*)))
            or ``projection`` (u* = argmin over the admissible box of (g_mu(u) - w*)'
            H (g_mu(u) - w*), H = R_hat + K_u' P K_u; a box QP for DKUC/DKAC). The
            oracle ignores it.
        replan: when the latent-LQR controllers roll a new plan, one of
            :data:`REPLAN_MODES`: ``every-step`` (default; a delivery anywhere replans
            the batch) or ``on-news`` (only the simulations whose information changed
            replan, the others shift their plan and append a step; equal up to float32
            rounding, :mod:`wncs_mj.control.koopman_lqr`). The oracle plans every step.
        feedforward: the learned controllers' latent-LQR feed-forward, one of
            :data:`FEEDFORWARDS`: ``equilibrium`` (default; w* = w_eq - K (z - z0), w_eq
            the least-squares latent input holding z0, DESIGN.md) or ``plain`` (the
            paper's eq. (lqr), w* = -K (z - z0)). The paper leaves open what holds a
            target that is no equilibrium at zero input. The oracle ignores it.
        sensor_policy: each loop's send decision, a registered sensor policy (built
            in: :data:`SENSOR_POLICIES`, default ``lyapunov``, the paper's
            drift-plus-penalty rule), or a plug-in's name once ``plugins`` registers it
            (:mod:`wncs_mj.plugins`).
        channel: the fading of both links, a registered channel (built in:
            :data:`CHANNELS`: ``rician`` (default, the paper's i.i.d. Rician block
            fading), ``gilbert-elliott`` (bursty two-state), ``trace`` (gains read from
            a file, ``channel.path``)), or a plug-in's name.
        power: how the links choose their transmit power, one of :data:`POWER_MODES`:
            ``least`` (default) the least power meeting ``outage`` (needs the channel's
            outage inverse; losses stay at the target whatever the SNR) or ``fixed``
            (``tx_power_w`` on both links; losses follow the SNR, kappa, path loss and
            the channel).
        tx_power_w: the transmit power (W, > 0) of both links under ``power = fixed``,
            also the battery energy of one SC transmission (J); None under ``least``.
        noise_psd_dbm_per_hz: noise power spectral density N0 (dBm/Hz; paper -168).
        bandwidth_hz: bandwidth W (Hz, > 0; paper 2.4e9).
        plugins: plug-in modules or ``.py`` files imported before the names are checked
            (and in every Ray worker before a block runs): what they register is then
            accepted by name (``--plugin``, repeatable).
        plugin_options: options of the plug-ins, ``KIND.KEY`` -> JSON value (KIND one of
            sensor_policy, controller, channel, medium_access; ``--plugin-option
            KIND.KEY=VALUE``, repeatable); each factory gets its kind's as ``options``.
    """

    plant: str = "double_pendulum_cubic"
    methods: tuple[str, ...] = METHODS
    actuator: str = "cache"
    checkpoints: Path | None = None
    sims: int = 100
    steps: int = 1000
    seed: int = 0
    outage: float = 1e-3
    snr_db: float = 20.0
    kappa: float = 10.0
    V: float = 10.0
    lam: float = 1.0
    delta: float = 0.3
    nc: int = 10
    path_loss_db: float = 0.0
    battery_j: float = 1.0
    sensing_j: float = 1e-5
    recharge_steps: int | None = None
    perfect_comms: bool = False
    force_ca_failures: int = 0
    ca_failure_start: int = 50
    noise_std: float = 1e-4
    clip: str = "range"
    ca_feedback: str = "ack"
    divergence_cost: str = "hold"
    initial_box_scale: float = 1.0
    sc_delay_steps: str = "0"
    ca_delay_steps: str = "0"
    decode: str = "network"
    replan: str = "every-step"
    feedforward: str = "equilibrium"
    sensor_policy: str = "lyapunov"
    channel: str = "rician"
    power: str = "least"
    tx_power_w: float | None = None
    noise_psd_dbm_per_hz: float = -168.0
    bandwidth_hz: float = 2.4e9
    plugins: tuple[str, ...] = ()
    plugin_options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        # the plug-ins first: the names below may be theirs
        if isinstance(self.plugins, str) or not all(isinstance(p, str) for p in tuple(self.plugins)):
            raise ConfigError(f"plugins={self.plugins!r}: expected a list of module names or .py paths")
        object.__setattr__(self, "plugins", tuple(load_plugins(tuple(self.plugins))))
        object.__setattr__(self, "plugin_options", canonical_options(self.plugin_options))
        SENSOR_POLICY_REGISTRY.entry(self.sensor_policy, "sensor_policy")
        CHANNEL_REGISTRY.entry(self.channel, "channel")
        if self.power not in POWER_MODES:
            raise ConfigError(f"power={self.power!r}: accepted are {', '.join(POWER_MODES)}")
        if self.power == "fixed":
            if self.tx_power_w is None:
                raise ConfigError("power='fixed' needs tx_power_w (W): give --tx-power-w P, or --power least")
            check_finite("tx_power_w", self.tx_power_w, low=0.0, high=1e12, low_open=True)
        elif self.tx_power_w is not None:
            raise ConfigError(f"tx_power_w={self.tx_power_w!r} with power='least': the least power is "
                              "computed from the outage target; drop tx_power_w or give --power fixed")
        check_finite("noise_psd_dbm_per_hz", self.noise_psd_dbm_per_hz, low=-300.0, high=300.0)
        check_finite("bandwidth_hz", self.bandwidth_hz, low=0.0, high=1e15, low_open=True)
        for name in ("sc_delay_steps", "ca_delay_steps"):
            object.__setattr__(self, name, canonical_delay(name, getattr(self, name)))
        if not isinstance(self.plant, str) or not self.plant:
            raise ConfigError(f"plant={self.plant!r}: expected a plant name or MJCF path")
        methods = tuple(self.methods)
        object.__setattr__(self, "methods", methods)
        if not methods:
            raise ConfigError(f"methods={methods!r}: expected at least one of {', '.join(METHODS)}")
        for m in methods:
            check_method(m)
        if len(set(methods)) != len(methods):
            raise ConfigError(f"methods={methods!r}: each method may appear once")
        if self.actuator not in ACTUATOR_POLICIES:
            raise ConfigError(
                f"actuator={self.actuator!r}: accepted are {', '.join(ACTUATOR_POLICIES)}"
            )
        for name, accepted in (("clip", CLIP_CHOICES), ("ca_feedback", CA_FEEDBACK_MODES),
                               ("divergence_cost", DIVERGENCE_COST_MODES), ("decode", DECODE_CHOICES),
                               ("replan", REPLAN_MODES), ("feedforward", FEEDFORWARDS)):
            if getattr(self, name) not in accepted:
                raise ConfigError(f"{name}={getattr(self, name)!r}: accepted are {', '.join(accepted)}")
        if self.checkpoints is not None:
            object.__setattr__(self, "checkpoints", Path(self.checkpoints))
        check_int("sims", self.sims, 1)
        check_int("steps", self.steps, 1)
        check_int("seed", self.seed, 0)
        check_int("nc", self.nc, 1)
        if self.ca_delay.min_steps >= self.nc:
            raise ConfigError(
                f"ca_delay_steps={self.ca_delay_steps!r} with nc={self.nc}: every command packet would be "
                f"delayed N_c steps or more and dropped (its plan has run out on arrival), so no action ever "
                f"reaches the actuator; accepted: a delay whose least value is below nc, or a larger --nc")
        check_int("force_ca_failures", self.force_ca_failures, 0)
        check_int("ca_failure_start", self.ca_failure_start, 0)
        if self.recharge_steps is not None:
            check_int("recharge_steps", self.recharge_steps, 1)
        check_finite("outage", self.outage)
        if not 0.0 < self.outage < 1.0:
            raise ConfigError(f"outage={self.outage!r}: the outage threshold must lie in (0, 1)")
        if self.outage < MIN_OUTAGE:
            raise ConfigError(f"outage={self.outage!r}: accepted {MIN_OUTAGE:g} .. 1 (--outage; below it the least "
                              "power that meets it leaves the range of a float)")
        for name in ("snr_db", "kappa", "V", "lam", "delta", "path_loss_db", "battery_j",
                     "sensing_j", "noise_std", "initial_box_scale"):
            check_finite(name, getattr(self, name))
        for name in ("kappa", "V", "lam", "path_loss_db", "sensing_j", "noise_std"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}={getattr(self, name)!r}: must be >= 0")
        for name in ("delta", "battery_j", "initial_box_scale"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name}={getattr(self, name)!r}: must be > 0")
        for name, (low, high, unit) in VALUE_RANGES.items():
            v = getattr(self, name)
            if not low <= v <= high:
                flag = {"lam": "lambda"}.get(name, name).replace("_", "-")
                raise ConfigError(f"{name}={v!r}: accepted {low:g} .. {high:g} {unit} (--{flag})")
        if self.force_ca_failures > 0 and self.ca_failure_start + self.force_ca_failures > self.steps:
            raise ConfigError(
                f"force_ca_failures={self.force_ca_failures}: steps {self.ca_failure_start}.."
                f"{self.ca_failure_start + self.force_ca_failures - 1} do not fit in "
                f"steps={self.steps}; accepted is ca_failure_start + K <= steps"
            )

    @property
    def sc_delay(self) -> DelaySpec:
        """The SC link's delay distribution (``sc_delay_steps`` parsed)."""
        return parse_delay(self.sc_delay_steps)

    @property
    def ca_delay(self) -> DelaySpec:
        """The CA link's delay distribution (``ca_delay_steps`` parsed)."""
        return parse_delay(self.ca_delay_steps)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings (paths as strings, tuples as lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Path):
                v = str(v)
            elif f.name == "plugin_options":
                v = {k: list(x) if isinstance(x, tuple) else x for k, x in v}
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out




def canonical_delay(name: str, value: str) -> str:
    """``str(parse_delay(value))``: the canonical spelling of a delay setting.

    Raises:
        ConfigError: ``value`` is no delay spec (the message names ``name``, the value
            and the accepted forms).
    """
    try:
        return str(parse_delay(value))
    except ValueError as exc:
        raise ConfigError(f"{name}: {exc}") from None
