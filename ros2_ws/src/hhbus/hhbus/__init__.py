"""hhbus: the hydrostatic-transmission bench as a Python library (docs/api.md).

    import hhbus
    run = hhbus.simulate("sort1", "fuzzy")                  # the in-process closed loop, no ROS
    run.summary["energy_electric_kwh"], run.table()          # summary.json's keys, a pyarrow Table
    cmp = hhbus.compare("sort1", ["fixed", "fuzzy", "my_controller"])   # a plugin ranked beside ours
    hhbus.plot_operating_points(run)                         # a matplotlib Figure, the backend left alone
    rec = hhbus.load_run("runs/20260101-120000")            # a recorded run, from its bag

Importable from plain python after `make setup` (tools/setup.sh writes a .pth into the venv); the
Jupyter kernel of the venv: ``.venv/bin/python -m ipykernel install --user --name hhbus``.
"""
from hhbus.runs import Comparison, Run, compare, load_run, parameters, simulate, strategies, variants
from hhbus.plots import plot_comparison, plot_energy_breakdown, plot_operating_points, plot_runs

__all__ = ["simulate", "load_run", "compare", "Run", "Comparison", "strategies", "variants", "parameters",
           "plot_operating_points", "plot_energy_breakdown", "plot_runs", "plot_comparison"]
