"""The CAN fault matrix against the gateway (issue 30; docs/can_bench.md "Faults").

    tools/env.sh python bench/can_faults.py [--faults drop,bad_crc,...] [--rates 0.01,0.1,1]
                                            [--modes realtime,lockstep] [--seed 0] [--json FILE]

Each case is a real run of the graph with the gateway in the plant's place (``./hhbus run --plant
can --can-interface tcp``) against the bench simulator, over the loopback TCP CAN FD segment whose hub
injects the fault (``hhbus_can_bench.faults.FaultyHub``): every frame of either direction is hit with
the case's probability from the gateway's command of step ``onset`` on (1.0 = every frame).

- realtime: 10 Hz (``--rt-rate``: at 25 Hz the composed graph's driver and controller missed their
  2-period deadline at a load of 10 on this 2-core machine, a fault of the machine, not of the link),
  ``--rt-seconds`` (6) of SORT 1, the fault from step 20 (2 s). Outcome: the safe state ("bench
  silent" ERROR on /diagnostics) with the wall time from the first frame hit to that status
  (``t_safe``) and the gateway's own ``silent_ms`` (since its last complete state), or the run to its
  end with its distance and electric energy against the clean run of the same mode (realtime is
  wall-clock: the clean run itself differs from run to run by the periods the machine's load costs).
- lockstep: 100 Hz, ``--ls-seconds`` (2) of SORT 1, the fault from step 20. Outcome: the recorded
  states against the clean run's (equal, bit for bit, when the link healed every fault by resending),
  or the bench timeout (no answer within ``step_timeout_s``, 5 s: exit 3).
- the counters: the gateway's last status on /diagnostics (as the bag recorded it): bad, lost and
  ignored frames, late answers (realtime periods without a state), resent commands (lockstep),
  the bench's own bad and lost frames and command timeouts; what the injector did (frames hit, lost).

Prints one table row per case, then the table as Markdown (docs/can_bench.md carries it). About
12 s per realtime case and 3-15 s per lockstep case plus the graph's start; the whole matrix (8
faults x 3 rates x 2 modes + 2 clean runs) takes about 10-15 minutes here. No test asserts a time.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PLANT = "/hhbus/plant/state"
COUNTERS = ("can_bad_frames", "can_lost_frames", "can_ignored_frames", "can_late_answers", "can_resent_commands",
            "bench_bad_frames", "bench_lost_frames", "bench_command_timeouts")


def run_case(kind: str | None, rate: float, mode: str, args, out: Path) -> dict:
    from hhbus_plant.params import load_parameters
    from hhbus_can_bench.bench import BenchSimulator
    from hhbus_can_bench.buses import CanTcpHub, TcpBus
    from hhbus_can_bench.faults import FaultInjector, FaultyHub
    from hhbus_can_bench.protocol import BenchProtocol

    hz = args.rt_rate if mode == "realtime" else 100.0
    seconds = args.rt_seconds if mode == "realtime" else args.ls_seconds
    injector = None
    if kind is None:
        hub = CanTcpHub("127.0.0.1", 0)
    else:
        injector = FaultInjector(kind, rate, period_s=1.0 / hz, seed=args.seed, onset_step=args.onset)
        hub = FaultyHub(injector, "127.0.0.1", 0)
    bench_bus = TcpBus(hub.channel)
    bench = RecordingBench(bench_bus, load_parameters(), hz, BenchProtocol())
    thread = bench.start_thread()
    t0 = time.perf_counter()
    try:
        argv = [sys.executable, "-m", "hhbus_bringup.cli", "run", "--plant", "can", "--can-interface", "tcp",
                "--can-channel", hub.channel, "--mode", mode, "--rate", f"{hz:g}", "--cycle", "sort1",
                "--duration", f"{seconds:g}", "--out", str(out), "--no-plots", "--quiet"]
        r = subprocess.run(argv, capture_output=True, text=True, timeout=600, cwd=ROOT)
    finally:
        bench.stop()
        thread.join(timeout=2.0)
        bench_bus.shutdown()
        hub.close()
    case = {"fault": kind or "none", "rate": rate, "mode": mode, "rate_hz": hz, "exit": r.returncode,
            "wall_s": time.perf_counter() - t0, "injected": injector.counts.as_dict() if injector else {}}
    case.update(read_outcome(out, hz))
    if mode == "lockstep" and case.get("steps", 0) >= 5:
        case["link"] = link_check(out, bench)
    try:  # the gateway's own exit status (3 bench timeout, 4 safe state held) and its period timing
        stats = json.loads((out / "logs" / "plant.stats.json").read_text())
        case["exit"] = stats["exit_code"]
        case["timing"] = {k: stats["values"].get(k) for k in ("missed_deadlines", "period_error_max_ms")}
    except (OSError, ValueError, KeyError):
        pass
    if case.get("steps", 0) < 5:  # the graph itself failed (a node that did not start): say why
        lines = [ln for ln in (r.stderr or "").splitlines() if ln.strip()]
        case["graph_error"] = lines[-1][-200:] if lines else ""
        case["stderr"] = r.stderr[-2000:]
    return case


def _recording_bench():
    from hhbus_can_bench.bench import BenchSimulator

    class RecordingBench(BenchSimulator):
        """The bench simulator, keeping every command it applied and every state it stepped to."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.keep_states = True
            self.applied = []  # (step, driver, hst, road grade) of each command stepped on

        def _step(self, driver, hst, road_grade):
            self.applied.append((int(self.state.step), driver, hst, road_grade))
            super()._step(driver, hst, road_grade)

    return RecordingBench


