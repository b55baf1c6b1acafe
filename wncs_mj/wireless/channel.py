"""Rician block-fading link: outage probability, least power, per-step success.

Paper section II-B (eq. ``outage_final``). The channel coefficient is

    h = sqrt(kappa / (1 + kappa)) e^{j phi} + sqrt(1 / (1 + kappa)) h_nlos,
    h_nlos ~ CN(0, 1),

so E|h|^2 = 1. A packet sent with power p (W) gets through iff its SNR
p |h|^2 / (N0 W L) >= gamma0, with N0 the noise power spectral density (W/Hz),
W the bandwidth (Hz), L the linear path loss (>= 1 for a loss of >= 0 dB) and
gamma0 the SNR threshold (linear). The outage probability is the CDF of |h|^2 at
x = gamma0 N0 W L / p:

    O(p) = 1 - Q1(sqrt(2 kappa), sqrt(2 (1 + kappa) x))
         = ncx2.cdf(2 (1 + kappa) x, df=2, nc=2 kappa),

because 2 (1 + kappa) |h|^2 is non-central chi-square with 2 degrees of freedom and
non-centrality 2 kappa. scipy.special.chndtr / chndtrix evaluate it and its inverse.

Unit conversions (dB, dBm/Hz) live here and nowhere else.

Channel plug-ins (a plug-in kind, :mod:`wncs_mj.plugins`). A channel is an object with

    draw_gains(rng, steps) -> (steps,) float >= 0     # |h_t|^2 of one link, t = 0..steps-1

called once per simulation and link (SC, CA) with that link's own generator, before the
run (so every method of a comparison sees the same gains). A packet sent at t with power
p survives iff p |h_t|^2 >= gamma0 N0 W L (:func:`reference_power_w`, from the
evaluation's ``snr_db``, ``noise_psd_dbm_per_hz``, ``bandwidth_hz`` and ``path_loss_db``).
The transmit power (:func:`transmit_power_w`, ``EvaluationConfig.power``):

- ``least`` (default, the paper's): the least power meeting the outage target O~,
  p = gamma0 N0 W L / F^-1(O~), which needs the channel's outage inverse
  ``gain_quantile(probability)`` (the x with P(|h|^2 <= x) = probability); the losses
  then stay at O~ whatever the SNR;
- ``fixed``: ``tx_power_w`` on both links; the losses then follow the SNR threshold,
  the K-factor, the path loss and the channel's own law.

Built-ins (:data:`BUILTIN_CHANNELS`): ``rician`` (:class:`RicianChannel`, i.i.d. block
fading, the paper's), ``gilbert-elliott`` (:class:`GilbertElliottChannel`, a two-state
Markov chain of Rician states: bursty losses) and ``trace`` (:class:`TraceChannel`, gains
read from a ``.npy`` or CSV file). Their options come from ``--plugin-option
channel.KEY=VALUE``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import chndtr, chndtrix

from wncs_mj.errors import ConfigError
from wncs_mj.plugins import CHANNELS as CHANNEL_REGISTRY
from wncs_mj.validation import check_finite

__all__ = [
    "BUILTIN_CHANNELS",
    "GilbertElliottChannel",
    "GilbertElliottConfig",
    "POWER_MODES",
    "RicianChannel",
    "RicianChannelConfig",
    "db_to_linear",
    "dbm_per_hz_to_w_per_hz",
    "linear_to_db",
    "reference_power_w",
    "transmit_power_w",
    "TraceChannel",
]

POWER_MODES: tuple[str, ...] = ("least", "fixed")
"""How the links choose their transmit power (module docstring)."""


def reference_power_w(snr_threshold_db: float, noise_psd_dbm_per_hz: float, bandwidth_hz: float,
                      path_loss_db: float) -> float:
    """gamma0 N0 W L (W): the power at which |h|^2 = 1 exactly meets the SNR threshold."""
    return float(float(db_to_linear(snr_threshold_db)) * dbm_per_hz_to_w_per_hz(noise_psd_dbm_per_hz)
                 * bandwidth_hz * float(db_to_linear(path_loss_db)))


def db_to_linear(value_db: float | np.ndarray) -> float | np.ndarray:
    """Power ratio from decibels: 10^(value_db / 10) (float in, float out)."""
    if isinstance(value_db, np.ndarray):
        return np.power(10.0, value_db.astype(float) / 10.0)
    return 10.0 ** (float(value_db) / 10.0)


def linear_to_db(value: float | np.ndarray) -> float | np.ndarray:
    """Decibels from a positive power ratio: 10 log10(value)."""
    if isinstance(value, np.ndarray):
        return 10.0 * np.log10(value)
    return 10.0 * math.log10(float(value))


def dbm_per_hz_to_w_per_hz(value_dbm_per_hz: float) -> float:
    """Noise power spectral density in W/Hz from dBm/Hz (0 dBm = 1 mW)."""
    return 1e-3 * 10.0 ** (float(value_dbm_per_hz) / 10.0)


@dataclass(frozen=True)
class RicianChannelConfig:
    """One wireless link (SC or CA).

    Attributes:
        kappa: Rician LOS factor K >= 0 (0 = Rayleigh). Paper: 10.
        los_phase_rad: LOS phase phi (rad); it does not change |h|^2 statistics.
        snr_threshold_db: gamma0 in dB (gamma0 = 2^R_b - 1 linear). Default 20 dB.
        noise_psd_dbm_per_hz: N0 in dBm/Hz. Paper: -168.
        bandwidth_hz: W in Hz. Paper: 2.4e9.
        path_loss_db: large-scale path loss L in dB (>= 0), default 0 (the paper has none).
        outage_threshold: target outage O_tilde in (0, 1) that sets the link's power.
    """

    kappa: float = 10.0
    los_phase_rad: float = 0.0
    snr_threshold_db: float = 20.0
    noise_psd_dbm_per_hz: float = -168.0
    bandwidth_hz: float = 2.4e9
    path_loss_db: float = 0.0
    outage_threshold: float = 1e-3

    def __post_init__(self) -> None:
        check_finite("kappa", self.kappa, low=0.0)
        check_finite("los_phase_rad", self.los_phase_rad)
        check_finite("snr_threshold_db", self.snr_threshold_db)
        check_finite("noise_psd_dbm_per_hz", self.noise_psd_dbm_per_hz)
        check_finite("bandwidth_hz", self.bandwidth_hz, low=0.0, low_open=True)
        check_finite("path_loss_db", self.path_loss_db, low=0.0)
        check_finite("outage_threshold", self.outage_threshold, low=0.0, high=1.0, low_open=True, high_open=True)


class RicianChannel:
    """Rician block fading with a fresh, independent gain every step (vectorised)."""

    def __init__(self, config: RicianChannelConfig) -> None:
        if not isinstance(config, RicianChannelConfig):
            raise ConfigError(f"config={config!r} is not a RicianChannelConfig")
        self.config = config
        self.snr_threshold_linear: float = float(db_to_linear(config.snr_threshold_db))
        self.noise_psd_w_per_hz: float = dbm_per_hz_to_w_per_hz(config.noise_psd_dbm_per_hz)
        self.path_loss_linear: float = float(db_to_linear(config.path_loss_db))
        self.los_phase_rad: float = config.los_phase_rad
        # gamma0 N0 W L (W): the power at which |h|^2 = 1 exactly meets the threshold.
        self.reference_power_w: float = reference_power_w(config.snr_threshold_db, config.noise_psd_dbm_per_hz,
                                                          config.bandwidth_hz, config.path_loss_db)

    # -- statistics ---------------------------------------------------------------
    def gain_cdf(self, x: float | np.ndarray) -> np.ndarray:
        """P(|h|^2 <= x) for x >= 0 (same shape as x)."""
        return rician_gain_cdf(x, self.config.kappa)

    def gain_quantile(self, probability: float | np.ndarray) -> np.ndarray:
        """The x with P(|h|^2 <= x) = probability, probability in (0, 1)."""
        k = self.config.kappa
        return np.asarray(chndtrix(np.asarray(probability, dtype=float), 2.0, 2.0 * k)) / (2.0 * (1.0 + k))

    def outage_probability(self, power_w: float | np.ndarray) -> np.ndarray:
        """O(p) = F_{|h|^2}(gamma0 N0 W L / p) for transmit powers p >= 0 W (p = 0 gives 1).

        Returns an array of the same shape as ``power_w``.
        """
        p = np.asarray(power_w, dtype=float)
        if np.any(~np.isfinite(p)) or np.any(p < 0):
            raise ConfigError(f"power_w={power_w!r} has negative or non-finite entries; accepted: finite powers >= 0 W")
        with np.errstate(divide="ignore"):
            x = np.where(p > 0, self.reference_power_w / np.where(p > 0, p, 1.0), np.inf)
        out = np.where(np.isinf(x), 1.0, self.gain_cdf(np.where(np.isinf(x), 0.0, x)))
        return np.asarray(out, dtype=float)

    def least_power_w(self, outage_threshold: float | None = None) -> float:
        """The least power (W) with O(p) <= outage_threshold (default: the config's)."""
        o = self.config.outage_threshold if outage_threshold is None else outage_threshold
        o = check_finite("outage_threshold", o, low=0.0, high=1.0, low_open=True, high_open=True)
        return float(self.reference_power_w / float(self.gain_quantile(o)))

    # -- sampling -----------------------------------------------------------------
    def draw_gains(self, rng: np.random.Generator, shape: int | tuple[int, ...]) -> np.ndarray:
        """Draw |h|^2 (dimensionless, E|h|^2 = 1) of the given shape."""
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng={rng!r} is not a numpy.random.Generator")
        return _rician_draw(rng, shape, self.config.kappa, self.config.los_phase_rad)

    def transmit(self, rng: np.random.Generator, power_w: np.ndarray) -> np.ndarray:
        """One step of transmissions with fresh fading.

        Args:
            rng: generator for the fading draws.
            power_w: (N,) transmit powers in W (0 = not sent, always fails).
        Returns:
            (N,) bool, True where p |h|^2 / (N0 W L) >= gamma0.
        """
        p = np.asarray(power_w, dtype=float)
        if p.ndim != 1:
            raise ConfigError(f"power_w has shape {p.shape}; accepted: a 1-D array (N,)")
        if np.any(~np.isfinite(p)) or np.any(p < 0):
            raise ConfigError("power_w has negative or non-finite entries; accepted: finite powers >= 0 W")
        gains = self.draw_gains(rng, p.shape)
        # p |h|^2 / (N0 W L) >= gamma0  <=>  p |h|^2 >= gamma0 N0 W L
        return (p > 0) & (p * gains >= self.reference_power_w)


# ----------------------------------------------------------------------------------------
# Channel plug-ins: the built-ins beside the paper's Rician channel, and the link powers


def rician_gain_cdf(x: float | np.ndarray, kappa: float) -> np.ndarray:
    """P(|h|^2 <= x) of a unit-mean Rician power gain with K-factor ``kappa``."""
    x_arr = np.maximum(np.asarray(x, dtype=float), 0.0)
    return np.asarray(chndtr(2.0 * (1.0 + kappa) * x_arr, 2.0, 2.0 * kappa))


def _rician_draw(rng: np.random.Generator, shape: int | tuple[int, ...], kappa: float,
                 los_phase_rad: float = 0.0) -> np.ndarray:
    """Unit-mean Rician |h|^2 of ``shape`` (two standard-normal draws per entry, real first)."""
    los = math.sqrt(kappa / (1.0 + kappa)) * complex(math.cos(los_phase_rad), math.sin(los_phase_rad))
    sigma = math.sqrt(1.0 / (2.0 * (1.0 + kappa)))  # per real dimension of CN(0, 1/(1+kappa))
    re = rng.standard_normal(shape)
    im = rng.standard_normal(shape)
    h_re = los.real + sigma * re
    h_im = los.imag + sigma * im
    return h_re * h_re + h_im * h_im


def _options(name: str, options: dict[str, object] | None, accepted: dict[str, object]) -> dict[str, object]:
    """``accepted`` (the defaults) updated by ``options``; an unknown key is refused."""
    given = dict(options or {})
    unknown = sorted(set(given) - set(accepted))
    if unknown:
        raise ConfigError(f"channel {name!r}: unknown option {', '.join(map(repr, unknown))}; accepted are "
                          f"{', '.join(f'channel.{k}' for k in accepted)}")
    return {**accepted, **given}


@dataclass(frozen=True)
class GilbertElliottConfig:
    """A two-state (good / bad) Markov fading channel.

    Attributes:
        p_good_to_bad: P(bad at t+1 | good at t), in (0, 1).
        p_bad_to_good: P(good at t+1 | bad at t), in (0, 1); the mean burst lasts
            1 / p_bad_to_good steps.
        good_gain_db: mean power gain E|h|^2 of the good state (dB).
        bad_gain_db: mean power gain of the bad state (dB), e.g. a shadowed link.
        good_kappa: Rician K-factor of the good state (>= 0).
        bad_kappa: Rician K-factor of the bad state (>= 0; 0 is Rayleigh).
    """

    p_good_to_bad: float = 0.05
    p_bad_to_good: float = 0.3
    good_gain_db: float = 0.0
    bad_gain_db: float = -15.0
    good_kappa: float = 10.0
    bad_kappa: float = 0.0

    def __post_init__(self) -> None:
        for name in ("p_good_to_bad", "p_bad_to_good"):
            check_finite(f"channel.{name}", getattr(self, name), low=0.0, high=1.0, low_open=True, high_open=True)
        for name in ("good_gain_db", "bad_gain_db"):
            check_finite(f"channel.{name}", getattr(self, name), low=-200.0, high=200.0)
        for name in ("good_kappa", "bad_kappa"):
            check_finite(f"channel.{name}", getattr(self, name), low=0.0, high=1e6)

    @property
    def bad_share(self) -> float:
        """The stationary share of bad steps, p_gb / (p_gb + p_bg)."""
        return self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good)


