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
import torch.nn.functional as F
from torch import nn

from wncs_mj.errors import ConfigError
from wncs_mj.koopman.kinds import MODEL_KINDS
from wncs_mj.validation import check_choice, check_finite, check_int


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
        check_choice("kind", self.kind, MODEL_KINDS)
        check_int("state_dim", self.state_dim, 1)
        check_int("control_dim", self.control_dim, 1)
        check_int("latent_dim", self.latent_dim, 0)
        hidden = tuple(self.hidden)
        if not hidden or any(isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1 for h in hidden):
            raise ConfigError(f"hidden={self.hidden!r}: accepted a non-empty tuple of integers >= 1")
        object.__setattr__(self, "hidden", tuple(int(h) for h in hidden))
        check_int("control_latent_dim", self.control_latent_dim, 1, optional=True)
        check_finite("gain_floor", self.gain_floor, low=0.0, low_open=True)
        check_finite("latent_decay_init", self.latent_decay_init, low=0.0, high=1.0)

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


MlpOps = tuple[tuple[torch.Tensor, torch.Tensor | None] | None, ...]
"""An nn.Sequential of Linear/ReLU as data: (weight, bias) per Linear, None per ReLU."""


def mlp_ops(net: nn.Module | None) -> MlpOps | None:
    """``net``'s layers as :data:`MlpOps` (the Parameters themselves, not copies), or None
    when ``net`` is not an nn.Sequential of Linear layers each optionally followed by a ReLU."""
    if net is None or not isinstance(net, nn.Sequential):
        return None
    ops: list[tuple[torch.Tensor, torch.Tensor | None] | None] = []
    for layer in net:
        if type(layer) is nn.Linear:
            ops.append((layer.weight, layer.bias))
        elif type(layer) is nn.ReLU and ops and ops[-1] is not None:
            ops.append(None)
        else:
            return None
    return tuple(ops)


MIN_BATCH_ROWS: int = 4
"""The latent LQR's per-step maps (:func:`run_mlp_ops`, :func:`run_mlp_ops_with_jacobian`,
:func:`batch_linear`) evaluate at least this many rows, padding a smaller batch with
copies of its first row and dropping their outputs. Measured on this machine (torch's
float32 ``F.linear`` and matmul on MKL, every shape the shipped models use): each row's
result has the same bits in any batch of 4 rows or more and other bits in batches of
1 to 3, so with the padding a simulation's bits do not depend on the batch it runs in
(the deliveries of a step, the rows with news, the stacked evaluations of
:func:`wncs_mj.loop.closed_loop.run_stacked`, the blocks of a split run)."""


def padded_rows(x: torch.Tensor) -> torch.Tensor:
    """``x`` (N, ...) with copies of its first row appended up to :data:`MIN_BATCH_ROWS`
    rows (``x`` itself where it has as many or none)."""
    n = x.shape[0]
    if n == 0 or n >= MIN_BATCH_ROWS:
        return x
    return torch.cat([x, x[:1].expand(MIN_BATCH_ROWS - n, *x.shape[1:])], dim=0)


def row_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """``F.linear(x, weight, bias)`` whose rows do not round by batch size: a layer of one
    output runs as two (a zero row appended, its output dropped), since MKL computes a
    one-output layer as a matrix-vector product whose rounding of a row changes with the
    number of rows (measured: 128 -> 1 at 5, 6, 7, 9, ... rows against 1000), while every
    wider layer gives each row the same bits in any batch of :data:`MIN_BATCH_ROWS` or more."""
    if weight.shape[0] != 1:
        return F.linear(x, weight, bias)
    w2 = torch.cat([weight, torch.zeros_like(weight)])
    b2 = None if bias is None else torch.cat([bias, torch.zeros_like(bias)])
    return F.linear(x, w2, b2)[..., :1]


