"""The mesh layer's single error type, raised by every validation failure."""


class MeshError(ValueError):
    """A mesh failed validation; the message names the source, the problem and the offending indices."""
