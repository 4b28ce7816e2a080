"""Atomic file writes (a reader, or a crash, never sees a half-written file) and the YAML mapping reader."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import yaml


def atomic_write(path, data: bytes | str) -> Path:
    """Write `data` to `path` through a temporary file in the same directory, fsync, then
    os.replace; the file gets the usual umask permissions. Text is written as UTF-8."""
    path = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=str(path.parent))
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def write_json_atomic(path, data) -> Path:
    """JSON (indented, sorted keys) written atomically through :func:`atomic_write`."""
    return atomic_write(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def yaml_error_text(exc) -> str:
    """A YAML parser error as one line: "line L, column C: <problem>" (PyYAML's own text spans lines)."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or (str(exc).splitlines() or [""])[0]
    return f"{where}{problem}"


# libyaml's parser with PyYAML's safe constructors (the same objects as yaml.safe_load, ~10x faster: a
# parameter set is read at every study run); the pure-Python one where libyaml is not built in
_FAST_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_yaml_mapping(path, error, what: str = "file", top_level: str = "a mapping") -> dict:
    """A YAML file whose top level is a mapping, or `error` (an HhbusError subclass) naming the file:
    "<path>: <what> not found", "<path>: not valid YAML: line L, column C: ...", "<path>, line L,
    column C: not UTF-8 text" or "<path>: expected <top_level> at top level"."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: {what} not found")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise error(f"{path}, line {line}, column {column}: not UTF-8 text ({exc.reason})") from None
    try:
        data = yaml.load(text, Loader=_FAST_LOADER)
    except yaml.YAMLError:
        try:   # the pure-Python parser decides: its result, or its error text (libyaml's texts differ)
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise error(f"{path}: not valid YAML: {yaml_error_text(exc)}") from None
    if not isinstance(data, dict):
        raise error(f"{path}: expected {top_level} at top level")
    return data
