"""Deep Koopman models with control: the paper's proposed model and the two baselines.

All three share one interface (docs/interfaces.md) and one state embedding

    z = g_x(x) = [x_n, g_phi(x_n)],     x_n = (x - mean) / std,

so the first ``D`` latent coordinates are the normalised state and ``decode_state`` is a
linear read-out. They differ only in how the control enters the latent dynamics:

* ``proposed`` (paper, Sec. IV-A): ``w = g_mu(u)``, ``z' = K_x z + K_u w``, ``u = g_rho(w)``.
* ``dkuc`` (Shi & Meng 2022): the latent control is the raw control, ``z' = A z + B u``.
* ``dkac`` (Shi & Meng 2022, control-affine): ``z' = A z + B (g(x) * u)`` with an MLP gain
  ``g(x)`` (one per input); the decoder is ``u = v / g(x)`` with ``|g|`` floored at
  ``gain_floor`` so it never divides by (nearly) zero.

Shapes: ``B`` batch, ``T`` steps, ``D`` state dim, ``D'`` control dim, ``q = D + latent_dim``
latent state dim, ``q'`` latent control dim (``control_latent_dim`` for proposed, ``D'``
for the baselines). States and controls are in SI units, un-normalised, on the way in and
out of every public method.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from wncs_mj.errors import ConfigError

MODEL_KINDS: tuple[str, ...] = ("proposed", "dkuc", "dkac")


def config_to_dict(config: Any) -> dict[str, Any]:
    """A frozen config dataclass as a JSON-friendly dict (tuple fields become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(config).items()}


