"""Realtime runs' ends under load (docs/realtime.md, the teardown crash): --runs short realtime runs of
the default graph (square, --duration s at 100 Hz), --parallel of them at a time on this machine, each
end sorted by what the launcher said: completed (exit 0), the safe state (a node's fault exit, e.g. 4:
the two-period watchdog under the load the parallel runs make), killed by a signal (SIGSEGV: the
crash this bench found, once in about 75 runs before node processes ended by
hhbus_common.process_exit.exit_process), or anything else.

    tools/env.sh python bench/teardown.py [--runs 36] [--parallel 3] [--duration 3] [--json FILE]

Prints a line per run that did not complete, the counts, and the JSON last.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path



def one_run(out: Path, duration: float) -> str:
    """How one realtime run ended: "completed", "exit status N" or "killed by SIGNAME"."""
    proc = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--cycle", "square",
                           "--duration", f"{duration:g}", "--mode", "realtime", "--rate", "100", "--no-plots",
                           "--quiet"], capture_output=True, text=True)
    if proc.returncode == 0:
        return "completed"
    found = re.search(r"\((exit status \d+|killed by [A-Z]+)\) ended the run", proc.stderr)
    return found.group(1) if found else f"hhbus exit {proc.returncode}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=36)
    parser.add_argument("--parallel", type=int, default=3)
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if args.runs < 1 or args.parallel < 1 or not args.duration > 0:
        parser.error("--runs and --parallel must be >= 1, --duration > 0")
    counts: dict[str, int] = {}
    with tempfile.TemporaryDirectory(prefix="hhbus-teardown-") as tmp, ThreadPoolExecutor(args.parallel) as pool:
        ends = pool.map(lambda i: one_run(Path(tmp) / f"run{i}", args.duration), range(args.runs))
        for i, end in enumerate(ends):
            counts[end] = counts.get(end, 0) + 1
            if end != "completed":
                print(f"run {i}: {end}", flush=True)
    print("  ".join(f"{end}: {n}" for end, n in sorted(counts.items())), flush=True)
    result = {"runs": args.runs, "parallel": args.parallel, "duration_s": args.duration, "ends": counts}
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
