"""The long fuzz runs (issue 30): tests/test_fuzz_parsers.py with many more generated inputs.

    tools/env.sh python bench/fuzz.py [--scale 20] [-k EXPR] [--out FILE.json]

Runs the suite's property tests (the cycle CSV, the parameter YAMLs, the .fis files, the sweep spec,
the bench's CAN frames, damaged MCAP bags) with $HHBUS_FUZZ_SCALE = --scale (each test's example
count in the suite times the scale), and prints per test the inputs tried, how many gave a valid
result and how many a clear error (HhbusError / BadFrame naming the file, line or key), the number
of distinct error kinds and the commonest, and the wall time (the load average beside it). A
failure is printed as pytest prints it (hypothesis' shrunk input), and the exit status is pytest's.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=float, default=20.0, help="examples = the suite's count x SCALE")
    ap.add_argument("-k", default=None, help="only the tests matching this pytest -k expression")
    ap.add_argument("--out", type=Path, default=None, help="write the tallies as JSON too")
    args = ap.parse_args(argv)
    with tempfile.NamedTemporaryFile("r", suffix=".jsonl", delete=False) as tmp:
        report = Path(tmp.name)
    env = dict(os.environ, HHBUS_FUZZ_SCALE=str(args.scale), HHBUS_FUZZ_REPORT=str(report))
    cmd = [sys.executable, "-m", "pytest", str(ROOT / "tests" / "test_fuzz_parsers.py"), "-q", "-p", "no:cacheprovider",
           "--durations=0"] + (["-k", args.k] if args.k else [])
    start = time.monotonic()
    load0 = os.getloadavg()[0]
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.monotonic() - start
    durations = {}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] == "call" and parts[0].endswith("s"):
            durations[parts[2].split("::")[-1]] = float(parts[0][:-1])
    rows = [json.loads(line) for line in report.read_text().splitlines() if line.strip()]
    report.unlink()
    print(f"scale {args.scale:g}: {wall:.0f} s wall, load {load0:.1f} -> {os.getloadavg()[0]:.1f}")
    print(f"{'test':32s} {'inputs':>7s} {'valid':>7s} {'errors':>7s} {'kinds':>6s} {'s':>6s}  commonest error")
    total = 0
    for r in rows:
        n = r["valid"] + r["errors"]
        total += n
        top = r["top"][0][0] if r["top"] else "-"
        print(f"{r['test']:32s} {n:7d} {r['valid']:7d} {r['errors']:7d} {r['kinds']:6d} "
              f"{durations.get(r['test'], float('nan')):6.1f}  {top}")
    print(f"{'total':32s} {total:7d}")
    if proc.returncode != 0:
        print(proc.stdout[-6000:])
        print(proc.stderr[-2000:], file=sys.stderr)
    if args.out:
        args.out.write_text(json.dumps({"scale": args.scale, "wall_s": wall, "tests": rows,
                                        "durations_s": durations, "returncode": proc.returncode}, indent=2) + "\n")
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