def batch_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`row_linear` on at least :data:`MIN_BATCH_ROWS` rows (:func:`padded_rows`):
    the per-row bits of any batch."""
    n = x.shape[0]
    return row_linear(padded_rows(x), weight, bias)[:n]


def run_mlp_ops(ops: MlpOps, x: torch.Tensor) -> torch.Tensor:
    """``net(x)`` from ``mlp_ops(net)`` without the nn.Module call machinery.

    Each Linear is ``F.linear(x, W, b)`` (what ``nn.Linear.forward`` calls; a one-output
    layer as two, :func:`row_linear`, so no row rounds by batch size) and each ReLU runs in place on the preceding Linear's fresh output
    (elementwise max(0, x): the same values). Saves ~25 us of a ~100 us latent-LQR step at
    N = 100 here. Under autograd the in-place ReLU is safe too: the Linear before it does
    not read its own output in backward, and ReLU's backward reads the result.
    """
    n = x.shape[0]
    x = padded_rows(x) if x.dim() == 2 else x
    for op in ops:
        x = x.relu_() if op is None else row_linear(x, op[0], op[1])
    return x[:n]


def run_mlp_ops_with_jacobian(ops: MlpOps, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(net(x), d net(x) / dx)`` from ``mlp_ops(net)`` in one forward-mode pass.

    x (N, n) -> value (N, m) and Jacobian (N, m, n). The value runs the same ``F.linear``
    kernels as :func:`run_mlp_ops` (the same bits); the tangents (N, n, width), one per
    input coordinate, go through each Linear's weight and each ReLU's mask (result > 0:
    autograd's subgradient at 0). For a 2 -> 128 -> 128 -> 128 -> 2 g_mu this is one
    pass over 3N rows instead of a forward and m backward passes.
    """
    n_rows = x.shape[0]
    x = padded_rows(x)
    y = x
    tangent: torch.Tensor | None = None  # (N, n, width): row j = d y / d x_j
    for op in ops:
        if op is None:
            y = torch.relu(y)
            tangent = tangent * (y > 0).unsqueeze(-2)  # type: ignore[operator]
        else:
            W, b = op
            y = row_linear(y, W, b)
            tangent = (W.T.expand(x.shape[0], *W.T.shape) if tangent is None
                       else row_linear(tangent, W))
    assert tangent is not None, "an MlpOps has at least one Linear"
    return y[:n_rows], tangent.transpose(-1, -2)[:n_rows]


