"""The bench link's python-can interfaces by name (``--can-interface``), in a module without
python-can so that the CLI builds its parsers without importing it (python-can imports its file
formats, asammdf among them: seconds on this machine; issue 25 §4)."""
from __future__ import annotations

INTERFACES = ("virtual", "socketcan", "tcp")
