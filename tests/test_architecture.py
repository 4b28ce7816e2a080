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
        if inspect.ismodule(obj):   # a module named whole is known by its own name too (`gateway_node`),
            known.add(obj.__name__.rsplit(".", 1)[-1])   # whether or not its package imported it before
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


#: files whose deferred hhbus imports may stay without a comment (none: issue 25 section 4)
UNCOMMENTED_ALLOWED: set[str] = set()


def _comment_lines(source: str) -> tuple[set[int], set[int]]:
    """(lines holding a comment, lines holding nothing but a comment), 1-based, from the tokens."""
    import io
    import tokenize
    comments, code = set(), set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments.add(tok.start[0])
        elif tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER):
            code.update(range(tok.start[0], tok.end[0] + 1))
    return comments, comments - code


def _is_internal(node: ast.Import | ast.ImportFrom) -> bool:
    if isinstance(node, ast.ImportFrom):
        return bool(node.level) or (node.module or "").split(".")[0].startswith("hhbus")
    return any(a.name.split(".")[0].startswith("hhbus") for a in node.names)


def _import_blocks(body: list[ast.stmt]):
    """The runs of consecutive import statements in one statement list."""
    block: list[ast.stmt] = []
    for stmt in body:
        if isinstance(stmt, (ast.Import, ast.ImportFrom)):
            block.append(stmt)
            continue
        if block:
            yield block
        block = []
    if block:
        yield block


def deferred_imports(source: str) -> tuple[int, list[tuple[int, bool]]]:
    """(the internal imports at module level, [(line, commented) of each internal import in a function]).

    An import in a function counts as commented when a comment stands on its own lines, or on the line
    directly above it or above the contiguous block of imports it belongs to (import statements one
    after another, blank lines between them allowed; the comment a line of its own above this import
    or one before it in the block, or the comment of the header line that opens the block's body:
    ``try:  # deferred: ...``)."""
    tree = ast.parse(source)
    comments, alone = _comment_lines(source)
    lines = source.splitlines()
    in_function: set[int] = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            in_function |= {id(n) for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))}
    top = 0
    found: list[tuple[int, bool]] = []
    for node in ast.walk(tree):
        for field in ("body", "orelse", "finalbody", "handlers"):
            body = getattr(node, field, None)
            if not isinstance(body, list):
                continue
            for block in _import_blocks([s for s in body if isinstance(s, ast.stmt)]):
                above = block[0].lineno - 1
                header = above >= 1 and above in comments and lines[above - 1].split("#", 1)[0].rstrip().endswith(":")
                block_commented = header
                for stmt in block:
                    # a comment line directly above this import, or above one before it in the block
                    block_commented = block_commented or (stmt.lineno - 1) in alone
                    if not _is_internal(stmt):
                        continue
                    if id(stmt) not in in_function:
                        top += 1
                        continue
                    own = any(n in comments for n in range(stmt.lineno, stmt.end_lineno + 1))
                    found.append((stmt.lineno, own or block_commented))
    return top, found


def test_a_deferred_import_says_why():
    """Issue 25 section 4: imports sit at the top of each module; an hhbus import inside a function says in
    a comment (on its line, or above its block) what it defers and why: a heavy optional dependency at
    the CLI's or a node's start, or an import circle."""
    top = inner = 0
    offences = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC)
        if path.name == "setup.py" or any(p in ("build", "install", "log") for p in rel.parts[1:2]):
            continue
        n_top, found = deferred_imports(path.read_text())
        top += n_top
        inner += len(found)
        if str(rel) in UNCOMMENTED_ALLOWED:
            continue
        offences += [f"{rel}:{line}" for line, commented in found if not commented]
    share = 100 * inner / max(top + inner, 1)
    assert not offences, (f"internal imports: {top} at module top, {inner} in functions ({share:.0f} %); "
                          f"{len(offences)} in functions without a comment saying what they defer:\n"
                          + "\n".join(offences))


@pytest.mark.parametrize("source, expected", [
    ("def f():\n    from hhbus_plant import x\n", [(2, False)]),
    ("def f():\n    from hhbus_plant import x  # deferred: numba\n", [(2, True)]),
    ("def f():\n    # deferred: numba\n    from hhbus_plant import x\n    import numpy\n    from hhbus_common import y\n",
     [(3, True), (5, True)]),
    ("def f():\n    # deferred: numba\n    from hhbus_plant import x\n\n    from hhbus_common import y\n",
     [(3, True), (5, True)]),
    ("def f():\n    # deferred: numba\n    from hhbus_plant import x\n    y = 1\n    from hhbus_common import y\n",
     [(3, True), (5, False)]),
    ("def f():\n    x = 1  # one\n    from hhbus_plant import x\n", [(3, False)]),
    ("def f():\n    import sys\n    from hhbus_plant import x\n    # deferred: numba\n    from hhbus_common import y\n",
     [(3, False), (5, True)]),
    ("def f():\n    # deferred: numba\n    if x:\n        from hhbus_plant import x\n", [(4, False)]),
    ("def f():\n    s = '# not a comment'\n    from hhbus_plant import x\n", [(3, False)]),
    ("def f():\n    try:  # deferred: fmpy\n        from hhbus_plant import x\n    except ImportError:\n        pass\n",
     [(3, True)]),
    ("def f():\n    from . import x\n", [(2, False)]),
    ("import numpy\nfrom hhbus_plant import x\ndef f():\n    import numpy\n", []),
])
def test_the_deferred_import_check_reads_comments_and_blocks(source, expected):
    assert deferred_imports(source)[1] == expected
