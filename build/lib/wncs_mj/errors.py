"""Error types. Each subclasses the built-in that a caller would expect to catch."""


class WncsError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(WncsError, ValueError):
    """A setting, argument or declared value is out of what is accepted."""


class PlantError(WncsError, ValueError):
    """An MJCF plant file is malformed or declares something unusable."""


class CheckpointError(WncsError, ValueError):
    """A checkpoint is missing, corrupt, or belongs to another plant or model."""


class DatasetError(WncsError, ValueError):
    """A dataset file is missing, corrupt, or belongs to another plant."""


class NotStabilisableError(WncsError, ArithmeticError):
    """A (latent) linear pair admits no stabilising LQR gain."""
