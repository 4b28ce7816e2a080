"""PNG figures: one place for the matplotlib backend and the save settings of every plot."""
from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib.pyplot, its backend left as the caller has it (issue 27): the CLI selects Agg
    (hhbus_bringup.cli sets MPLBACKEND), a notebook keeps its inline backend, and without a display
    matplotlib falls back to Agg by itself."""
    import matplotlib.pyplot as plt  # deferred: matplotlib (~0.5 s), for whoever draws, not every importer
    return plt


FORMATS = ("png", "svg", "pdf")  # what `--format` of the figure commands offers (matplotlib writes each)


class FigureWriter:
    """Saves figures into `directory` (created) at one resolution and keeps their paths; `fmt`
    (one of FORMATS) replaces the suffix of every name (a vector format ignores `dpi` but for images)."""

    def __init__(self, directory, dpi: int = 110, fmt: str = "png"):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.dpi = dpi
        self.fmt = fmt
        self.paths: list[Path] = []

    def save(self, fig, name: str) -> Path:
        for ax in fig.axes:  # a legend inside its axes moves no margin: not placed twice ('best': ~20 % of a figure)
            legend = ax.get_legend()
            if legend is not None and legend.get_bbox_to_anchor() is ax.bbox:
                legend.set_in_layout(False)
        fig.tight_layout()
        # tight_layout leaves a placeholder layout engine, for which savefig lays out and draws the whole
        # figure once more before it renders (~25 % of a figure's time); the same pixels without it (issue 26)
        fig.set_layout_engine(None)
        path = (self.directory / name).with_suffix("." + self.fmt)
        fig.savefig(path, dpi=self.dpi)
        pyplot().close(fig)
        self.paths.append(path)
        return path
