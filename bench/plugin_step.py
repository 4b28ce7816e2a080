"""What a strategy plugin costs per step at Python speed (issue 27).

A plugin without a compiled step runs as a Python object behind the contract's guard
(hhbus_hst_ctrl.contract.GuardedStrategy: the sensor view of the state and the output checks).
Measured on sort1 (133 s, 13,300 steps at 100 Hz), dynamic plant, CPU time (process_time):

- `command_us`: one strategy.command() call, for the built-in `fuzzy`, the example plugin
  (examples/my_controller, loaded as a file spec) guarded, and the same class unguarded: the guard's
  own cost is the difference;
- `loop_us`: the whole in-process loop per step (cycle, driver, strategy, plant) with each;
- `compiled_loop_us`: the compiled closed loop (fuzzy only: hhbus_analysis.compiled_loop), per step.

    tools/env.sh python bench/plugin_step.py [--cycle sort1]

Last line: the figures as one JSON object.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hhbus_analysis.compiled_loop import run_compiled
from hhbus_analysis.simulation import run_closed_loop
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl.contract import GuardedStrategy
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.params import load_parameters

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = f"{ROOT / 'examples' / 'my_controller' / 'my_controller.py'}:MyController"


class _Timed:
    """Wraps a strategy and adds up the CPU time of its command() calls."""

    def __init__(self, inner):
        self.inner, self.spent, self.calls = inner, 0.0, 0

    def command(self, state):
        start = time.process_time()
        out = self.inner.command(state)
        self.spent += time.process_time() - start
        self.calls += 1
        return out


def measure(name: str, strategy, cycle, params) -> dict:
    timed = _Timed(strategy)
    start = time.process_time()
    result = run_closed_loop(cycle, name, params, 0.01, strategy=timed)
    loop = time.process_time() - start
    steps = len(result.states) - 1
    return {"command_us": round(1e6 * timed.spent / timed.calls, 2), "loop_us": round(1e6 * loop / steps, 2),
            "energy_kwh": round(result.states[-1].energy_electric / 3.6e6, 5)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycle", default="sort1")
    args = ap.parse_args()
    params = load_parameters()
    cycle = load_cycle(args.cycle, dt=0.01)
    out = {"cycle": args.cycle, "steps": len(cycle)}
    out["fuzzy"] = measure("fuzzy", make_strategy("fuzzy", params, 0.01), cycle, params)
    guarded = make_strategy(PLUGIN, params, 0.01)
    assert isinstance(guarded, GuardedStrategy)
    out["plugin_guarded"] = measure(PLUGIN, guarded, cycle, params)
    out["plugin_unguarded"] = measure(PLUGIN, make_strategy(PLUGIN, params, 0.01).inner, cycle, params)
    run_compiled(cycle, params, dt=0.01)  # warm (numba's cache)
    compiled = run_compiled(cycle, params, dt=0.01)
    out["compiled_loop_us"] = round(1e6 * compiled.wall_time / len(cycle), 2)
    out["guard_us"] = round(out["plugin_guarded"]["command_us"] - out["plugin_unguarded"]["command_us"], 2)
    for key in ("fuzzy", "plugin_guarded", "plugin_unguarded"):
        f = out[key]
        print(f"{key:17s} command {f['command_us']:7.2f} us   whole loop {f['loop_us']:7.2f} us/step   {f['energy_kwh']} kWh")
    print(f"compiled loop (fuzzy, one numba kernel): {out['compiled_loop_us']:.2f} us/step; the guard: {out['guard_us']:.2f} us/call")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
