"""The deep-Koopman model kinds and latent-LQR decode modes and feed-forwards, torch-free: the one list of each.

:data:`wncs_mj.control.registry.LEARNED_METHODS` (the learned controller methods) is
:data:`MODEL_KINDS` and :data:`wncs_mj.control.base.DECODE_CHOICES` is :data:`DECODE_MODES`,
so the registry, the config and ``wncs --help`` read them without importing torch
(:mod:`wncs_mj.koopman.models` builds the classes, :mod:`wncs_mj.koopman.lqr` the decoders).
"""

from __future__ import annotations

MODEL_KINDS: tuple[str, ...] = ("proposed", "dkac", "dkuc")
"""Every deep-Koopman model kind, in table order (the learned methods' order)."""

DECODE_MODES: tuple[str, ...] = ("network", "projection")
"""How the latent LQR's w* becomes a control u (:class:`wncs_mj.koopman.lqr.LQRConfig` ``decode``;
:mod:`wncs_mj.koopman.lqr`, "Decoding")."""

FEEDFORWARDS: tuple[str, ...] = ("equilibrium", "plain")
"""The latent LQR's feed-forward (:mod:`wncs_mj.koopman.lqr`, "Feed-forward"; EvaluationConfig
``feedforward``): ``equilibrium`` w = w_eq - K (z - z0), ``plain`` the paper's w = -K (z - z0)."""

ERROR_MODEL_SETTINGS: tuple[str, ...] = ("clip", "decode", "feedforward")
"""The loop settings that shape the planned actions an error model is fitted on (the fit
samples E under the controller's own plans), recorded in ``error_model.json``
(:func:`wncs_mj.control.koopman_lqr.error_model_settings`)."""
