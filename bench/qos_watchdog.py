"""The realtime watchdog on DDS QoS events (issue 28): how soon the plant enters its safe state after
the controller's process is stopped (SIGSTOP: its publisher pauses, its participant stops asserting
liveliness), with the DDS watchdog first (`--stale-periods 50 --qos-deadline-periods 3`) and with the
defaults (stale 2, DDS 3: the step watchdog first); 100 Hz, a process per node, the square cycle.

    tools/env.sh python bench/qos_watchdog.py [--rate 100] [--repeat 1]

Prints, per case, which watchdog tripped, the steps from the last controller command to the safe
state (x the period = the detection time), the DDS counts, the load; last line a JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from graph_support import live_state_step, read_json, wait_for, work_dir  # noqa: E402

CASES = {"dds_first": ["--stale-periods", "50", "--qos-deadline-periods", "3"],
         "defaults": []}


def one(case: str, rate: float, tmp: Path) -> dict:
    from hhbus_bringup.bag import read_messages
    out = tmp / case
    argv = [sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--quiet", "--cycle", "square",
            "--duration", "30", "--mode", "realtime", "--rate", f"{rate:g}", "--processes", "separate", "--no-plots",
            *CASES[case]]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop_at = int(4 * rate)
    load = os.getloadavg()[0]
    try:
        work = wait_for(lambda: work_dir(out, proc.pid) if (work_dir(out, proc.pid) / "pids.json").exists() else None,
                        120, "pids.json")
        pids = read_json(work / "pids.json")
        wait_for(lambda: live_state_step(work / "bag" / "bag.mcap") >= stop_at or proc.poll() is not None, 120,
                 "the bus driving", interval=0.2)
        if proc.poll() is not None:
            return {"case": case, "error": "ended before the stop: " + proc.communicate()[1].strip()[-300:]}
        stopped_wall = time.monotonic()
        os.kill(pids["hst_ctrl_node"], signal.SIGSTOP)
        plant = psutil.Process(pids["plant_node"])
        wait_for(lambda: not plant.is_running() or plant.status() == psutil.STATUS_ZOMBIE, 120, "the plant's exit")
        os.kill(pids["hst_ctrl_node"], signal.SIGCONT)
        proc.communicate(timeout=120)
    finally:
        try:
            os.kill(pids["hst_ctrl_node"], signal.SIGCONT)
        except (ProcessLookupError, NameError, UnboundLocalError):
            pass
        if proc.poll() is None:
            proc.kill()
    errors = [st for _t, _ts, m in read_messages(out / "bag", ["/diagnostics"]) for st in m.status
              if st.name == "plant_node" and st.level == 2]
    first = errors[0]
    values = {kv.key: kv.value for kv in first.values}
    last = int(values["last_step"]) if "last_step" in values and values["last_step"].lstrip("-").isdigit() else None
    if last is None:  # the stale report names last_step.<stream>
        last = int(values.get("last_step.hst", values.get("last_step.driver", -1)))
    steps = int(values["step"]) - last
    return {"case": case, "tripped_by": first.message.split(":")[0], "steps_after_last_command": steps,
            "detection_ms": steps * 1e3 / rate, "deadline_missed": values.get("qos.deadline_missed"),
            "liveliness_lost": values.get("qos.liveliness_lost"), "load": load,
            "wall_s_to_exit": time.monotonic() - stopped_wall}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            for case in CASES:
                r = one(case, args.rate, Path(tmp) / str(i))
                results.append(r)
                if "error" in r:
                    print(f"{case}: {r['error']}")
                    continue
                print(f"{case}: {r['tripped_by']}, {r['steps_after_last_command']} steps after the last command "
                      f"({r['detection_ms']:.0f} ms), deadline missed {r['deadline_missed']}, liveliness lost "
                      f"{r['liveliness_lost']} (load {r['load']:.1f})", flush=True)
    print(json.dumps({"rate_hz": args.rate, "runs": results}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
