"""The one registry of variants (issue 25): a `Variant` is (driver, strategy, transmission,
regeneration, coast policy), named once here; compare, results, sweep, mismatch, the batch, the
CLI and bench/graph.py take their lists from `NAMED` and turn a name into its parts with `variant`.

A variant name is one of `VARIANTS`, or ``STRATEGY`` / ``STRATEGY+regen`` for any strategy of the
strategy registry (hhbus_hst_ctrl.registry: a built-in, an ``hhbus.strategies`` plugin or
``path/to/file.py:ClassName``), on the HST with our driver. This module is the only place that
parses ``+regen``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from hhbus_common.errors import ArgumentError
from hhbus_driver.registry import drivers
from hhbus_hst_ctrl.registry import strategies
from hhbus_plant.transmissions import TRANSMISSIONS

REGEN_SUFFIX = "+regen"


@dataclass(frozen=True)
class Variant:
    """One closed loop to compare: `strategy` (hhbus_hst_ctrl.registry), `driver`
    (hhbus_driver.registry), `transmission` (one of TRANSMISSIONS), `regeneration` (the valve modes
    of the accumulator), `coast_policy` (None: the strategy's own). `name` is how tables call it."""
    name: str
    strategy: str
    driver: str = "ours"
    transmission: str = "hst"
    regeneration: bool = False
    coast_policy: str | None = None
    builtin: bool = True  # a named variant of the bench (False: a plugin's, or a strategy given by name)

    @property
    def drives_hst(self) -> bool:
        """True when the HST is the powertrain (the DP bounds and the coast policies apply)."""
        return self.transmission == "hst"

    @property
    def electric(self) -> bool:
        """True for the fully electric bus (future work 5: no transmission ratio to control)."""
        return self.transmission == "electric"

    def with_coast_policy(self, coast_policy: str | None) -> "Variant":
        """This variant with `coast_policy` (None: the strategy's own); kept None for another
        powertrain (the electric bus's machine is the drive, the power split has its own plant)."""
        return replace(self, coast_policy=coast_policy if self.drives_hst else None)


#: the bench's variants, in the order of the tables (README, docs/results.md)
NAMED = (
    Variant("fixed", "fixed"),
    Variant("ideal", "ideal"),
    Variant("fuzzy", "fuzzy"),
    Variant("pi", "pi"),
    Variant("fuzzy_thesis", "fuzzy_thesis"),                   # section 7.4 as published, our driver
    Variant("thesis", "fuzzy_thesis", driver="thesis"),        # ... with the thesis' driver (fig 7.11 alone)
    Variant("fuzzy+regen", "fuzzy", regeneration=True),
    Variant("electric", "fixed", transmission="electric"),     # future work 5
    Variant("power_split", "power_split", transmission="power_split"),  # future work 7, issue 17
    Variant("power_split+regen", "power_split", transmission="power_split", regeneration=True),
)
_BY_NAME = {v.name: v for v in NAMED}
VARIANTS = tuple(_BY_NAME)
#: the drive-mode variants of the HST with our driver (the mismatch study's default)
DRIVE_VARIANTS = tuple(v.name for v in NAMED if v.drives_hst and not v.regeneration and v.driver == "ours")
#: what a sweep's `strategy` may be by default: the HST variants with our driver, fuzzy_thesis aside
SWEEP_VARIANTS = tuple(v.name for v in NAMED if v.drives_hst and v.driver == "ours" and v.strategy != "fuzzy_thesis")


def split_regeneration(name: str) -> tuple[str, bool]:
    """(the strategy part, whether it regenerates) of a variant name ``STRATEGY[+regen]``, without
    loading the strategy: the one place ``+regen`` is taken apart."""
    return (name[:-len(REGEN_SUFFIX)], True) if name.endswith(REGEN_SUFFIX) else (name, False)


def variant(name: str) -> Variant:
    """The Variant called `name`: a named one, else ``STRATEGY[+regen]`` of the strategy registry
    (a plugin or a file spec; the registry loads it, so a bad one fails here, naming it)."""
    if name in _BY_NAME:
        return _BY_NAME[name]
    strategy, regeneration = split_regeneration(name)
    try:
        plugin = strategies.get(strategy)
    except ArgumentError as exc:
        raise ArgumentError(f"unknown variant {name!r}: {exc} (or a variant: {', '.join(VARIANTS)})") from None
    return Variant(name, plugin.name, regeneration=regeneration, builtin=plugin.builtin)


def variant_name(strategy: str, regeneration: bool = False, driver: str = "ours", transmission: str = "hst") -> str:
    """The name of the variant with these parts: a named one where it exists (``thesis``,
    ``electric``), else ``strategy`` + ``+regen`` for regeneration (summary.json's `strategy`)."""
    for v in NAMED:
        if (v.strategy, v.regeneration, v.driver, v.transmission) == (strategy, regeneration, driver, transmission):
            return v.name
    return strategy + (REGEN_SUFFIX if regeneration else "")


def check_driver(name: str) -> str:
    """`name` if it is a driver of the driver registry; PluginError naming it else."""
    drivers.get(name)
    return name


def choices_text() -> str:
    """The variant names for a help text: the named ones, and the open forms."""
    plugins = sorted(strategies.entry_points())
    return (", ".join(VARIANTS) + (f"; plugins: {', '.join(plugins)}" if plugins else "")
            + "; any strategy NAME or path/to/file.py:Class, +regen for regeneration")


__all__ = ["Variant", "NAMED", "VARIANTS", "DRIVE_VARIANTS", "SWEEP_VARIANTS", "variant", "variant_name", "split_regeneration",
           "check_driver", "choices_text", "TRANSMISSIONS", "REGEN_SUFFIX"]