def jacobian_by_autograd(fn: Any, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(fn(u) (N, m) detached, d fn(u) / du (N, m, n))`` by reverse-mode autograd.

    ``fn`` maps (N, n) -> (N, m) row by row (row i of the output depends only on row i
    of the input), so row i of the gradient of sum_rows fn(u)[:, k] is row i's k-th
    Jacobian row: one forward pass and m backward passes; the value is that forward pass.
    """
    with torch.enable_grad():
        uu = u.detach().requires_grad_(True)
        y = fn(uu)
        m = y.shape[-1]
        rows = [torch.autograd.grad(y[:, k].sum(), uu, retain_graph=k < m - 1)[0] for k in range(m)]
    return y.detach(), torch.stack(rows, dim=1)


class KoopmanModel(nn.Module):
    """One deep Koopman model (kind in ``MODEL_KINDS``); see the module docstring.

    ``KoopmanModel(config, ...)`` builds the subclass of ``config.kind``
    (:class:`ProposedModel`, :class:`DKUCModel`, :class:`DKACModel`). The kinds differ
    only in their control maps, each written once per kind: ``_encode(u, x, fast)`` and
    ``_decode(w, x, fast)`` (``fast`` evaluates the MLPs with :func:`run_mlp_ops`, the
    same bits), ``control_state(z)`` (the raw state the maps need: None except DKAC) and,
    for training, ``_control_loss(u)``. The public maps (``encode_control``, ...) and the
    latent LQR's closed-loop step (``control_step``, ``belief_step``) are built on them.

    Args:
        config: architecture.
        state_mean: (D,) mean of the training states (SI units), stored in the model.
        state_std: (D,) std of the training states; entries below 1e-8 are set to 1.
        seed: seeds the explicit torch.Generator used for initialisation (same seed,
            same initial weights).
    """

    def __new__(cls, config: KoopmanConfig | None = None, *args: Any, **kwargs: Any) -> "KoopmanModel":
        # config None: copy/pickle re-creating an instance of a concrete subclass.
        if config is None:
            return super().__new__(cls)
        if cls is KoopmanModel:
            cls = MODEL_CLASSES[config.kind]
        elif config.kind != cls.model_kind:
            raise ConfigError(f"{cls.__name__} builds {cls.model_kind!r} models, config has kind {config.kind!r}")
        return super().__new__(cls)

    model_kind: str = ""
    """The ``config.kind`` this class implements (set by each subclass)."""

    def __init__(
        self,
        config: KoopmanConfig,
        state_mean: np.ndarray | None = None,
        state_std: np.ndarray | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.config = config
        D, q, qp = config.state_dim, config.q, config.q_control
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
        self._init_control(gen)  # after the shared parts: the generator's draws keep their order
        self._fast: dict[str, MlpOps | None] = {}
        self.capture_fast_path()

    def _init_control(self, generator: torch.Generator) -> None:
        """Build the kind's control networks (none for DKUC)."""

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

    # ------------------------------------------------------------------ the kind's control maps
    def capture_fast_path(self) -> None:
        """Capture the state encoder and the control MLPs as :data:`MlpOps` for the ``fast``
        maps (:meth:`encode_belief` and the latent LQR's loop).

        The ops hold the Parameters themselves, so in-place updates (training,
        ``load_state_dict``) reach them; call this again after replacing a network.
        """
        self._fast = {name: mlp_ops(getattr(self, name))
                      for name in ("state_encoder", "control_encoder", "control_decoder", "gain_net")}

    def _net(self, name: str, x: torch.Tensor, fast: bool) -> torch.Tensor:
        """The network ``name`` at x: module call, or its captured ops when ``fast``."""
        ops = self._fast.get(name) if fast else None
        return getattr(self, name)(x) if ops is None else run_mlp_ops(ops, x)

    def control_state(self, z: torch.Tensor) -> torch.Tensor | None:
        """The raw state (..., D) the control maps need at latent z (..., q); None if none."""
        return None

    def _encode(self, u: torch.Tensor, x: torch.Tensor | None, fast: bool) -> torch.Tensor:
        """(..., D') control -> (..., q') latent control at raw state x."""
        raise NotImplementedError

    def _decode(self, w: torch.Tensor, x: torch.Tensor | None, fast: bool) -> torch.Tensor:
        """(..., q') latent control -> (..., D') control at raw state x."""
        raise NotImplementedError

    def _control_loss(self, u: torch.Tensor) -> torch.Tensor | None:
        """The kind's extra training term on controls u (B, Np, D'), or None."""
        return None

    # ------------------------------------------------------------------ maps
    def encode_state(self, x: torch.Tensor) -> torch.Tensor:
        """g_x: (..., D) raw state -> (..., q) latent state [x_n, g_phi(x_n)]."""
        return self._encode_state(x, False)

    def encode_belief(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`encode_state` on the captured ops (the same bits): what the
        latent LQR's belief encodes a delivered state with."""
        return self._encode_state(x, True)

    def _encode_state(self, x: torch.Tensor, fast: bool) -> torch.Tensor:
        x_n = self.normalise(x)
        if self.state_encoder is None:
            return x_n
        return torch.cat([x_n, self._net("state_encoder", x_n, fast)], dim=-1)

    def decode_state(self, z: torch.Tensor) -> torch.Tensor:
        """(..., q) latent -> (..., D) raw state (the x part of z, de-normalised)."""
        return self.denormalise(z[..., : self.state_dim])

    def gain(self, x: torch.Tensor) -> torch.Tensor:
        """DKAC's input gain g(x): (..., D) raw state -> (..., D'), |g| >= gain_floor."""
        raise ConfigError(f"gain(x) exists only for dkac models, not {self.kind!r}")

    def encode_control(self, u: torch.Tensor, x: torch.Tensor | None = None) -> torch.Tensor:
        """(..., D') control (before h) -> (..., q') latent control.

        ``x`` (..., D) is the raw state at which u is applied; only DKAC uses it.
        """
        return self._encode(u, x, False)

    def decode_control(self, w: torch.Tensor, x: torch.Tensor | None = None) -> torch.Tensor:
        """(..., q') latent control -> (..., D') control (before h); x as in encode_control."""
        return self._decode(w, x, False)

    def latent_step(self, z: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """z' = K_x z + K_u w; z (..., q), w (..., q') -> (..., q)."""
        return self.K_x(z) + self.K_u(w)

    # ------------------------------------------------------------------ the latent LQR's loop
    # The fast maps, for the latent LQR under torch.no_grad() (it decorates its callers
    # once per step rather than each of these).
    def _latent_step_fast(self, z: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """:meth:`latent_step` as ``F.linear`` on the weights (the same kernel, the same bits
        in batches of :data:`MIN_BATCH_ROWS` or more: :func:`batch_linear`)."""
        return batch_linear(z, self.K_x.weight) + batch_linear(w, self.K_u.weight)

    def encode_control_fast(self, u: torch.Tensor, x: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`encode_control` on the captured ops (the same bits; autograd flows through
        them: each in-place ReLU acts on a Linear's fresh output, which that Linear's
        backward does not read). The projection decode's Gauss-Newton calls it."""
        return self._encode(u, x, True)

    def encode_control_jacobian(self, u: torch.Tensor,
                                x: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(:meth:`encode_control_fast` (N, q'), its Jacobian in u (N, q', D')) at controls
        u (N, D') and raw states x (N, D) (DKAC only): the projection decode's Gauss-Newton
        model. By autograd here; the kinds with a closed form override it."""
        return jacobian_by_autograd(lambda v: self._encode(v, x, True), u)

    def decode_control_at(self, w: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """decode_control(w, x(z)): w (N, q'), z (N, q) -> u (N, D'), before any clipping."""
        return self._decode(w, self.control_state(z), True)

    def belief_step(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """z' = latent_step(z, encode_control(u, x(z))): z (N, q), u (N, D') -> (N, q)."""
        return self._latent_step_fast(z, self._encode(u, self.control_state(z), True))

    def control_step(self, z: torch.Tensor, w: torch.Tensor, low: torch.Tensor,
                     high: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Decode, clip, re-encode: (u (N, D'), z' (N, q)) from z (N, q), w (N, q').

        u = clip(decode_control(w, x(z)), low, high) and z' = belief_step(z, u): the
        clipped action is re-encoded, so the latent loop is not linear in general (and
        for the proposed model g_mu(g_rho(w)) != w).
        """
        u = torch.clamp(self.decode_control_at(w, z), low, high)
        return u, self.belief_step(z, u)

    # ------------------------------------------------------------------ rollouts
    def rollout_latent(self, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Open-loop latent prediction: x0 (B, D), u (B, T, D') -> z_hat (B, T+1, q).

        The latent control at step k is computed at the *predicted* state (DKAC's g(x)),
        as it must be when the model predicts without measurements.
        """
        z = self.encode_state(x0)
        zs = [z]
        for k in range(u.shape[1]):
            z = self.latent_step(z, self.encode_control(u[:, k], self.control_state(z)))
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
        control = self._control_loss(u)
        if control is not None:
            total = total + control_weight * control
            parts["control"] = float(control.detach())
        parts["total"] = float(total.detach())
        return total, parts


class ProposedModel(KoopmanModel):
    """The paper's model: w = g_mu(u), u = g_rho(w) (two MLPs), trained to invert each other."""

    model_kind = "proposed"

    def _init_control(self, generator: torch.Generator) -> None:
        c = self.config
        self.control_encoder = mlp(c.control_dim, c.hidden, c.q_control, generator)
        self.control_decoder = mlp(c.q_control, c.hidden, c.control_dim, generator)

    def _encode(self, u: torch.Tensor, x: torch.Tensor | None, fast: bool) -> torch.Tensor:
        return self._net("control_encoder", u, fast)

    def encode_control_jacobian(self, u: torch.Tensor,
                                x: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """g_mu and its Jacobian in one forward-mode pass (:func:`run_mlp_ops_with_jacobian`)."""
        ops = self._fast.get("control_encoder")
        if ops is None:
            return super().encode_control_jacobian(u, x)
        with torch.no_grad():
            return run_mlp_ops_with_jacobian(ops, u)

    def _decode(self, w: torch.Tensor, x: torch.Tensor | None, fast: bool) -> torch.Tensor:
        return self._net("control_decoder", w, fast)

    def _control_loss(self, u: torch.Tensor) -> torch.Tensor:
        """MSE(u, g_rho(g_mu(u))) over all window steps."""
        return ((self.decode_control(self.encode_control(u)) - u) ** 2).mean()


class DKUCModel(KoopmanModel):
    """DKUC: the latent control is the raw control (w = u)."""

    model_kind = "dkuc"

    def _encode(self, u: torch.Tensor, x: torch.Tensor | None, fast: bool) -> torch.Tensor:
        return u

    def _decode(self, w: torch.Tensor, x: torch.Tensor | None, fast: bool) -> torch.Tensor:
        return w

    def encode_control_jacobian(self, u: torch.Tensor,
                                x: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(u, I): w = u."""
        n = u.shape[-1]
        return u, torch.eye(n, dtype=u.dtype).expand(u.shape[0], n, n)


class DKACModel(KoopmanModel):
    """DKAC: w = g(x) * u with an MLP gain g(x), |g| floored at ``gain_floor``; u = w / g(x)."""

    model_kind = "dkac"

    def _init_control(self, generator: torch.Generator) -> None:
        c = self.config
        self.gain_net = mlp(c.state_dim, c.hidden, c.control_dim, generator)
        with torch.no_grad():  # start at g(x) ~ 1 so u and v agree initially
            last = self.gain_net[-1]
            last.weight.mul_(0.1)
            last.bias.fill_(1.0)

    def control_state(self, z: torch.Tensor) -> torch.Tensor:
        return self.decode_state(z)

    def _gain(self, x: torch.Tensor, fast: bool) -> torch.Tensor:
        g = self._net("gain_net", self.normalise(x), fast)
        sign = torch.where(g >= 0, torch.ones_like(g), -torch.ones_like(g))
        return sign * torch.clamp(g.abs(), min=self.config.gain_floor)

    def gain(self, x: torch.Tensor) -> torch.Tensor:
        return self._gain(x, False)

    def encode_control_jacobian(self, u: torch.Tensor,
                                x: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(g(x) * u, diag(g(x))): one gain pass."""
        if x is None:
            raise ConfigError("dkac encode_control needs the state x")
        with torch.no_grad():
            g = self._gain(x, True)
        return g * u, torch.diag_embed(g)

    def _encode(self, u: torch.Tensor, x: torch.Tensor | None, fast: bool) -> torch.Tensor:
        if x is None:
            raise ConfigError("dkac encode_control needs the state x")
        return self._gain(x, fast) * u

    def _decode(self, w: torch.Tensor, x: torch.Tensor | None, fast: bool) -> torch.Tensor:
        if x is None:
            raise ConfigError("dkac decode_control needs the state x")
        return w / self._gain(x, fast)

    def control_step(self, z: torch.Tensor, w: torch.Tensor, low: torch.Tensor,
                     high: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """As the base's, with x(z) and g(x) computed once for the decode and the re-encode."""
        g = self._gain(self.decode_state(z), True)
        u = torch.clamp(w / g, low, high)
        return u, self._latent_step_fast(z, g * u)


MODEL_CLASSES: dict[str, type[KoopmanModel]] = {
    cls.model_kind: cls for cls in (ProposedModel, DKUCModel, DKACModel)
}
"""The model class of each kind in ``MODEL_KINDS``."""


def build_model(
    config: KoopmanConfig,
    state_mean: np.ndarray | None = None,
    state_std: np.ndarray | None = None,
    seed: int = 0,
) -> KoopmanModel:
    """Construct a :class:`KoopmanModel` (float32, CPU)."""
    return KoopmanModel(config, state_mean, state_std, seed)
