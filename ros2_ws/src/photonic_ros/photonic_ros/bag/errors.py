"""The one exception of ``photonic_ros.bag``."""


class BagError(ValueError):
    """A bag cannot be written, read or recovered; the message names the path."""
