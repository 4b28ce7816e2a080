"""Plugins by name: one registry per kind of part (strategies, drivers), open to other packages.

Modelled on python-can's ``can.interface`` (a table of built-in names plus the ``can.interface``
entry-point group, each loaded only when asked for) and on ros2_control's pluginlib (a plugin is
found by name, loaded, then configured and reset by the host). A registry knows three sources:

1. **decorators** in the package itself: ``@registry.register("fixed")`` on a class or factory;
   the modules holding them are listed once in ``builtin_modules`` and imported at the first
   look-up (importlib by name, so the registry imports none of them at its own import);
2. the **entry-point group** (``hhbus.strategies``, ``hhbus.drivers``): another pip-installed
   distribution declares ``name = "module:Class"`` in its pyproject and is found by that name,
   through ``importlib.metadata.entry_points``; an entry point never overrides a built-in name;
3. a **file spec** ``path/to/file.py:ClassName`` for a quick try: the file is imported as a module
   of its own (``importlib.util.spec_from_file_location``); its canonical name is the absolute path.

An unknown name, a file that does not exist or does not define the class, or a plugin whose
import raises is a `PluginError` (an HhbusError: one line, exit 2) naming the plugin.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from hhbus_common.errors import ArgumentError


class PluginError(ArgumentError):
    """A plugin cannot be found or loaded, or broke its contract; the message names the plugin."""


@dataclass(frozen=True)
class Plugin:
    """One registered part: `name` (as the user writes it), the loaded object and where it came from."""
    name: str
    obj: object
    origin: str    # "builtin", "entry point <dist> (<module:attr>)" or "file <path>"
    builtin: bool


def is_file_spec(name: str) -> bool:
    """True for ``path/to/file.py:ClassName`` (the quick-try form)."""
    path, sep, attr = str(name).rpartition(":")
    return bool(sep) and path.endswith(".py") and attr.isidentifier()


class Registry:
    """Name -> plugin for one kind of part (`kind`: "strategy", "driver")."""

    def __init__(self, kind: str, group: str, builtin_modules: tuple[str, ...] = ()):
        self.kind, self.group, self.builtin_modules = kind, group, tuple(builtin_modules)
        self._builtin: dict[str, object] = {}
        self._loaded_builtins = False
        self._cache: dict[str, Plugin] = {}

    # ---------------------------------------------------------------- registration
    def register(self, name: str) -> Callable:
        """Decorator: ``@registry.register("fixed")`` on a class or factory of the package."""
        def add(obj):
            if name in self._builtin and self._builtin[name] is not obj:
                raise PluginError(f"{self.kind} {name!r} registered twice ({self._builtin[name]!r}, {obj!r})")
            self._builtin[name] = obj
            return obj
        return add

    def _load_builtins(self) -> None:
        if not self._loaded_builtins:
            self._loaded_builtins = True
            for module in self.builtin_modules:
                importlib.import_module(module)  # their decorators fill self._builtin

    def builtin_names(self) -> tuple[str, ...]:
        """The names registered by decorator, in registration order."""
        self._load_builtins()
        return tuple(self._builtin)

    def entry_points(self) -> dict[str, importlib.metadata.EntryPoint]:
        """The installed distributions' entry points of the group (a built-in name is not overridden)."""
        return {ep.name: ep for ep in importlib.metadata.entry_points(group=self.group)
                if ep.name not in self.builtin_names()}

    def names(self) -> tuple[str, ...]:
        """Every name a user can give: the built-ins, then the entry points (sorted)."""
        return self.builtin_names() + tuple(sorted(self.entry_points()))

    def choices_text(self) -> str:
        """The names for a help text or an error: ``fixed, ideal, ... (plugins: a, b)`` and the file form."""
        plugins = sorted(self.entry_points())
        text = ", ".join(self.builtin_names())
        if plugins:
            text += f"; plugins ({self.group}): " + ", ".join(plugins)
        return text + "; or path/to/file.py:ClassName"

    # ---------------------------------------------------------------- look-up
    def canonical(self, name: str) -> str:
        """The name as it is passed on (to a node, a worker, summary.json): a file spec's path made
        absolute, every other name unchanged."""
        if is_file_spec(name):
            path, _, attr = str(name).rpartition(":")
            return f"{Path(path).expanduser().resolve()}:{attr}"
        return str(name)

    def get(self, name: str) -> Plugin:
        """The plugin called `name`; PluginError naming it (and the choices) when there is none."""
        key = self.canonical(name)
        if key in self._cache:
            return self._cache[key]
        self._load_builtins()
        if key in self._builtin:
            plugin = Plugin(key, self._builtin[key], "builtin", True)
        elif is_file_spec(key):
            plugin = self._from_file(key)
        else:
            ep = self.entry_points().get(key)
            if ep is None:
                raise PluginError(f"unknown {self.kind} {name!r} (choose one of {self.choices_text()})")
            dist = getattr(getattr(ep, "dist", None), "name", "?")
            origin = f"entry point {dist} ({ep.value})"
            try:
                obj = ep.load()
            except Exception as exc:  # noqa: BLE001 - any failure of foreign code is the plugin's
                raise PluginError(f"{self.kind} plugin {key!r} ({origin}) failed to load: "
                                  f"{type(exc).__name__}: {exc}") from exc
            plugin = Plugin(key, obj, origin, False)
        self._cache[key] = plugin
        return plugin

    def _from_file(self, key: str) -> Plugin:
        path_text, _, attr = key.rpartition(":")
        path = Path(path_text)
        if not path.is_file():
            raise PluginError(f"{self.kind} plugin {key!r}: no such file {path}")
        module_name = f"hhbus_plugin_{path.stem}_{hashlib.sha1(str(path).encode()).hexdigest()[:8]}"
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module  # dataclasses and pickling look the module up by name
        try:
            spec.loader.exec_module(module)
        except Exception as exc:  # noqa: BLE001
            del sys.modules[module_name]
            raise PluginError(f"{self.kind} plugin {key!r}: importing {path} failed: "
                              f"{type(exc).__name__}: {exc}") from exc
        if not hasattr(module, attr):
            raise PluginError(f"{self.kind} plugin {key!r}: {path} defines no {attr!r}")
        return Plugin(key, getattr(module, attr), f"file {path}", False)
