"""``hhbus bag info DIR`` and ``hhbus bag recover DIR``: what ``ros2 bag info`` and ``ros2 bag reindex``
do (no rosbag2 wheels exist for Jazzy on PyPI).

info: storage, file, size, duration, start and end, message count, and per topic its type, count
and serialization; DIR is a rosbag2 directory or a run directory holding bag/. It reads the whole
file once and checks every CRC it holds (each chunk's, the data section's, the summary's;
hhbus_bringup.bag_check.verify_mcap): a mismatch, a file cut short or a metadata.yaml that is not
YAML is one error line naming the file and the byte, exit 2. --check also decodes every message.
recover: a bag whose recorder was killed (an .mcap without summary, no metadata.yaml), or whose
.mcap is cut short or damaged (metadata.yaml present: a copy cut short, a disk that filled up),
rewritten into a complete rosbag2 directory that rosbags reads: every message of every intact
chunk up to the first damaged one kept (``hhbus_bringup.bag.recover_bag``).
"""
from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path

NAME = "bag"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="bag info DIR | bag recover DIR", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="bag_command", metavar="<info|recover>", required=True)
    info = sub.add_parser("info", help="topics, counts, duration and storage of a bag")
    info.add_argument("dir", type=Path, help="rosbag2 directory (or a run directory with bag/)")
    info.add_argument("--check", action="store_true",
                      help="also decode every message by the definitions the bag carries")
    info.set_defaults(_run=run_info)
    recover = sub.add_parser("recover", help="make the bag of a killed recorder readable again")
    recover.add_argument("dir", type=Path, help="the unfinished rosbag2 directory (or a run directory with bag/)")
    recover.set_defaults(_run=run_recover)
    p.set_defaults(_run=run_info)
    return p


def run(args) -> int:
    return run_info(args)


def _stamp(ns: int) -> str:
    t = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
    return f"{t.strftime('%Y-%m-%d %H:%M:%S.%f')[:-3]} UTC ({ns / 1e9:.9f} s)"


def bag_info(path, verify: bool = True, check: bool = False) -> dict:
    """The facts ``hhbus bag info`` prints, as a dict (rosbags' Reader over metadata.yaml); with
    ``verify`` every .mcap is read once and its CRCs checked (``integrity``: per file the chunks,
    how many carry a CRC, the data section's CRC), with ``check`` every message decoded too."""
    # deferred (./hhbus --help): rosbags, numpy and mcap
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    from hhbus_bringup.bag import BagError, bag_dir, reading, typestore
    from hhbus_bringup.bag_check import check_metadata, verify_mcap

    directory = bag_dir(path)
    meta = check_metadata(directory)
    integrity = {}
    if verify or check:
        store = None
        if check:
            with reading(directory), AnyReader([directory], default_typestore=typestore()) as reader:
                store = reader.typestore
        for name in meta.get("relative_file_paths", []):
            if name.endswith(".mcap"):
                integrity[name] = verify_mcap(directory / name, decode=check, store=store)
    try:
        with reading(directory), Reader(directory) as reader:
            files = [directory / p for p in meta.get("relative_file_paths", [])]
            topics = {}
            for c in reader.connections:
                entry = topics.setdefault(c.topic, {"type": c.msgtype, "count": 0,
                                                    "serialization": c.ext.serialization_format})
                entry["count"] += c.msgcount
            n = reader.message_count
            return {"directory": str(directory), "storage": meta.get("storage_identifier", "?"),
                    "version": meta.get("version"), "files": [str(f) for f in files],
                    "size_bytes": sum(f.stat().st_size for f in files if f.exists()),
                    # rosbags' end_time is one nanosecond past the last message
                    "duration_ns": reader.end_time - 1 - reader.start_time if n else 0,
                    "start_ns": reader.start_time if n else 0,
                    "end_ns": reader.end_time - 1 if n else 0, "messages": n, "topics": topics,
                    "custom_data": dict(meta.get("custom_data") or {}), "integrity": integrity}
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags' own errors: name the directory
        raise BagError(f"{directory}: unreadable bag: {exc}") from None


def run_info(args) -> int:
    info = bag_info(args.dir, check=getattr(args, "check", False))
    size = info["size_bytes"]
    print(f"Directory:         {info['directory']}")
    print(f"Files:             {', '.join(Path(f).name for f in info['files'])}")
    print(f"Bag size:          {size / 1024 ** 2:.2f} MiB ({size} bytes)")
    print(f"Storage id:        {info['storage']} (rosbag2 version {info['version']})")
    print(f"Duration:          {info['duration_ns'] / 1e9:.9f} s")
    if info["messages"]:
        print(f"Start:             {_stamp(info['start_ns'])}")
        print(f"End:               {_stamp(info['end_ns'])}")
    print(f"Messages:          {info['messages']}")
    width = max([len(t) for t in info["topics"]] + [5])
    print("Topic information: ")
    for topic, t in sorted(info["topics"].items()):
        print(f"    {topic:{width}s}  {t['type']:38s} {t['count']:9d} messages  {t['serialization']}")
    for key, value in sorted(info["custom_data"].items()):
        print(f"Custom data:       {key} = {value}")
    for name, facts in info["integrity"].items():
        crcs = (f"{facts['chunk_crcs']} of {facts['chunks']} chunk CRCs ok, data section CRC {facts['data_crc']}"
                if facts["chunk_crcs"] or facts["data_crc"] != "absent" else
                f"{facts['chunks']} chunks, no CRCs written (an older bag): structure ok")
        decoded = f", {facts['decoded']} of {facts['messages']} messages decoded" if getattr(args, "check", False) else ""
        print(f"Integrity:         {name}: {crcs}{decoded}")
    return 0


def run_recover(args) -> int:
    # deferred (./hhbus --help): rosbags, numpy and mcap
    from hhbus_bringup.bag import BagError, recover_bag
    from hhbus_bringup.bag_check import precheck, verify_mcap

    directory = Path(args.dir)
    if not list(directory.glob("*.mcap")) and (directory / "bag").is_dir():
        directory = directory / "bag"
    if not directory.is_dir():
        raise BagError(f"{directory}: no such directory")
    if (directory / "metadata.yaml").is_file():
        try:  # a complete bag is left as it is; a damaged one (cut short, bad CRC, bad metadata) recovered
            precheck(directory)
            for mcap in sorted(directory.glob("*.mcap")):
                verify_mcap(mcap)
        except BagError as exc:
            print(f"recovering {directory}: {exc}", file=sys.stderr)
        else:
            raise BagError(f"{directory}: the bag is complete and its CRCs match: nothing to recover")
    result = recover_bag(directory)
    print(f"recovered {directory}: {result['messages']} messages from {result['chunks_kept']} intact chunks"
          + (f", {result['chunks_lost']} damaged stretches ({result['bytes_skipped']} bytes) skipped"
             if result["chunks_lost"] else "")
          + (f" (the damaged file kept as {result['kept']})" if result.get("kept") else ""))
    for topic, n in sorted(result["topics"].items()):
        print(f"    {topic:28s} {n:9d}")
    return 0
