"""compare's figures one job each (issue 26, hhbus_analysis.compare_plots): drawn on a study pool from
the slimmed results, they are the very files plot_comparison draws here, byte for byte; each job is sent
only the series its figure reads. No ROS.
"""
from __future__ import annotations

from hhbus_analysis.compare import compare
from hhbus_analysis.compare_plots import FIGURE_SERIES, figure_jobs, figure_names, plot_comparison, slim
from hhbus_analysis.study_pool import StudyPool

VARIANTS = ("fixed", "fuzzy", "fuzzy+regen")


def test_the_figures_on_the_pool_are_the_figures_drawn_here(tmp_path):
    results = compare("sort1", VARIANTS, workers=1, duration_s=40.0, bounds=False)
    here = plot_comparison(results, tmp_path / "here", "sort1")
    with StudyPool(2) as pool:
        there = pool.run(figure_jobs(results, tmp_path / "pool", "sort1"))
    assert [p.name for p in here] == [p.name for p in there] == figure_names(results)
    assert "compare_accumulator.png" in figure_names(results)
    for a, b in zip(here, there):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_a_figure_job_carries_only_its_series():
    results = compare("sort1", VARIANTS, workers=1, duration_s=5.0, bounds=False)
    for name in figure_names(results):
        kept = {k for r in slim(results, name) for k in r.series}
        assert kept <= {"time", "reference_speed", *FIGURE_SERIES[name]}
        assert all(r.run is None and r.quasi_static is None for r in slim(results, name))


def test_the_writer_saves_the_pixels_of_matplotlibs_own_pass(tmp_path):
    """FigureWriter.save drops the layout engine tight_layout leaves (savefig's second layout pass):
    the file is the one savefig writes with that pass, byte for byte."""
    import numpy as np

    from hhbus_common.figures import FigureWriter, pyplot

    plt = pyplot()
    t = np.linspace(0.0, 100.0, 5001)
    files = []
    for second_pass in (True, False):
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for k in range(4):
            axes[0].plot(t, np.sin(t / (k + 1)), lw=0.8, label=f"line {k}")
            axes[1].plot(t, np.cos(t / (k + 2)) * 1e3, lw=0.8, label=f"line {k}")
        for ax in axes:
            ax.legend(fontsize=8, ncol=2)  # loc "best": placed at draw time
        axes[1].set(xlabel="time (s)", ylabel="power (kW)")
        if second_pass:
            fig.tight_layout()
            fig.savefig(tmp_path / "pass.png", dpi=110)
            plt.close(fig)
            files.append(tmp_path / "pass.png")
        else:
            files.append(FigureWriter(tmp_path / "writer").save(fig, "pass.png"))
    assert files[0].read_bytes() == files[1].read_bytes()


RAISES = '''
from hhbus_hst_ctrl.strategies import Strategy


class RaisesAt(Strategy):
    def _displacements(self, state, optimum):
        if state.step == 120:
            raise RuntimeError("my bug")
        return 1.0, 1.0
'''


def test_a_run_that_fails_on_the_pool_leaves_nothing_written(tmp_path):
    """`./hhbus compare` on its pool (the figures drawn as their runs come in): a plugin that breaks its
    contract is one error line, exit 2, and neither the output directory nor its temporary one is left."""
    import subprocess
    import sys

    plugin = tmp_path / "raises.py"
    plugin.write_text(RAISES)
    cycle = tmp_path / "short.csv"
    cycle.write_text("time_s,speed_kmh\n0,0\n10,40\n18,40\n26,0\n30,0\n")
    out = tmp_path / "runs" / "cmp"
    done = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "compare", "--cycle", str(cycle), "--variants",
                           f"fixed,fuzzy,fuzzy+regen,{plugin}:RaisesAt", "--no-bound", "--workers", "2",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.strip().splitlines()[-1].startswith("hhbus: error: ") and "RaisesAt" in done.stderr
    assert not out.exists() and list((tmp_path / "runs").iterdir()) == []
