"""The strategy registry: built-in strategies by decorator, others by the ``hhbus.strategies`` entry
points or ``path/to/file.py:ClassName`` (hhbus_common.plugins; docs/plugins.md).

    from hhbus_hst_ctrl.registry import register_strategy

    @register_strategy("fixed")
    class FixedStrategy(Strategy): ...

A third-party distribution declares in its pyproject.toml::

    [project.entry-points."hhbus.strategies"]
    my_controller = "my_controller:MyController"

and ``--strategy my_controller`` finds it. What a strategy must do is docs/strategy_contract.md,
checked by `hhbus_hst_ctrl.contract`.
"""
from __future__ import annotations

from hhbus_common.plugins import Plugin, Registry, is_file_spec

GROUP = "hhbus.strategies"
#: the package's modules whose decorators register the built-in strategies (imported at the first look-up)
BUILTIN_MODULES = ("hhbus_hst_ctrl.strategies", "hhbus_hst_ctrl.fuzzy_thesis", "hhbus_hst_ctrl.power_split_strategy")

strategies = Registry("strategy", GROUP, BUILTIN_MODULES)
register_strategy = strategies.register


def strategy_names() -> tuple[str, ...]:
    """Every strategy name: the built-ins, then the installed plugins."""
    return strategies.names()


def builtin_strategy_names() -> tuple[str, ...]:
    return strategies.builtin_names()


def find_strategy(name: str) -> Plugin:
    """The strategy plugin `name` (a built-in, an entry point or a file spec); PluginError naming it."""
    return strategies.get(name)


__all__ = ["GROUP", "strategies", "register_strategy", "strategy_names", "builtin_strategy_names",
           "find_strategy", "is_file_spec"]
