"""The error of the bag readers and writers (hhbus_bringup.bag, hhbus_bringup.bag_check), in a module
of its own so that the two import it without importing each other (issue 25 §4: no import circle)."""
from __future__ import annotations

from hhbus_common.errors import HhbusError


class BagError(HhbusError):
    """A bag directory is missing, unreadable or not an hhbus run."""
