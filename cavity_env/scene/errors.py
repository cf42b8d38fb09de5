"""The scene layer's error type."""

from cavity_env.scene.strict import StrictError


class SceneError(StrictError):
    """A scene file or override is invalid; the message names file, table, key and the allowed values."""
