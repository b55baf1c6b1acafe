"""wncs-mj: a MuJoCo testbed for wireless networked control of nonlinear plants.

Layers (data flows one way): ``plants`` (MJCF + declared transmission) -> ``tasks``
(dm-control) -> batched rollouts -> ``koopman`` models -> ``control`` (latent LQR,
oracle) -> ``wireless`` (channel, scheduler, battery, actuator) -> ``loop`` (batched
closed-loop evaluation) -> ``recording`` (rerun).
"""

from pathlib import Path

__version__ = "0.1.0"

OUTPUT_SCHEMA_VERSION: int = 2
"""``schema_version`` of every JSON, manifest, result file and per-simulation table the
commands write (docs/schema: the columns and keys it names); raised when one changes
(2: ``--loops --json`` keys its loops by index, a JSON object instead of a list)."""

REPO_ROOT: Path = Path(__file__).resolve().parent.parent
"""Root of the source checkout (the package is installed editable)."""

MODELS_DIR: Path = REPO_ROOT / "models"
"""Folder of the registered plants' MJCF files."""

CHECKPOINTS_DIR: Path = REPO_ROOT / "checkpoints"
"""Folder of the shipped checkpoints: ``checkpoints/<plant>/<model>/``."""
