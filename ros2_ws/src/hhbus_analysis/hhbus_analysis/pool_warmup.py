"""The compiled loop's kernels loaded once for a whole process pool (issue 26): study_pool's forkserver
imports this module (study_pool.PRELOAD) and so loads, or compiles where the on-disk cache is stale,
the numba kernels of the compiled loop and of the plants in the server itself, before any worker is
forked from it; every worker then starts with them in memory, where each worker loaded (or, after
a kernel source changed, compiled: ~1 min apiece on this machine) them again at its first run.

Importing it runs `warm()` once; a failure (a stale optimal map, say) is not an error here: each
worker then loads the kernels itself at its first run, as without this module.
"""
from __future__ import annotations

from hhbus_analysis.compare import run_variant
from hhbus_common.errors import HhbusError
from hhbus_plant import transmissions

WARM_CYCLE, WARM_SECONDS = "sort1", 1.0  # one second of sort1 runs every kernel of a loop


def warm() -> bool:
    """The kernels loaded in this process: the compiled loop (one run of `fuzzy`, whose kernel every
    compiled variant shares; it also reads the parameters and the map into hhbus_analysis.study_cache,
    which the workers inherit), the plants' own steps and the loop of the plants with a kernel of their own
    (one run of `electric`: every compare runs it and the power split, on both workers, where each
    compiled it after a kernel's source changed); False where it could not."""
    try:
        run_variant("fuzzy", WARM_CYCLE, duration_s=WARM_SECONDS)
        transmissions.warm_up()
        run_variant("electric", WARM_CYCLE, duration_s=WARM_SECONDS)
    except (HhbusError, OSError, ValueError, AttributeError):
        return False
    return True


WARMED = warm()

__all__ = ["warm", "WARMED"]
