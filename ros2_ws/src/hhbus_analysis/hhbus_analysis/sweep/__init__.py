"""Design studies at scale on Dask (issue 16): grids, one-at-a-time and Latin hypercube samples over
the bus's parameters, catalogue combinations, strategies, cycles and the plant model.

Split by job (issue 25): `spec` (the parameters and the YAML spec, validated whole before anything
runs), `design` (the spec's runs, each a configuration dict with its content hash), `runs` (one
run's row: the `ideal` or the `closed_loop` kernel, the closed loop compiled where the variant
compiles), `store` (the append-only results), `execution` (Dask or this process, Ctrl-C, a lost
scheduler, the workers' code check) and `report` (the sensitivity table, bands and plots). Every
name is here too: `from hhbus_analysis import sweep; sweep.load_spec(...)`. See docs/studies.md.
"""
from __future__ import annotations

from hhbus_analysis.sweep.design import config_hash, context_stamp, design_points, expand
from hhbus_analysis.sweep.execution import (INTERRUPT_POLL_S, WORKER_CONFIG, ProgressBar, SchedulerLostError,
                                            SweepOutcome, check_workers, execute, local_cluster)
from hhbus_analysis.sweep.report import (plot_pareto, plot_tornado, saving_bands, sensitivity_markdown,
                                         sensitivity_table, study_rows)
from hhbus_analysis.sweep.runs import (CodeMismatchError, apply_changes, check_code, closed_loop_run, load_cycles,
                                       local_code_hash, run_cycle, run_one)
from hhbus_analysis.sweep.spec import (DEFAULT_SETTINGS, DESIGNS, KERNELS, PARAMETERS, SETTINGS, STRATEGIES, Parameter,
                                       SweepSpec, SweepSpecError, check_value, load_spec)
from hhbus_analysis.sweep.store import (PARTS_DIR, RESULTS_FILE, ResultStore, _write_parquet_atomic, pq_rows_on_disk,
                                        read_results, result_files)

__all__ = ["config_hash", "context_stamp", "design_points", "expand", "INTERRUPT_POLL_S", "WORKER_CONFIG",
           "ProgressBar", "SchedulerLostError", "SweepOutcome", "check_workers", "execute", "local_cluster",
           "plot_pareto", "plot_tornado", "saving_bands", "sensitivity_markdown", "sensitivity_table", "study_rows",
           "CodeMismatchError", "apply_changes", "check_code", "closed_loop_run", "load_cycles", "local_code_hash",
           "run_cycle", "run_one", "DEFAULT_SETTINGS", "DESIGNS", "KERNELS", "PARAMETERS", "SETTINGS", "STRATEGIES",
           "Parameter", "SweepSpec", "SweepSpecError", "check_value", "load_spec", "PARTS_DIR", "RESULTS_FILE",
           "ResultStore", "_write_parquet_atomic", "pq_rows_on_disk", "read_results", "result_files"]
