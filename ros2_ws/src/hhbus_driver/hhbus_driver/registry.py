"""The driver registry: the built-in drivers (`hhbus_driver.driver.DRIVER_VARIANTS`: ``ours``, ``thesis``)
and others by the ``hhbus.drivers`` entry points or ``path/to/file.py:Name`` (hhbus_common.plugins;
docs/plugins.md).

A driver plugin is a class or factory called ``(params, dt, data=DataDirectory)`` that returns an
object with ``command(reference: CycleReferenceSample, state: PlantStateSample) ->
DriverCommandSample`` (and ``reset()``), as `hhbus_driver.driver.FuzzyDriver` has.
"""
from __future__ import annotations

from functools import partial

from hhbus_common.plugins import Registry
from hhbus_driver.driver import DRIVER_VARIANTS, make_driver

GROUP = "hhbus.drivers"

drivers = Registry("driver", GROUP)
register_driver = drivers.register
for _variant in DRIVER_VARIANTS:  # the built-ins: make_driver's variants
    register_driver(_variant)(partial(make_driver, variant=_variant))


def driver_names() -> tuple[str, ...]:
    """Every driver name: the built-ins, then the installed plugins."""
    return drivers.names()


def make_named_driver(name: str, params, dt: float, data=None):
    """The driver called `name` (a built-in, an entry point or a file spec); PluginError naming it."""
    return drivers.get(name).obj(params, dt, data=data)


__all__ = ["GROUP", "drivers", "register_driver", "driver_names", "make_named_driver"]
