"""Damaged copies of a run's bag through `bag info`, `report`, `replay` and `bag recover` (issue 30):
what each command did and what recovery kept, the figures of docs/faults.md.

    tools/env.sh python bench/bag_faults.py BAG [--seeds 5] [--out FILE.json]

BAG: a good rosbag2 directory (a run's bag/, or bench/report_memory.py's). Per kind of damage
(200 flipped bytes, cut to half, 4 KiB zeroed in the middle, an empty .mcap, a metadata.yaml that
is not YAML) and seed: the exit status and first words of each command's error (the CLI's main() in
this process; replay with --wait-subscribers 0 on a domain of its own), and the messages `bag
recover` kept out of the bag's, with the chunks it skipped. tests/test_bag_faults.py holds the same
outcomes to account on a small bag.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

KINDS = ("flipped", "half", "zeroed", "empty", "metadata")


def run_cli(*argv) -> tuple[int, str]:
    from hhbus_bringup.cli import main
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([str(a) for a in argv])
    lines = err.getvalue().strip().splitlines()
    return code, (lines[-1] if lines else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", type=Path)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from test_bag_faults import damaged_copy

    from hhbus_bringup.bag import bag_dir, topic_counts

    good = bag_dir(args.bag)
    total = sum(topic_counts(good).values())
    print(f"{good}: {total} messages, {sum(f.stat().st_size for f in good.glob('*.mcap')) / 2**20:.1f} MiB")
    rows = []
    for kind in KINDS:
        for seed in range(args.seeds if kind in ("flipped", "zeroed") else 1):
            with tempfile.TemporaryDirectory() as tmp:
                bag = damaged_copy(good, Path(tmp), kind, seed)
                row = {"kind": kind, "seed": seed}
                for name, cmd in (("info", ("bag", "info", bag)),
                                  ("report", ("report", bag, "--out", Path(tmp) / "report")),
                                  ("replay", ("replay", bag, "--rate", "1000", "--wait-subscribers", "0"))):
                    code, line = run_cli(*cmd)
                    row[name] = {"exit": code, "error": line.replace(str(tmp), "<copy>")[:160]}
                    if name == "report":
                        row[name]["written"] = (Path(tmp) / "report").exists()
                code, line = run_cli("bag", "recover", bag)
                row["recover"] = {"exit": code, "error": line.replace(str(tmp), "<copy>")[:160]}
                if code == 0:
                    from hhbus_bringup.bag_check import salvage
                    stats: dict = {}
                    for _record in salvage(next(bag.glob("*.mcap.damaged")), stats):  # what recover skipped
                        pass
                    kept = sum(topic_counts(bag).values())
                    row["recover"].update(kept=kept, lost_messages=total - kept, damaged_stretches=stats["chunks_lost"],
                                          chunks_kept=stats["chunks_kept"], bytes_skipped=stats["bytes_skipped"])
                rows.append(row)
                rec = row["recover"]
                print(f"{kind:9s} seed {seed}: info {row['info']['exit']} report {row['report']['exit']} "
                      f"(written: {row['report']['written']}) replay {row['replay']['exit']} | recover {rec['exit']} "
                      + (f"kept {rec['kept']} of {total} (lost {rec['lost_messages']}, damaged stretches "
                         f"{rec['damaged_stretches']})" if rec["exit"] == 0 else rec["error"][:90]))
                print(f"          info: {row['info']['error'][:150]}")
    if args.out:
        args.out.write_text(json.dumps({"bag": str(good), "messages": total, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