class GilbertElliottChannel:
    """Bursty fading: a Gilbert–Elliott chain of a good and a bad Rician state.

    Per link the state starts from the chain's stationary law and moves each step
    (:class:`GilbertElliottConfig`); |h_t|^2 is the state's mean gain times a fresh
    unit-mean Rician gain of the state's K-factor. ``gain_quantile`` inverts the stationary
    mixture's CDF (so ``power = least`` meets the outage target on average, with losses
    clustered in the bad bursts)."""

    def __init__(self, config: GilbertElliottConfig) -> None:
        if not isinstance(config, GilbertElliottConfig):
            raise ConfigError(f"config={config!r} is not a GilbertElliottConfig")
        self.config = config
        self._mean = (float(db_to_linear(config.good_gain_db)), float(db_to_linear(config.bad_gain_db)))

    def states(self, rng: np.random.Generator, steps: int) -> np.ndarray:
        """(steps,) bool, the link is in the bad state at step t (one uniform for the
        initial state, then one per step)."""
        c = self.config
        bad = np.empty(int(steps), dtype=bool)
        s = bool(rng.random() < c.bad_share)
        u = rng.random(int(steps))
        for t in range(int(steps)):
            bad[t] = s
            s = bool(u[t] >= c.p_bad_to_good) if s else bool(u[t] < c.p_good_to_bad)
        return bad

    def draw_gains(self, rng: np.random.Generator, steps: int) -> np.ndarray:
        """(steps,) |h_t|^2 of one link."""
        c = self.config
        bad = self.states(rng, steps)
        good_gain = self._mean[0] * _rician_draw(rng, int(steps), c.good_kappa)
        bad_gain = self._mean[1] * _rician_draw(rng, int(steps), c.bad_kappa)
        return np.where(bad, bad_gain, good_gain)

    def gain_cdf(self, x: float | np.ndarray) -> np.ndarray:
        """P(|h|^2 <= x) under the stationary mixture of the two states."""
        c = self.config
        x_arr = np.asarray(x, dtype=float)
        pb = c.bad_share
        return ((1.0 - pb) * rician_gain_cdf(x_arr / self._mean[0], c.good_kappa)
                + pb * rician_gain_cdf(x_arr / self._mean[1], c.bad_kappa))

    def gain_quantile(self, probability: float) -> float:
        """The x with P(|h|^2 <= x) = probability (the stationary mixture, by bisection)."""
        from scipy.optimize import brentq

        p = check_finite("outage", probability, low=0.0, high=1.0, low_open=True, high_open=True)
        hi = max(self._mean) * 2.0
        while float(self.gain_cdf(hi)) < p:
            hi *= 2.0
        return float(brentq(lambda v: float(self.gain_cdf(v)) - p, 0.0, hi, xtol=1e-300, rtol=1e-12))


