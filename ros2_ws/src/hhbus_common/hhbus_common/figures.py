"""PNG figures: one place for the matplotlib backend and the save settings of every plot."""
from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib.pyplot, its backend left as the caller has it (issue 27): the CLI selects Agg
    (hhbus_bringup.cli sets MPLBACKEND), a notebook keeps its inline backend, and without a display
    matplotlib falls back to Agg by itself."""
    import matplotlib.pyplot as plt
    return plt


class FigureWriter:
    """Saves figures into `directory` (created) at one resolution and keeps their paths."""

    def __init__(self, directory, dpi: int = 110):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.dpi = dpi
        self.paths: list[Path] = []

    def save(self, fig, name: str) -> Path:
        fig.tight_layout()
        path = self.directory / name
        fig.savefig(path, dpi=self.dpi)
        pyplot().close(fig)
        self.paths.append(path)
        return path