def RecordingBench(*args, **kwargs):  # noqa: N802 -- the class, built where hhbus_can_bench is importable
    return _recording_bench()(*args, **kwargs)


def link_check(out: Path, bench) -> dict:
    """Lockstep: did the link carry every command and every state once and unchanged? The bench
    stepped once per step (no step twice, none missed), on the graph's commands of that step as the
    bag holds them (through the DBC's scaling), and every state the gateway published is the bench's
    state of that step (through the DBC). Independent of the code the clean run had (the checkout is
    shared and changes under a long matrix)."""
    from hhbus_bringup.bag import read_columns

    protocol = bench.protocol
    cols = read_columns(out / "bag", [PLANT, "/hhbus/driver/command", "/hhbus/hst/command"])
    steps = [k for k, *_ in bench.applied]
    problems = []
    if steps != list(range(len(steps))):
        problems.append(f"the bench stepped on steps {steps[:3]}...: not once each")
    drv, hst = cols["/hhbus/driver/command"], cols["/hhbus/hst/command"]
    last_of = lambda c: {int(k): i for i, k in enumerate(c["step"])}  # noqa: E731
    di, hi = last_of(drv), last_of(hst)
    for k, d, h, _grade in bench.applied:
        if k not in di or k not in hi:
            problems.append(f"step {k}: no command in the bag")
            break
        from hhbus_common.signals import DriverCommandSample, HstCommandSample
        bag_d = DriverCommandSample(**{f: drv[f][di[k]].item() for f in ("step", "accelerator_pedal", "brake_pedal",
                                                                         "pedal_compression")})
        bag_h = HstCommandSample(**{f: hst[f][hi[k]].item() for f in ("step", "motor_displacement_fraction",
                                                                      "pump_displacement_fraction",
                                                                      "reference_emotor_speed", "valve_mode",
                                                                      "emotor_enabled")})
        qd, qh, _g = protocol.quantise_command(bag_d, bag_h, _grade)
        if not (_same(qd, d) and _same(qh, h)):
            problems.append(f"step {k}: the bench applied another command than the graph's")
            break
    states = cols[PLANT]
    si = last_of(states)
    by_step = {int(s.step): s for s in bench.states}
    for k, i in si.items():
        q = protocol.quantise_state(by_step[k]) if k in by_step else None
        if q is None or any(not _eq(getattr(q, n), states[n][i]) for n in protocol.state_signals):
            problems.append(f"step {k}: the published state is not the bench's")
            break
    return {"exact": not problems, "steps": len(steps), "problems": problems}


