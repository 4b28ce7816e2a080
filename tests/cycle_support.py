"""Short driving cycles the tests write as CSV, so that a claim about a command or a loop is made
on a few seconds of driving instead of a whole built-in cycle."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def launch_and_stop_csv(path: Path, seconds: float = 40.0) -> str:
    """A launch at 0.8 m/s^2 to 8 m/s, a cruise, a stop at 0.9 m/s^2 from t = 28 s, rest: `seconds`
    at 0.5 s as a user's CSV at `path` (returned as str, the form --cycle takes)."""
    from hhbus_driver.cycles import DrivingCycle, write_cycle_csv
    t = np.arange(0.0, seconds, 0.5)
    speed = np.clip(np.minimum(0.8 * t, 8.0) - np.clip(0.9 * (t - 28.0), 0.0, None), 0.0, None)
    write_cycle_csv(DrivingCycle.from_speed(Path(path).stem, "a launch, a cruise and a stop (tests)", speed, 0.5),
                    path)
    return str(path)