class TraceChannel:
    """Gains read from a measured or generated trace: a ``.npy`` or CSV file of |h|^2
    (``unit = linear``, default) or of 10 log10 |h|^2 (``unit = db``), one row (1-D) or
    several rows (2-D: one trace per row).

    Per link, the generator picks a row and a start offset uniformly, and the link reads
    ``steps`` consecutive values from there (wrapping around the row's end); so the same
    seed reads the same windows. ``gain_quantile`` is the trace's empirical quantile (the
    smallest value whose empirical CDF reaches the probability)."""

    def __init__(self, gains: np.ndarray, source: str = "trace") -> None:
        arr = np.asarray(gains, dtype=float)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.size == 0:
            raise ConfigError(f"channel 'trace' {source}: shape {np.shape(gains)}; accepted a 1-D trace or a "
                              "2-D array of one trace per row, non-empty")
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ConfigError(f"channel 'trace' {source}: gains must be finite and >= 0 (|h|^2, linear); "
                              "a dB trace needs channel.unit=db")
        self.gains, self.source = arr, source

    @classmethod
    def from_file(cls, path: str | Path, unit: str = "linear") -> "TraceChannel":
        """Read a ``.npy`` or ``.csv`` trace (``unit``: ``linear`` |h|^2 or ``db``)."""
        if unit not in ("linear", "db"):
            raise ConfigError(f"channel.unit={unit!r}: accepted are linear, db")
        p = Path(path).expanduser()
        if not p.is_file():
            raise ConfigError(f"channel.path={str(path)!r}: no such file; accepted a .npy or .csv trace of |h|^2")
        try:
            if p.suffix.lower() == ".npy":
                data = np.load(p, allow_pickle=False)
            elif p.suffix.lower() == ".csv":
                data = np.loadtxt(p, delimiter=",", ndmin=1)
            else:
                raise ConfigError(f"channel.path={str(path)!r}: accepted a .npy or .csv file")
        except (OSError, ValueError) as exc:
            raise ConfigError(f"channel.path={str(path)!r}: cannot be read ({str(exc).splitlines()[0]})") from None
        if unit == "db":
            data = np.power(10.0, np.asarray(data, dtype=float) / 10.0)
        return cls(data, source=str(p))

    def draw_gains(self, rng: np.random.Generator, steps: int) -> np.ndarray:
        """(steps,) consecutive gains from a random row and offset (wrapping)."""
        rows, length = self.gains.shape
        row = int(rng.integers(rows))
        start = int(rng.integers(length))
        return np.take(self.gains[row], start + np.arange(int(steps)), mode="wrap")

    def gain_quantile(self, probability: float) -> float:
        """The trace's empirical ``probability``-quantile (inverted CDF)."""
        p = check_finite("outage", probability, low=0.0, high=1.0, low_open=True, high_open=True)
        return float(np.quantile(self.gains, p, method="inverted_cdf"))