def _eq(a, b) -> bool:
    return a == b or (a != a and b != b)


def _same(a, b) -> bool:
    return all(_eq(x, y) for x, y in zip(vars(a).values(), vars(b).values()))


def read_outcome(out: Path, hz: float) -> dict:
    """Safe state, timeout and the counters from the bag's /diagnostics; the states' series."""
    from hhbus_bringup.bag import read_columns, read_messages

    bag = out / "bag"
    result: dict = {}
    if not (bag / "metadata.yaml").is_file():
        result["error"] = "no bag"
        return result
    last = None
    for _topic, ts, msg in read_messages(bag, ["/diagnostics"]):
        for st in msg.status:
            if st.name != "plant_node":
                continue
            values = {kv.key: kv.value for kv in st.values}
            if any(k in values for k in COUNTERS):
                last = values
            if st.message.startswith("bench silent") and "safe_step" not in result:
                result["safe_step"] = int(values["step"])
                result["silent_ms"] = float(values["silent_ms"])
                result["safe_time"] = ts * 1e-9  # wall time in realtime
            if st.message.startswith("bench timeout") and "timeout_step" not in result:
                result["timeout_step"] = int(values["step"])
            if "reports its own safe state" in st.message and "bench_safe_step" not in result:
                result["bench_safe_step"] = int(values["step"])
    result["counters"] = {k: _number(last.get(k)) for k in COUNTERS} if last else {}
    cols = read_columns(bag, [PLANT]).get(PLANT)
    if cols is not None:
        result["steps"] = int(cols["step"].max())
        result["series"] = {name: cols[name] for name in ("step", "vehicle_speed", "distance", "energy_electric",
                                                          "pressure", "motor_displacement_fraction")}
    return result


def _number(text):
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return int(value) if value == int(value) else value


def compare(case: dict, clean: dict) -> None:
    """The result against the clean run: lockstep state by state, realtime by distance and energy."""
    a, b = case.get("series"), clean.get("series")
    if not a or not b:
        return
    if case["mode"] == "lockstep":
        by_step = {int(k): i for i, k in enumerate(a["step"])}  # a step recorded twice: its last message
        common = [(by_step[int(k)], j) for j, k in enumerate(b["step"]) if int(k) in by_step]
        ia = np.array([i for i, _ in common])
        jb = np.array([j for _, j in common])
        diff = {n: float(np.nanmax(np.abs(a[n][ia] - b[n][jb]))) if len(ia) else float("nan")
                for n in ("vehicle_speed", "pressure", "energy_electric", "motor_displacement_fraction")}
        case["max_abs_diff"] = diff
        case["equal"] = all(v == 0.0 for v in diff.values()) and len(ia) == len(b["step"])
    else:
        k = min(int(a["step"].max()), int(b["step"].max()))
        ia, jb = np.flatnonzero(a["step"] == k), np.flatnonzero(b["step"] == k)
        if len(ia) and len(jb):
            d_a, d_b = float(a["distance"][ia[-1]]), float(b["distance"][jb[-1]])
            e_a, e_b = float(a["energy_electric"][ia[-1]]), float(b["energy_electric"][jb[-1]])
            case["distance_pct"] = 100.0 * (d_a - d_b) / d_b if d_b else float("nan")
            case["energy_pct"] = 100.0 * (e_a - e_b) / e_b if e_b else float("nan")
            case["compared_at_step"] = k


