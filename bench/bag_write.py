"""The recorder's bag writing: CRCs and chunk compression, their cost per message and the bag size
(issue 30).

    tools/env.sh python bench/bag_write.py [--cycle bogota_urban] [--seconds 0] [--repeat 3] [--out FILE.json]

The messages are a real run's: the in-process closed loop (fuzzy driver and strategy, dynamic plant)
over --cycle (--seconds 0: the whole cycle), serialised as the graph's nodes send them (CDR, the
recorder's four /hhbus topics and /clock). Each variant writes them all with
hhbus_bringup.bag.BagWriter (64 KiB / 0.5 s chunks, as the recorder) into a fresh directory on the
same disk, --repeat times; printed per variant: wall us per message (min and median over the
repeats, the close included), the ratio against the bag without CRCs and without compression (the
writer as it was: rosbags' own chunk close, slower at its message indexes than ours, so the CRCs'
own cost is printed apart: zlib.crc32 over the bag's bytes, per message), the bag's size and its ratio, then the time read_columns takes for the report's
topics and rosbags' Reader for every message (min of the repeats). The machine is shared: the load
average is printed beside the figures. No test asserts a time.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

VARIANTS = (("no CRC, none (before)", dict(crcs=False, compression="none")),
            ("CRC, none", dict(compression="none")),
            ("CRC, zstd", dict(compression="zstd")),
            ("CRC, lz4", dict(compression="lz4")))


def run_messages(cycle_name: str, seconds: float) -> list[tuple[str, int, bytes]]:
    """(topic, stamp, CDR bytes) of a closed-loop run, in the order the graph sends them."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.bag import typestore
    from hhbus_bringup.inprocess_bag import TOPIC_TYPES, _message
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = load_cycle(cycle_name, dt=0.01)
    if seconds > 0:
        n = int(seconds / 0.01)
        cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                        grade=cycle.grade[:n])
    result = run_closed_loop(cycle, "fuzzy", params, 0.01, strategy=make_strategy("fuzzy", params, 0.01))
    store = typestore()
    types = store.types
    out = []
    streams = (("/hhbus/plant/state", result.states), ("/hhbus/cycle/reference", result.references),
               ("/hhbus/driver/command", result.driver_commands), ("/hhbus/hst/command", result.hst_commands))
    for k in range(len(result.states)):
        stamp = k * 10_000_000
        clock = types["rosgraph_msgs/msg/Clock"](clock=types["builtin_interfaces/msg/Time"](
            sec=stamp // 10**9, nanosec=stamp % 10**9))
        out.append(("/clock", stamp, bytes(store.serialize_cdr(clock, "rosgraph_msgs/msg/Clock"))))
        for topic, samples in streams:
            if k < len(samples):
                msg = _message(store, TOPIC_TYPES[topic], samples[k], samples[k].step * 10_000_000)
                out.append((topic, samples[k].step * 10_000_000, bytes(store.serialize_cdr(msg, TOPIC_TYPES[topic]))))
    return out


def write_once(directory: Path, messages, options) -> float:
    from hhbus_bringup.bag import TOPIC_TYPES, BagWriter

    topics = {t: TOPIC_TYPES[t] for t in ("/hhbus/plant/state", "/hhbus/cycle/reference",
                                          "/hhbus/driver/command", "/hhbus/hst/command", "/clock")}
    start = time.perf_counter()
    writer = BagWriter(directory, topics, **options)
    write = writer.write
    for topic, stamp, data in messages:
        write(topic, stamp, data)
    writer.close()
    return time.perf_counter() - start


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycle", default="bogota_urban")
    ap.add_argument("--seconds", type=float, default=0.0, help="only the first S s of the cycle (0: all)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON too")
    args = ap.parse_args(argv)
    from hhbus_bringup.bag import read_columns
    from rosbags.rosbag2 import Reader

    messages = run_messages(args.cycle, args.seconds)
    n = len(messages)
    payload = sum(len(d) for _t, _s, d in messages)
    print(f"{args.cycle}: {n} messages, {payload / 2**20:.1f} MiB of CDR; load {os.getloadavg()[0]:.1f}")
    report = {"cycle": args.cycle, "messages": n, "payload_bytes": payload, "variants": {}}
    base_us = base_size = None
    topics = ["/hhbus/plant/state", "/hhbus/cycle/reference", "/hhbus/driver/command", "/hhbus/hst/command"]
    with tempfile.TemporaryDirectory(dir=Path(__file__).resolve().parent.parent) as tmp:
        for label, options in VARIANTS:
            walls, size, read_s, rosbags_s = [], 0, [], []
            for r in range(args.repeat):
                d = Path(tmp) / f"bag{r}"
                walls.append(write_once(d, messages, options))
                size = sum(f.stat().st_size for f in d.glob("*.mcap"))
                t = time.perf_counter()
                read_columns(d, topics)
                read_s.append(time.perf_counter() - t)
                if r == 0:
                    t = time.perf_counter()
                    with Reader(d) as reader:
                        for _item in reader.messages():
                            pass
                    rosbags_s.append(time.perf_counter() - t)
                shutil.rmtree(d)
            us = [w / n * 1e6 for w in walls]
            base_us = base_us or min(us)
            base_size = base_size or size
            row = {"us_per_message_min": min(us), "us_per_message_median": statistics.median(us),
                   "ratio": min(us) / base_us, "size_bytes": size, "size_ratio": size / base_size,
                   "read_columns_s": min(read_s), "rosbags_read_all_s": min(rosbags_s),
                   "load": os.getloadavg()[0]}
            report["variants"][label] = row
            print(f"{label:24s} {row['us_per_message_min']:6.2f} us/msg (median {row['us_per_message_median']:.2f}, "
                  f"x{row['ratio']:.2f})  {size / 2**20:7.2f} MiB (x{row['size_ratio']:.3f})  "
                  f"read_columns {row['read_columns_s']:.2f} s  rosbags {row['rosbags_read_all_s']:.2f} s  "
                  f"load {row['load']:.1f}", flush=True)
        # the CRCs alone: zlib.crc32 over every byte the CRC'd bag holds (its chunks' records and the file)
        import zlib
        d = Path(tmp) / "crc"
        write_once(d, messages, {"compression": "none"})
        data = b"".join(f.read_bytes() for f in d.glob("*.mcap"))
        t = time.perf_counter()
        for _r in range(args.repeat):
            zlib.crc32(data)
        crc_us = (time.perf_counter() - t) / args.repeat / n * 1e6 * 2  # the chunks' CRC and the data section's
        report["crc32_us_per_message"] = crc_us
        print(f"the CRCs alone (zlib.crc32 twice over the bag's bytes): {crc_us:.3f} us/msg")
    if args.out:
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