def transmit_power_w(channel: object, reference_w: float, power: str, outage: float,
                     tx_power_w: float | None, channel_name: str) -> float:
    """The links' transmit power (W) under ``power`` (:data:`POWER_MODES`): ``least``
    gamma0 N0 W L / F^-1(O~) (the channel's ``gain_quantile``), ``fixed`` ``tx_power_w``.

    Raises:
        ConfigError: ``least`` with a channel that has no ``gain_quantile``, a quantile
            that gives no finite power, or a bad mode.
    """
    if power == "fixed":
        return check_finite("tx_power_w", tx_power_w, low=0.0, low_open=True)
    if power != "least":
        raise ConfigError(f"power={power!r}: accepted are {', '.join(POWER_MODES)}")
    quantile = getattr(channel, "gain_quantile", None)
    if quantile is None:
        raise ConfigError(f"channel {channel_name!r} has no outage inverse (gain_quantile): power=least "
                          "needs one; accepted --power fixed --tx-power-w P")
    q = float(quantile(outage))
    p = reference_w / q if q > 0 else math.inf
    if not (math.isfinite(p) and p > 0):
        raise ConfigError(f"channel {channel_name!r}: outage {outage:g} needs a gain quantile > 0 (got {q:g}), "
                          f"so no finite power meets it; accepted a larger --outage or --power fixed")
    return float(p)


