"""Map provenance: a hash of exactly the code that computes the map's numbers.

`CODE_MODULES` lists the modules that compute them: the search and the appendix tables (this
package), the coupled HST evaluation (`hst`, steps 5-13 of section 5.3), the unit models
(`hydraulic_units` and `components.wilson`, eq. 5.4-5.7), the e-motor and the vehicle (eq. 5.9-5.11). The parameters are
hashed apart (`BusParameters.source_hash`, over the parameter files). Each module is hashed as its
syntax tree, not its bytes: comments, docstrings, type annotations, formatting and the order of the
top-level functions and classes do not count; the statements that compute do. The file format,
lookup, provenance and build orchestration modules are not listed, so editing them never makes a
map stale.
"""
from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import subprocess
from pathlib import Path

#: the modules whose code computes the map's numbers (a change to one makes a map stale)
CODE_MODULES = (
    "hhbus_plant.maps.search",
    "hhbus_plant.maps.tables",
    "hhbus_plant.hst",
    "hhbus_plant.hydraulic_units",
    "hhbus_plant.components.wilson",
    "hhbus_plant.emotor",
    "hhbus_plant.vehicle",
    "hhbus_plant.hst_point",             # evaluate_point: hst.evaluate_hst's one evaluation
    "hhbus_plant.plant_kernels",         # the constants' frame
)
#: version of the normalisation below; part of every hash, so changing it makes maps stale once
HASH_SCHEME = "ast-v1"

_DEFINITIONS = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)


def module_path(module: str) -> Path:
    """The source file of an importable module (without importing it)."""
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        raise ImportError(f"no Python source for module {module!r}")
    return Path(spec.origin)


def _module_source(module: str) -> str:
    return module_path(module).read_text(encoding="utf-8")


#: fields that never compute: type annotations (and type comments); an annotated assignment's
#: annotation is replaced by a placeholder instead, so `x: T` still reads as a statement
_SKIPPED_FIELDS = {"returns", "annotation", "type_comment"}
_PLACEHOLDER = ast.Constant(None)


def _body(statements: list) -> list:
    """A body without its docstring (an emptied body reads as `pass`)."""
    if statements and isinstance(statements[0], ast.Expr) and isinstance(statements[0].value, ast.Constant) \
            and isinstance(statements[0].value.value, str):
        return statements[1:] or [ast.Pass()]
    return statements


def _canonical(node) -> str:
    """A text of the tree without docstrings, type annotations, and empty or None fields (so it reads
    the same across Python versions that add optional fields, 3.12's `type_params` for one); an
    annotated name keeps its place (a dataclass field still counts, its type does not)."""
    if isinstance(node, ast.AST):
        parts = [type(node).__name__]
        documented = isinstance(node, (ast.Module, *_DEFINITIONS))
        for name in node._fields:
            if name == "annotation" and isinstance(node, ast.AnnAssign):
                value = _PLACEHOLDER
            elif name in _SKIPPED_FIELDS:
                continue
            else:
                value = getattr(node, name, None)
            if name == "body" and documented:
                value = _body(value)
            if value is None or (isinstance(value, list) and not value):
                continue
            parts.append(f"{name}={_canonical(value)}")
        return "(" + " ".join(parts) + ")"
    if isinstance(node, list):
        return "[" + ",".join(_canonical(v) for v in node) + "]"
    return repr(node)


@functools.lru_cache(maxsize=32)
def source_hash(source: str, filename: str = "<source>") -> str:
    """sha256 of the normalised syntax tree of Python source (see the module docstring).
    Top-level functions and classes are taken sorted by name (they bind at import, so their order
    does not change what runs); every other top-level statement keeps its place."""
    tree = ast.parse(source, filename=filename)
    statements, definitions = [], []
    for stmt in _body(tree.body):
        if isinstance(stmt, _DEFINITIONS):
            definitions.append((stmt.name, _canonical(stmt)))
        else:
            statements.append(_canonical(stmt))
    body = statements + [text for _name, text in sorted(definitions)]
    digest = hashlib.sha256(HASH_SCHEME.encode())
    for text in body:
        digest.update(b"\0" + text.encode())
    return digest.hexdigest()


def code_hashes() -> dict[str, str]:
    """{module: hash} over CODE_MODULES ("missing" for a module without source)."""
    out = {}
    for module in CODE_MODULES:
        try:
            out[module] = source_hash(_module_source(module), module)
        except (ImportError, OSError):
            out[module] = "missing"
    return out


def combined_hash(hashes: dict[str, str]) -> str:
    return hashlib.sha256("".join(f"{k}:{v}\n" for k, v in sorted(hashes.items())).encode()).hexdigest()


def code_provenance() -> dict:
    """The "code" block of a map's metadata: the hash scheme, per-module hashes, their combination,
    and (for people, not checked) the git commit the build ran from."""
    hashes = code_hashes()
    describe = commit = None
    root = Path(__file__).resolve().parent
    try:
        r = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"], capture_output=True,
                           text=True, timeout=5, check=False)
        describe = r.stdout.strip() or None
        r = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                           timeout=5, check=False)
        commit = r.stdout.strip() or None
    except (OSError, subprocess.TimeoutExpired):
        pass
    return {"git_describe": describe, "git_commit": commit, "hash_scheme": HASH_SCHEME,
            "source_hash": combined_hash(hashes), "modules": hashes}


def changed_modules(meta_code: dict) -> list[str]:
    """The CODE_MODULES whose hash differs from the one recorded in a map's "code" block
    (all of them for a map recorded under another hash scheme)."""
    old = meta_code.get("modules", {}) if meta_code.get("hash_scheme") == HASH_SCHEME else {}
    now = code_hashes()
    return [m for m in CODE_MODULES if old.get(m) != now[m]]
