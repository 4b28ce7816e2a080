"""docs/ARCHITECTURE.md is held to the code (issue 12).

- every `hhbus_x.module` and `hhbus_x.module.name` it writes in backticks exists (import + hasattr),
  and every other code name in backticks (`Plant.step`, `load_cycle`, `evaluate(x)`) is an
  attribute of a module it names, of a class in one, or a field of a sample;
- no package imports one above it in the stated order, packages of one level do not import each
  other (an ast walk over every .py under ros2_ws/src, imports inside functions included);
- only the node modules and the ROS modules the page lists import rclpy, hhbus_msgs or the node
  shell; in hhbus_plant that is its node modules alone (plant_node.py, fmu_node.py).
"""
from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"
DOC = ROOT / "docs" / "ARCHITECTURE.md"

#: the order of docs/ARCHITECTURE.md: a package may import those on lower levels only
LEVELS = [("hhbus_common",), ("hhbus_fuzzy", "hhbus_plant"), ("hhbus_driver", "hhbus_hst_ctrl", "hhbus_can_bench"),
          ("hhbus_analysis",), ("hhbus_bringup",), ("hhbus",)]
ROS_PACKAGES = {"rclpy", "hhbus_msgs", "hhbus_node_shell", "rosgraph_msgs", "diagnostic_msgs",
                "builtin_interfaces", "std_msgs", "ament_index_python"}
#: backticked words on the page that are not code names: unit-naming examples, parameter and file names
NOT_CODE = {"speed_kmh", "pressure_bar", "displacement_cc_per_rev", "maps_dir", "fixed", "ideal", "fuzzy", "pi",
            "plant_node", "cycle_node", "driver_node", "hst_ctrl_node", "bogota_urban", "square", "sort1",
            "declare", "hhbus_msgs", "name", "time", "speed", "acceleration", "grade", "dt", "CycleReference",
            "PlantState", "DriverCommand", "HstCommand", "ValueError", "os.replace", "source_directory"}


FILE_SUFFIXES = {"yaml", "fis", "npz", "json", "md", "py", "csv"}


def _doc_names() -> list[str]:
    return re.findall(r"`([^`\n]+)`", DOC.read_text())


def _package_of(path: Path) -> str:
    return path.relative_to(SRC).parts[0]


def _sources():
    for path in sorted(SRC.glob("*/*/**/*.py")):
        if "build" in path.relative_to(SRC).parts[1:2] or path.name == "setup.py":
            continue
        if path.relative_to(SRC).parts[1] != _package_of(path):
            continue  # only the package's own module tree (not test/, not setup files)
        yield path


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC).parts[1:]
    parts = list(rel[:-1]) + ([] if rel[-1] == "__init__.py" else [rel[-1][:-3]])
    return ".".join(parts)