def draw_link_gains(channel: object, rng: np.random.Generator, steps: int, channel_name: str) -> np.ndarray:
    """``channel.draw_gains(rng, steps)`` checked: (steps,) finite floats >= 0.

    Raises:
        ConfigError: another shape, or a negative or non-finite gain (naming the channel).
    """
    g = np.asarray(channel.draw_gains(rng, steps), dtype=np.float64)  # type: ignore[attr-defined]
    if g.shape != (steps,):
        raise ConfigError(f"channel {channel_name!r}: draw_gains returned shape {g.shape}; accepted ({steps},) "
                          "power gains |h|^2")
    if not (g.min(initial=0.0) >= 0.0 and np.isfinite(g).all()):
        raise ConfigError(f"channel {channel_name!r}: draw_gains returned negative or non-finite gains; "
                          "accepted finite |h|^2 >= 0")
    return g


def _rician_factory(plant: object, config: object, options: dict[str, object] | None = None) -> RicianChannel:
    """The built-in ``rician`` channel: the config's kappa, SNR threshold, noise, bandwidth,
    path loss and outage target (option ``channel.los_phase_rad``)."""
    o = _options("rician", options, {"los_phase_rad": 0.0})
    c = config
    return RicianChannel(RicianChannelConfig(
        kappa=c.kappa, los_phase_rad=float(o["los_phase_rad"]), snr_threshold_db=c.snr_db,  # type: ignore[attr-defined]
        noise_psd_dbm_per_hz=c.noise_psd_dbm_per_hz, bandwidth_hz=c.bandwidth_hz,  # type: ignore[attr-defined]
        path_loss_db=c.path_loss_db, outage_threshold=c.outage))  # type: ignore[attr-defined]


