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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import chndtr, chndtrix

from wncs_mj.errors import ConfigError
from wncs_mj.validation import check_finite

__all__ = [
    "RicianChannel",
    "RicianChannelConfig",
    "db_to_linear",
    "dbm_per_hz_to_w_per_hz",
    "linear_to_db",
]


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
        # gamma0 N0 W L (W): the power at which |h|^2 = 1 exactly meets the threshold.
        self.reference_power_w: float = (
            self.snr_threshold_linear * self.noise_psd_w_per_hz * config.bandwidth_hz * self.path_loss_linear
        )

    # -- statistics ---------------------------------------------------------------
    def gain_cdf(self, x: float | np.ndarray) -> np.ndarray:
        """P(|h|^2 <= x) for x >= 0 (same shape as x)."""
        k = self.config.kappa
        x_arr = np.maximum(np.asarray(x, dtype=float), 0.0)
        return np.asarray(chndtr(2.0 * (1.0 + k) * x_arr, 2.0, 2.0 * k))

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
        k = self.config.kappa
        los = math.sqrt(k / (1.0 + k)) * complex(math.cos(self.config.los_phase_rad), math.sin(self.config.los_phase_rad))
        sigma = math.sqrt(1.0 / (2.0 * (1.0 + k)))  # per real dimension of CN(0, 1/(1+k))
        re = rng.standard_normal(shape)
        im = rng.standard_normal(shape)
        h_re = los.real + sigma * re
        h_im = los.imag + sigma * im
        return h_re * h_re + h_im * h_im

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