def _resolve(dotted: str):
    """The object a dotted hhbus name denotes: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                raise AttributeError(f"{'.'.join(parts[:cut])} has no {attr!r} (docs/ARCHITECTURE.md: `{dotted}`)")
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(f"docs/ARCHITECTURE.md names `{dotted}`: no such module")


def _code_name(text: str) -> str | None:
    """`name`, `a.b`, `f(x)`, `f(x) -> T`: the dotted name; None for what is not a code name."""
    m = re.match(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(\(.*)?$", text.split(" -> ")[0].strip())
    return m.group(1) if m else None


def test_every_named_module_and_function_exists():
    names = [n for n in (_code_name(t) for t in _doc_names()) if n and n.startswith("hhbus_")]
    assert len(names) > 40, "the page names too few modules to be the package contract"
    for name in names:
        if name in ROS_PACKAGES:
            continue
        _resolve(name)  # raises naming what is missing


def test_every_other_code_name_is_defined_in_a_named_module():
    modules = {n for n in (_code_name(t) for t in _doc_names()) if n and n.startswith("hhbus_")}
    known: set[str] = set()
    for name in modules:
        try:
            obj = _resolve(name)
        except (ImportError, AttributeError):
            continue
        objects = [obj] + ([v for v in vars(obj).values()] if inspect.ismodule(obj) else [])
        for o in objects:
            known.add(getattr(o, "__name__", ""))
            if inspect.ismodule(o):
                known |= set(vars(o))
            if inspect.isclass(o):
                known |= {f"{o.__name__}.{a}" for a in dir(o)} | set(dir(o))
                if dataclasses.is_dataclass(o):
                    known |= {f.name for f in dataclasses.fields(o)} | {f"{o.__name__}.{f.name}" for f in dataclasses.fields(o)}
    unknown = []
    for text in _doc_names():
        name = _code_name(text)
        if not name or name.startswith("hhbus_") or name in NOT_CODE or name in known:
            continue
        if name.rsplit(".", 1)[-1] in FILE_SUFFIXES:
            continue  # a file name
        if "_" not in name and "." not in name and "(" not in text and not name[0].isupper():
            continue  # a plain word
        unknown.append(text)
    assert not unknown, f"docs/ARCHITECTURE.md names code that no module it names defines: {unknown}"


def test_the_page_states_the_order_the_test_checks():
    text = DOC.read_text()
    order = " <- ".join(", ".join(level) for level in LEVELS)
    assert order in text, f"docs/ARCHITECTURE.md should state the dependency order {order!r}"


def test_every_package_has_a_place_in_the_order():
    placed = {pkg for level in LEVELS for pkg in level} | {"hhbus_node_shell", "hhbus_msgs"}
    assert {p.name for p in SRC.iterdir() if (p / "package.xml").is_file()} == placed


def test_no_package_imports_one_above_it():
    level = {pkg: i for i, pkgs in enumerate(LEVELS) for pkg in pkgs}
    offences = []
    for path in _sources():
        pkg = _package_of(path)
        if pkg not in level:
            continue
        for module in _imports(path):
            top = module.split(".")[0]
            if top in level and top != pkg and level[top] >= level[pkg]:
                offences.append(f"{path.relative_to(SRC)} imports {module}")
    assert not offences, offences


def _ros_modules_listed() -> set[str]:
    section = DOC.read_text().split("**ROS.**", 1)[1].split("\n\n", 1)[0]
    return {n for n in re.findall(r"`(hhbus_[\w.]+)`", section) if "." in n}


def test_only_the_listed_modules_import_ros():
    allowed = _ros_modules_listed()
    assert {"hhbus_plant.plant_node", "hhbus_bringup.recorder_node"} <= allowed
    offences = []
    for path in _sources():
        pkg = _package_of(path)
        if pkg in ("hhbus_node_shell", "hhbus_msgs"):
            continue
        ros = {m for m in _imports(path) if m.split(".")[0] in ROS_PACKAGES}
        if ros and _module_name(path) not in allowed:
            offences.append(f"{path.relative_to(SRC)} imports {', '.join(sorted(ros))}")
    assert not offences, offences


def test_only_plant_node_imports_rclpy_in_hhbus_plant():
    importers = [p.name for p in _sources() if _package_of(p) == "hhbus_plant"
                 and any(m.split(".")[0] in ROS_PACKAGES for m in _imports(p))]
    assert importers and all(name.endswith("_node.py") for name in importers), importers  # the plant nodes only


def test_every_node_module_is_listed_as_ros():
    nodes = {_module_name(p) for p in _sources() if p.name.endswith("_node.py") and _package_of(p) != "hhbus_node_shell"}
    assert nodes and nodes <= _ros_modules_listed()


@pytest.mark.parametrize("bad, fragment", [("hhbus_plant.params.parameter_hash", "parameter_hash"),
                                           ("hhbus_plant.hydraulic_units.solve_pressure", "solve_pressure"),
                                           ("hhbus_plant.no_such_module", "no_such_module")])
def test_a_name_that_does_not_exist_is_caught(bad, fragment):
    with pytest.raises((AttributeError, ModuleNotFoundError), match=fragment):
        _resolve(bad)
