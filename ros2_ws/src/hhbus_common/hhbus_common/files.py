"""Atomic file writes (a reader, or a crash, never sees a half-written file) and the YAML mapping reader."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path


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
    import json
    return atomic_write(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def read_yaml_mapping(path, error, what: str = "file", top_level: str = "a mapping") -> dict:
    """A YAML file whose top level is a mapping, or `error` (an HhbusError subclass) naming the file:
    "<path>: <what> not found", "<path>: not valid YAML: ..." or "<path>: expected <top_level> at top level"."""
    import yaml
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: {what} not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise error(f"{path}: expected {top_level} at top level")
    return data
