"""The one exception type of the bag tools: its message is a complete one-line error."""


class BagError(ValueError):
    """A recording cannot be written, read or repaired; ``str(e)`` says which and why.

    A ValueError, so that a node that fails to start with one reports it in one line
    (``nodes.base.run``)."""
