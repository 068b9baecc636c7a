"""The one exception type of the bag core."""


class BagError(Exception):
    """A bag cannot be written, read or repaired; the message says why and, where it helps, what
    to do (for example ``pfh-bag repair`` for a bag left by a killed recorder)."""