def outcome_text(case: dict) -> str:
    first = case["injected"].get("first_hit_time")
    if "safe_step" in case:
        t = case["safe_time"] - first if first is not None else float("nan")
        return f"safe state {t:.2f} s after the first hit (silent {case['silent_ms']:.0f} ms)"
    if "timeout_step" in case:
        return f"bench timeout at step {case['timeout_step']} (exit {case['exit']})"
    if case.get("steps", 0) < 5:
        return f"the graph did not run: {case.get('graph_error', case.get('error', ''))}"
    bench_safe = f"; the bench's own safe state from step {case['bench_safe_step']}" if "bench_safe_step" in case else ""
    if case["mode"] == "lockstep":
        link = case.get("link", {})
        if link.get("exact"):
            return (f"every command and state crossed once, unchanged ({link['steps']} steps); "
                    + ("equal to the clean run" if case.get("equal") else "the clean run differs (other code)")
                    + bench_safe)
        if link.get("problems"):
            return f"link NOT exact: {link['problems'][0]}" + bench_safe
        if case.get("equal"):
            return "equal to the clean run, bit for bit" + bench_safe
        d = case.get("max_abs_diff", {})
        return "differs: max |dv| {:.3g} m/s, |dp| {:.3g} Pa".format(d.get("vehicle_speed", float("nan")),
                                                                    d.get("pressure", float("nan"))) + bench_safe
    if "distance_pct" in case:
        return (f"ran to the end: distance {case['distance_pct']:+.2f} %, energy {case['energy_pct']:+.2f} % "
                f"at step {case['compared_at_step']}" + bench_safe)
    return f"exit {case['exit']} {case.get('error', '')}"


def row(case: dict) -> str:
    c = case.get("counters", {})
    inj = case["injected"]
    counters = (f"{c.get('can_bad_frames', '-')}/{c.get('can_lost_frames', '-')}/{c.get('can_ignored_frames', '-')}"
                f" | {c.get('can_late_answers', '-')} | {c.get('can_resent_commands', '-')}"
                f" | {c.get('bench_bad_frames', '-')}/{c.get('bench_lost_frames', '-')}/{c.get('bench_command_timeouts', '-')}")
    hit = f"{inj.get('hit', 0)}/{inj.get('frames', 0)}" if inj else "-"
    timing = case.get("timing") or {}
    missed = timing.get("missed_deadlines")
    late_ms = timing.get("period_error_max_ms")
    machine = f"{missed} / {late_ms:.0f} ms" if case["mode"] == "realtime" and missed is not None and late_ms is not None else "-"
    return (f"| {case['mode']} | {case['fault']} | {100 * case['rate']:g} % | {hit} | {outcome_text(case)} | "
            f"{case['exit']} | {counters} | {machine} |")


HEADER = ("| mode | fault | rate | frames hit | outcome | exit | gateway bad/lost/ignored | late answers | resent | "
          "bench bad/lost/timeouts | gateway's missed deadlines / worst period error |\n"
          "| --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |")


def main() -> int:
    from hhbus_can_bench.faults import FAULTS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    ap.add_argument("--faults", default=",".join(FAULTS))
    ap.add_argument("--rates", default="0.01,0.1,1")
    ap.add_argument("--modes", default="realtime,lockstep")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--onset", type=int, default=20, help="the fault is on from this step's command on")
    ap.add_argument("--rt-rate", type=float, default=10.0)
    ap.add_argument("--rt-seconds", type=float, default=6.0)
    ap.add_argument("--ls-seconds", type=float, default=2.0)
    ap.add_argument("--json", type=Path, default=None, help="write every case (without the series) here")
    args = ap.parse_args()
    kinds = [k for k in args.faults.split(",") if k]
    rates = [float(r) for r in args.rates.split(",") if r]
    cases = []
    print(f"load average {os.getloadavg()[0]:.1f}", flush=True)
    print(HEADER, flush=True)
    with tempfile.TemporaryDirectory(prefix="hhbus-can-faults-") as tmp:
        for mode in args.modes.split(","):
            clean = run_case(None, 0.0, mode, args, Path(tmp) / f"{mode}_clean")
            compare(clean, clean)
            cases.append(clean)
            print(row(clean), flush=True)
            for kind in kinds:
                for rate in rates:
                    case = run_case(kind, rate, mode, args, Path(tmp) / f"{mode}_{kind}_{rate:g}")
                    compare(case, clean)
                    cases.append(case)
                    print(row(case), flush=True)
    print(f"\n{len(cases)} cases; load average {os.getloadavg()[0]:.1f}")
    print("\n" + HEADER)
    for case in cases:
        print(row(case))
    if args.json:
        from hhbus_common.files import write_json_atomic
        write_json_atomic(args.json, [{k: v for k, v in c.items() if k != "series"} for c in cases])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