def config_from_dict(cls: type, d: dict[str, Any]) -> Any:
    """Inverse of :func:`config_to_dict` for the dataclass ``cls``: list values become
    tuples; unknown keys raise ConfigError naming the accepted ones."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} keys {sorted(unknown)}; accepted: {sorted(names)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass(frozen=True)
class KoopmanConfig:
    """Architecture of one deep Koopman model (paper's NN table by default).

    Attributes:
        kind: one of ``MODEL_KINDS``.
        state_dim: D, the plant's state dimension.
        control_dim: D', the plant's control dimension.
        latent_dim: number of learned embedding coordinates (q - D); paper: 20.
        hidden: widths of the hidden ReLU layers of every MLP; paper: (128, 128, 128).
        control_latent_dim: q' for the proposed model (None -> D', the paper's choice);
            ignored by the baselines, whose latent control has D' entries.
        gain_floor: DKAC only, the least |g(x)| used when decoding u = v / g(x).
        latent_decay_init: initial diagonal of K_x on the learned coordinates (the state
            block starts at the identity). A value < 1 starts the learned coordinates as
            decaying modes: starting them near 1 leaves spurious, weakly controllable
            latent modes with |lambda| slightly above 1, which the latent LQR must then
            stabilise with very large gains.
    """

    kind: str
    state_dim: int
    control_dim: int
    latent_dim: int = 20
    hidden: tuple[int, ...] = (128, 128, 128)
    control_latent_dim: int | None = None
    gain_floor: float = 1e-2
    latent_decay_init: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise ConfigError(f"model kind {self.kind!r} is not one of {', '.join(MODEL_KINDS)}")
        for name in ("state_dim", "control_dim"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"{name}={value!r}: must be a positive integer")
        if not isinstance(self.latent_dim, (int, np.integer)) or self.latent_dim < 0:
            raise ConfigError(f"latent_dim={self.latent_dim!r}: must be an integer >= 0")
        hidden = tuple(self.hidden)
        if not hidden or any(not isinstance(h, (int, np.integer)) or h < 1 for h in hidden):
            raise ConfigError(f"hidden={self.hidden!r}: must be a non-empty tuple of positive integers")
        object.__setattr__(self, "hidden", tuple(int(h) for h in hidden))
        if self.control_latent_dim is not None and (
            not isinstance(self.control_latent_dim, (int, np.integer)) or self.control_latent_dim < 1
        ):
            raise ConfigError(
                f"control_latent_dim={self.control_latent_dim!r}: must be a positive integer or None"
            )
        if not (np.isfinite(self.gain_floor) and self.gain_floor > 0):
            raise ConfigError(f"gain_floor={self.gain_floor!r}: must be a positive finite number")
        if not (np.isfinite(self.latent_decay_init) and 0.0 <= self.latent_decay_init <= 1.0):
            raise ConfigError(f"latent_decay_init={self.latent_decay_init!r}: must be in [0, 1]")

    @property
    def q(self) -> int:
        """Latent state dimension q = D + latent_dim."""
        return self.state_dim + self.latent_dim

    @property
    def q_control(self) -> int:
        """Latent control dimension q'."""
        if self.kind == "proposed":
            return self.control_latent_dim or self.control_dim
        return self.control_dim

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (tuples become lists)."""
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "KoopmanConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ConfigError."""
        return config_from_dict(cls, d)


def _init_linear(layer: nn.Linear, generator: torch.Generator) -> None:
    """PyTorch's default Linear init (uniform +-1/sqrt(fan_in)), from an explicit generator."""
    bound = 1.0 / np.sqrt(layer.in_features)
    with torch.no_grad():
        layer.weight.uniform_(-bound, bound, generator=generator)
        if layer.bias is not None:
            layer.bias.uniform_(-bound, bound, generator=generator)


def mlp(n_in: int, hidden: tuple[int, ...], n_out: int, generator: torch.Generator) -> nn.Sequential:
    """Fully connected net n_in -> hidden... (ReLU) -> n_out (linear output)."""
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        lin = nn.Linear(width, h)
        _init_linear(lin, generator)
        layers += [lin, nn.ReLU()]
        width = h
    out = nn.Linear(width, n_out)
    _init_linear(out, generator)
    layers.append(out)
    return nn.Sequential(*layers)


class KoopmanModel(nn.Module):
    """One deep Koopman model (kind in ``MODEL_KINDS``); see the module docstring.

    Args:
        config: architecture.
        state_mean: (D,) mean of the training states (SI units), stored in the model.
        state_std: (D,) std of the training states; entries below 1e-8 are set to 1.
        seed: seeds the explicit torch.Generator used for initialisation (same seed,
            same initial weights).
    """

    def __init__(
        self,
        config: KoopmanConfig,
        state_mean: np.ndarray | None = None,
        state_std: np.ndarray | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.config = config
        D, Dp, q, qp = config.state_dim, config.control_dim, config.q, config.q_control
        mean = np.zeros(D) if state_mean is None else np.asarray(state_mean, dtype=np.float64)
        std = np.ones(D) if state_std is None else np.asarray(state_std, dtype=np.float64)
        if mean.shape != (D,) or std.shape != (D,):
            raise ConfigError(f"state_mean/state_std must have shape ({D},), got {mean.shape}/{std.shape}")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std))):
            raise ConfigError("state_mean/state_std must be finite")
        std = np.where(std < 1e-8, 1.0, std)
        self.register_buffer("state_mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("state_std", torch.as_tensor(std, dtype=torch.float32))

        gen = torch.Generator().manual_seed(int(seed))
        self.state_encoder = mlp(D, config.hidden, config.latent_dim, gen) if config.latent_dim > 0 else None
        self.K_x = nn.Linear(q, q, bias=False)
        self.K_u = nn.Linear(qp, q, bias=False)
        with torch.no_grad():
            # One control period is short, so the state block starts at x' ~ x.
            diag = torch.ones(q)
            diag[D:] = config.latent_decay_init
            self.K_x.weight.copy_(torch.diag(diag) + 0.01 * torch.randn(q, q, generator=gen))
            self.K_u.weight.copy_(0.1 * torch.randn(q, qp, generator=gen) / np.sqrt(qp))
        self.control_encoder: nn.Module | None = None
        self.control_decoder: nn.Module | None = None
        self.gain_net: nn.Module | None = None
        if config.kind == "proposed":
            self.control_encoder = mlp(Dp, config.hidden, qp, gen)
            self.control_decoder = mlp(qp, config.hidden, Dp, gen)
        elif config.kind == "dkac":
            self.gain_net = mlp(D, config.hidden, Dp, gen)
            with torch.no_grad():  # start at g(x) ~ 1 so u and v agree initially
                last = self.gain_net[-1]
                last.weight.mul_(0.1)
                last.bias.fill_(1.0)

    # ------------------------------------------------------------------ properties
    @property
    def kind(self) -> str:
        """Model kind: "proposed", "dkuc" or "dkac"."""
        return self.config.kind

    @property
    def state_dim(self) -> int:
        return self.config.state_dim

    @property
    def control_dim(self) -> int:
        return self.config.control_dim

    @property
    def q(self) -> int:
        return self.config.q

    @property
    def q_control(self) -> int:
        return self.config.q_control

    # ------------------------------------------------------------------ normalisation
    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        """(..., D) SI state -> (..., D) normalised state."""
        return (x - self.state_mean) / self.state_std

    def denormalise(self, x_n: torch.Tensor) -> torch.Tensor:
        """(..., D) normalised state -> (..., D) SI state."""
        return x_n * self.state_std + self.state_mean

    # ------------------------------------------------------------------ maps
    def encode_state(self, x: torch.Tensor) -> torch.Tensor:
        """g_x: (..., D) raw state -> (..., q) latent state [x_n, g_phi(x_n)]."""
        x_n = self.normalise(x)
        if self.state_encoder is None:
            return x_n
        return torch.cat([x_n, self.state_encoder(x_n)], dim=-1)

    def decode_state(self, z: torch.Tensor) -> torch.Tensor:
        """(..., q) latent -> (..., D) raw state (the x part of z, de-normalised)."""
        return self.denormalise(z[..., : self.state_dim])

    def gain(self, x: torch.Tensor) -> torch.Tensor:
        """DKAC's input gain g(x): (..., D) raw state -> (..., D'), |g| >= gain_floor."""
        if self.gain_net is None:
            raise ConfigError(f"gain(x) exists only for dkac models, not {self.kind!r}")
        g = self.gain_net(self.normalise(x))
        floor = self.config.gain_floor
        sign = torch.where(g >= 0, torch.ones_like(g), -torch.ones_like(g))
        return sign * torch.clamp(g.abs(), min=floor)

    def encode_control(self, u: torch.Tensor, x: torch.Tensor | None = None) -> torch.Tensor:
        """(..., D') control (before h) -> (..., q') latent control.

        ``x`` (..., D) is the raw state at which u is applied; only DKAC uses it.
        """
        if self.kind == "proposed":
            assert self.control_encoder is not None
            return self.control_encoder(u)
        if self.kind == "dkuc":
            return u
        if x is None:
            raise ConfigError("dkac encode_control needs the state x")
        return self.gain(x) * u

    def decode_control(self, w: torch.Tensor, x: torch.Tensor | None = None) -> torch.Tensor:
        """(..., q') latent control -> (..., D') control (before h); x as in encode_control."""
        if self.kind == "proposed":
            assert self.control_decoder is not None
            return self.control_decoder(w)
        if self.kind == "dkuc":
            return w
        if x is None:
            raise ConfigError("dkac decode_control needs the state x")
        return w / self.gain(x)

    def latent_step(self, z: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """z' = K_x z + K_u w; z (..., q), w (..., q') -> (..., q)."""
        return self.K_x(z) + self.K_u(w)

    # ------------------------------------------------------------------ rollouts
    def rollout_latent(self, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Open-loop latent prediction: x0 (B, D), u (B, T, D') -> z_hat (B, T+1, q).

        The latent control at step k is computed at the *predicted* state (DKAC's g(x)),
        as it must be when the model predicts without measurements.
        """
        z = self.encode_state(x0)
        zs = [z]
        for k in range(u.shape[1]):
            x_k = self.decode_state(z) if self.kind == "dkac" else None
            z = self.latent_step(z, self.encode_control(u[:, k], x_k))
            zs.append(z)
        return torch.stack(zs, dim=1)

    def predict(self, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Multi-step state prediction: x0 (B, D), u (B, T, D') -> x_hat (B, T+1, D)."""
        return self.decode_state(self.rollout_latent(x0, u))

    @torch.no_grad()
    def predict_numpy(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """numpy wrapper of :meth:`predict` (float64 out; runs on the model's device)."""
        dev = self.state_mean.device
        x = torch.as_tensor(np.asarray(x0), dtype=torch.float32, device=dev)
        uu = torch.as_tensor(np.asarray(u), dtype=torch.float32, device=dev)
        return self.predict(x, uu).double().cpu().numpy()

    def latent_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(A (q, q), B (q, q')) of z' = A z + B w, float64 numpy copies."""
        A = self.K_x.weight.detach().double().cpu().numpy().copy()
        B = self.K_u.weight.detach().double().cpu().numpy().copy()
        return A, B

    # ------------------------------------------------------------------ loss
    def loss(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        latent_weight: float = 1.0,
        state_weight: float = 1.0,
        control_weight: float = 1.0,
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss on windows x (B, Np+1, D), u (B, Np, D').

        ``latent``: sum over k = 1..Np of MSE(g_x(x_k), z_hat_k) (paper eq. loss_function);
        ``state``: sum over k of MSE(x_n,k, x_hat_n,k) on the normalised state (an extra
        term, documented in training/train.py); ``control`` (proposed only): MSE(u,
        g_rho(g_mu(u))) over all window steps. Returns (total, parts as floats).
        """
        z_hat = self.rollout_latent(x[:, 0], u)[:, 1:]  # (B, Np, q)
        z_true = self.encode_state(x[:, 1:])
        latent = ((z_hat - z_true) ** 2).mean(dim=(0, 2)).sum()
        xn_true = self.normalise(x[:, 1:])
        state = ((z_hat[..., : self.state_dim] - xn_true) ** 2).mean(dim=(0, 2)).sum()
        total = latent_weight * latent + state_weight * state
        parts = {"latent": float(latent.detach()), "state": float(state.detach())}
        if self.kind == "proposed":
            u_rec = self.decode_control(self.encode_control(u))
            control = ((u_rec - u) ** 2).mean()
            total = total + control_weight * control
            parts["control"] = float(control.detach())
        parts["total"] = float(total.detach())
        return total, parts


def build_model(
    config: KoopmanConfig,
    state_mean: np.ndarray | None = None,
    state_std: np.ndarray | None = None,
    seed: int = 0,
) -> KoopmanModel:
    """Construct a :class:`KoopmanModel` (float32, CPU)."""
    return KoopmanModel(config, state_mean, state_std, seed)
