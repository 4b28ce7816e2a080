"""``hhbus export RUN_OR_BAG --format mf4|parquet|csv [--out PATH] [--topics ...]``: a recorded run
as measurement files (docs/exports.md).

Every topic's fields become channels with their units (from the message definitions): MF4 (ASAM
MDF 4.10, asammdf; one channel group per topic), Parquet (pyarrow; one file per topic, units in the
schema metadata) or CSV (one file per topic, the unit in the header). Default output beside the bag:
RUN/export.mf4, RUN/export_parquet/, RUN/export_csv/. Atomic: nothing half-written on an error.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

NAME = "export"


def add_parser(subparsers) -> argparse.ArgumentParser:
    from hhbus_bringup.export import FORMATS  # deferred to the parser's build: numpy (no asammdf, pyarrow)

    p = subparsers.add_parser(NAME, help="export a run to MF4, Parquet or CSV (channels with units)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", type=Path, help="run directory or rosbag2 directory")
    p.add_argument("--format", required=True, choices=FORMATS, help="mf4 | parquet | csv")
    p.add_argument("--out", type=Path, default=None,
                   help="the .mf4 file, or the directory of the Parquet/CSV files (default: beside the bag)")
    p.add_argument("--topics", nargs="+", default=None, metavar="TOPIC", help="only these topics (default: all)")
    return p


def run(args: argparse.Namespace) -> int:
    from hhbus_bringup.export import export  # deferred: rosbags, numpy; asammdf and pyarrow in it per format

    t0 = time.perf_counter()
    target, tables = export(args.bag, args.format, args.out, args.topics)
    messages = sum(len(t) for t in tables)
    channels = sum(len(t.channels) for t in tables)
    print(f"export: {target} ({args.format}): {len(tables)} topics, {channels} channels, {messages} messages "
          f"in {time.perf_counter() - t0:.2f} s", file=sys.stderr)
    return 0
