"""A short run's wall time with the run's DDS profile against the same profile at Fast DDS' default
heartbeat (3 s): the writers' heartbeat of `hhbus_bringup.network.HEARTBEAT_PERIOD_S` (stop 37), A/B.

    tools/env.sh python bench/run_end.py [--pairs 4] [--duration 8] [--processes composed|separate]

Each pair is one `./hhbus run --cycle square --duration D --no-plots` with the shipped profile and
one with its `<data_writer>` profile left out (given through FASTRTPS_DEFAULT_PROFILES_FILE, which
the launcher keeps), in turn, so that a drift of the machine's speed hits both. Prints each run's wall
time and the launcher's own seconds from the first state to the end, the medians and the ratio; the
JSON last.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in (ROOT / "ros2_ws" / "src").iterdir():
    if pkg.is_dir() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))

from hhbus_bringup.network import PROFILE_ENV, profile_xml  # noqa: E402


def one_run(out: Path, duration: float, processes: str, profile: Path) -> tuple[float, float]:
    """(wall s of the whole command, the summary's launcher_wall_s) of one run with `profile`."""
    env = dict(os.environ, **{name: str(profile) for name in PROFILE_ENV})
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--cycle", "square",
                           "--duration", f"{duration:g}", "--processes", processes, "--no-plots", "--quiet"],
                          env=env, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise SystemExit(f"run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, json.loads((out / "summary.json").read_text())["launcher_wall_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=4)
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--processes", choices=("composed", "separate"), default="composed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="hhbus-run-end-") as tmp:
        tmp = Path(tmp)
        shipped, default = tmp / "shipped.xml", tmp / "default_heartbeat.xml"
        shipped.write_text(profile_xml())
        default.write_text(re.sub(r"\s*<data_writer .*?</data_writer>", "", profile_xml(), flags=re.S))
        walls: dict[str, list[float]] = {"shipped": [], "default": []}
        spans: dict[str, list[float]] = {"shipped": [], "default": []}
        for k in range(args.pairs):
            for name, profile in (("shipped", shipped), ("default", default)):
                wall, span = one_run(tmp / f"{name}{k}", args.duration, args.processes, profile)
                walls[name].append(wall)
                spans[name].append(span)
                print(f"pair {k}: {name:8s} wall {wall:6.2f} s, first state to end {span:6.2f} s", flush=True)
    result = {name: {"wall_median_s": statistics.median(walls[name]), "span_median_s": statistics.median(spans[name]),
                     "walls_s": walls[name]} for name in walls}
    result["ratio_shipped_to_default"] = statistics.median(a / b for a, b in zip(walls["shipped"], walls["default"]))
    print(f"median wall: shipped {result['shipped']['wall_median_s']:.2f} s, Fast DDS' default heartbeat "
          f"{result['default']['wall_median_s']:.2f} s, ratio {result['ratio_shipped_to_default']:.2f} (pairwise)")
    print(json.dumps({"pairs": args.pairs, "duration_s": args.duration, "processes": args.processes, **result}))


if __name__ == "__main__":
    main()