def _gilbert_elliott_factory(plant: object, config: object,
                             options: dict[str, object] | None = None) -> GilbertElliottChannel:
    """The built-in ``gilbert-elliott`` channel (:class:`GilbertElliottConfig`; options
    ``channel.<field>``; ``good_kappa`` defaults to the config's kappa)."""
    defaults = {f: getattr(GilbertElliottConfig, f) for f in GilbertElliottConfig.__dataclass_fields__}
    defaults["good_kappa"] = float(config.kappa)  # type: ignore[attr-defined]
    o = _options("gilbert-elliott", options, defaults)
    try:
        return GilbertElliottChannel(GilbertElliottConfig(**{k: float(v) for k, v in o.items()}))  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"channel 'gilbert-elliott': {exc}; accepted numbers") from None


def _trace_factory(plant: object, config: object, options: dict[str, object] | None = None) -> TraceChannel:
    """The built-in ``trace`` channel: options ``channel.path`` (required) and
    ``channel.unit`` (``linear`` or ``db``)."""
    o = _options("trace", options, {"path": None, "unit": "linear"})
    if not o["path"]:
        raise ConfigError("channel 'trace' needs its file: --plugin-option channel.path=FILE.npy|FILE.csv")
    return TraceChannel.from_file(str(o["path"]), unit=str(o["unit"]))


BUILTIN_CHANNELS: dict[str, object] = {"rician": _rician_factory, "gilbert-elliott": _gilbert_elliott_factory,
                                       "trace": _trace_factory}
"""The shipped channels' factories, registered here in :data:`wncs_mj.plugins.CHANNELS`."""

for _name, _factory in BUILTIN_CHANNELS.items():
    CHANNEL_REGISTRY.register(_name, _factory, builtin=True)
