"""Sweeps on Dask (issue 16): a two-worker cluster equals the same runs one by one bit for bit; a
worker killed mid-sweep loses no row and doubles none; Ctrl-C then resume adds only the missing
rows; a bad spec is a named error, exit 2, nothing written."""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from hhbus_analysis import sweep as sw
from hhbus_analysis.catalogue import load_catalogue
from hhbus_plant.params import load_parameters

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("energy_kwh", "energy_fixed_kwh", "saving_pct", "component_mass_kg", "map_feasible_fraction",
           "outside_envelope_samples", "limit_samples")


def write_spec(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


SMALL = """
name: t
kernel: ideal
design: grid
settings: {dt: 0.5, mesh: [10, 10], grid: [9, 9]}
cycles: [sort1, sort2]
parameters:
  gear_ratio: [3.0, 4.0, 5.0]
  emotor_iron_loss_scale: [0.5, 1.0]
  motor: [hvm165, a6vm160]
"""


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    cat = load_catalogue()
    spec = sw.load_spec(write_spec(tmp_path_factory.mktemp("spec") / "small.yaml", SMALL), cat)
    params = load_parameters()
    runs = sw.expand(spec, sw.context_stamp(params))
    return spec, params, runs, sw.load_cycles(spec.cycles), cat


@pytest.fixture(scope="module")
def client():
    from distributed import Client
    cluster = sw.local_cluster(2)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _rows(store):
    return {k: v for k, v in store.rows.items()}


def test_two_worker_cluster_equals_one_by_one(setup, client, tmp_path):
    spec, params, runs, cycles, cat = setup
    assert len(runs) == 24 and len({r["run_id"] for r in runs}) == 24
    serial = {r["run_id"]: sw.run_one(r, params, cycles, cat) for r in runs}
    store = sw.ResultStore(tmp_path / "dask")
    outcome = sw.execute(runs, params, cycles, cat, store, client=client, progress=False)
    assert outcome.ran == 24 and outcome.failed == 0
    table = pq.read_table(tmp_path / "dask" / "results.parquet").to_pylist()
    assert len(table) == 24
    for row in table:
        expected = serial[row["run_id"]]
        assert row["status"] == "ok" and row["config_json"] == expected["config_json"]
        for key in METRICS:
            assert row[key] == expected[key], key  # bit for bit, not approximately


def test_a_killed_worker_loses_no_row_and_doubles_none(setup, client, tmp_path):
    spec, params, _runs, cycles, cat = setup
    heavy = dict(spec.__dict__, settings={"dt": 0.1, "mesh": [24, 24], "grid": [21, 21]}, cycles=["bogota_urban"],
                 parameters={"gear_ratio": [3.0, 3.5, 4.0, 4.5, 5.0], "leakage_scale": [0.5, 1.0, 1.5, 2.0]})
    spec2 = sw.SweepSpec(**heavy)
    runs = sw.expand(spec2, sw.context_stamp(params))
    cycles2 = sw.load_cycles(spec2.cycles)
    killed = []

    def kill_one(_row):
        if not killed:
            pids = client.run(os.getpid)
            address, pid = sorted(pids.items())[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(address)

    store = sw.ResultStore(tmp_path / "kill")
    outcome = sw.execute(runs, params, cycles2, cat, store, client=client, progress=False, on_row=kill_one)
    assert killed
    table = pq.read_table(tmp_path / "kill" / "results.parquet").to_pylist()
    ids = [r["run_id"] for r in table]
    assert sorted(ids) == sorted(r["run_id"] for r in runs) and len(ids) == len(set(ids)) == 20
    assert all(r["status"] == "ok" for r in table), [r["error"] for r in table if r["status"] != "ok"]
    assert outcome.ran == 20


def test_failed_run_is_a_row_with_its_error(setup, tmp_path):
    spec, params, _runs, cycles, cat = setup
    run = sw.expand(sw.SweepSpec(**dict(spec.__dict__, cycles=["sort1"], parameters={"accumulator_precharge_bar": [360.0]})),
                    sw.context_stamp(params))[0]
    row = sw.run_one(run, params, cycles, cat)
    assert row["status"] == "failed" and "precharge 360 bar" in row["error"]


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=240, **kw)


def terminal_sigint() -> None:
    """preexec_fn: SIGINT as a terminal's process has it (default action, not blocked), whatever the
    test process inherited: in the full suite the sweep (and can.logger, tests/test_can_trace.py) ran
    to its end through the Ctrl-C, and passed alone."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def sigint_state() -> str:
    """This process's SIGINT disposition, blocked signals and scheduling (for a failure's message)."""
    return (f"SIGINT {signal.getsignal(signal.SIGINT)!r}, blocked {signal.pthread_sigmask(signal.SIG_BLOCK, [])}, "
            f"scheduler {os.sched_getscheduler(0)}, affinity {sorted(os.sched_getaffinity(0))}")


def test_ctrl_c_then_resume_adds_only_the_missing_rows(tmp_path):
    spec = write_spec(tmp_path / "resume.yaml", """
name: resume
design: grid
settings: {dt: 0.2, mesh: [20, 20], grid: [17, 17]}
cycles: [sort3]
parameters:
  gear_ratio: [3.0, 3.125, 3.25, 3.375, 3.5, 3.625, 3.75, 3.875, 4.0, 4.125, 4.25, 4.375, 4.5, 4.625, 4.75,
               4.875, 5.0, 5.125, 5.25, 5.375]
  oil_viscosity_scale: [0.6, 0.8, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 2.75, 3.0]
""")  # 200 runs: Ctrl-C at the first part file leaves most of them to the resume. A run takes ~30 ms on
# one worker and the rows are written once a second, so the first part holds one row and the next ~35:
# with 60 runs (Ctrl-C after the fourth row) every run was done before the signal
    total = 200
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "hhbus_bringup.cli", "sweep", str(spec), "--out", str(out),
                             "--workers", "1", "--no-progress"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=terminal_sigint)
    results = out / "results.parquet"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if sw.read_results(out).num_rows >= 1:  # the part files appended while it runs
            break
        time.sleep(0.2)
    else:
        proc.kill()
        pytest.fail("no rows appeared")
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (stdout, stderr, sigint_state())
    first = {r["run_id"]: r for r in pq.read_table(results).to_pylist()}
    assert 1 <= len(first) < total
    r = _cli("sweep", str(spec), "--out", str(out), "--serial", "--no-progress")  # resumed in-process: same rows
    assert r.returncode == 0, r.stderr
    assert f"{len(first)} already in" in r.stdout and f"ran {total - len(first)} runs" in r.stdout
    final = pq.read_table(results).to_pylist()
    ids = [row["run_id"] for row in final]
    assert len(ids) == len(set(ids)) == total
    for row in final:  # the rows of the first run are kept as they were
        if row["run_id"] in first:
            assert row["energy_kwh"] == first[row["run_id"]]["energy_kwh"]
            assert row["wall_s"] == first[row["run_id"]]["wall_s"]


@pytest.mark.parametrize("body,message", [
    ("parameters:\n  warp_factor: [1, 2]\n", "unknown parameter 'warp_factor'"),
    ("parameters:\n  gear_ratio: [4.0, 12.0]\n", "= 12 is out of range for gear_ratio"),
    ("parameters:\n  gear_ratio: []\n", "empty grid"),
])
def test_bad_spec_is_a_named_error_exit_2_nothing_written(tmp_path, body, message):
    spec = write_spec(tmp_path / "bad.yaml", "name: bad\ndesign: grid\ncycles: [sort1]\n" + body)
    out = tmp_path / "out"
    r = _cli("sweep", str(spec), "--out", str(out), "--serial")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("hhbus: error:") and "bad.yaml" in r.stderr and message in r.stderr
    assert not out.exists()


def test_latin_hypercube_and_one_at_a_time_designs(tmp_path):
    lhs = sw.load_spec(write_spec(tmp_path / "lhs.yaml", """
design: latin_hypercube
samples: 8
seed: 3
parameters: {gear_ratio: [3.0, 5.0], passenger_load_kg: [0.0, 2000.0]}
"""))
    points = sw.design_points(lhs)
    assert len(points) == 8 and points == sw.design_points(lhs)  # seeded: reproducible
    gears = sorted(p["gear_ratio"] for p in points)
    assert all(3.0 + i * 0.25 <= g <= 3.0 + (i + 1) * 0.25 for i, g in enumerate(gears))  # one per stratum
    oat = sw.load_spec(ROOT / "maps" / "studies" / "sensitivity.yaml")
    assert sw.design_points(oat)[0] == {} and len(sw.design_points(oat)) == 11
    with pytest.raises(sw.SweepSpecError, match="strategy.*closed_loop only"):
        sw.load_spec(write_spec(tmp_path / "k.yaml", "parameters: {strategy: [fuzzy]}\n"))


def test_closed_loop_kernel_on_a_short_cycle(tmp_path):
    csv = tmp_path / "hop.csv"
    csv.write_text("time_s,speed_kmh\n0,0\n8,25\n14,25\n20,0\n")
    spec = sw.load_spec(write_spec(tmp_path / "cl.yaml", f"""
kernel: closed_loop
design: grid
settings: {{dt: 0.05, mesh: [12, 12], grid: [11, 11]}}
cycles: [{csv}]
parameters:
  strategy: [fixed, fuzzy, fuzzy+regen]
  plant_model: [quasi_static]
"""))
    params, cat = load_parameters(), load_catalogue()
    runs = sw.expand(spec, sw.context_stamp(params))
    store = sw.ResultStore(tmp_path / "out")
    outcome = sw.execute(runs, params, sw.load_cycles(spec.cycles), cat, store, progress=False)
    assert outcome.ran == 3 and outcome.failed == 0, [r["error"] for r in store.rows.values()]
    rows = {r["p_strategy"]: r for r in store.rows.values()}
    assert rows["fixed"]["saving_pct"] == 0.0 and rows["fixed"]["energy_kwh"] > 0.0
    assert math.isfinite(rows["fuzzy"]["energy_kwh"]) and rows["fuzzy"]["energy_fixed_kwh"] == rows["fixed"]["energy_kwh"]
    assert 0.0 <= rows["fuzzy"]["speed_error_pct"] < 50.0
    assert math.isfinite(rows["fuzzy+regen"]["energy_kwh"]) and rows["fuzzy+regen"]["energy_kwh"] != rows["fuzzy"]["energy_kwh"]
    assert {r["plant_model"] for r in rows.values()} == {"quasi_static"}


def test_bands_and_tornado_of_a_one_at_a_time_study(tmp_path):
    spec = sw.load_spec(write_spec(tmp_path / "oat.yaml", """
design: one_at_a_time
settings: {dt: 0.5, mesh: [10, 10], grid: [9, 9]}
cycles: [sort1]
parameters: {gear_ratio: [3.0, 5.0], leakage_scale: [2.0]}
"""))
    params, cat = load_parameters(), load_catalogue()
    runs = sw.expand(spec, sw.context_stamp(params))
    rows = [sw.run_one(r, params, sw.load_cycles(spec.cycles), cat) for r in runs]
    band = sw.saving_bands(rows, spec)["sort1"]
    savings = sorted(r["saving_pct"] for r in rows)
    assert band["runs"] == 4 and band["min_pct"] == savings[0] and band["max_pct"] == savings[-1]
    assert band["min_pct"] <= band["nominal_pct"] <= band["max_pct"]
    nominal = next(r for r in rows if json.loads(r["config_json"])["changes"] == {})
    assert band["nominal_pct"] == nominal["saving_pct"]
    md = sw.sensitivity_markdown(rows, spec)
    assert "| sort1 |" in md and "gear_ratio 3 |" in md and f"{band['nominal_pct']:.1f} %" in md
    (path,) = sw.plot_tornado(rows, spec, tmp_path / "fig")
    assert path.name == "tornado.png" and path.stat().st_size > 1000


def test_store_appends_parts_and_reads_one_row_per_run(tmp_path):
    """Each flush is one new part file (nothing rewritten); a crash between the compact file's rename
    and the parts' deletion (both on disk) reads back one row per run; resume skips them."""
    store = sw.ResultStore(tmp_path)
    store.add({"run_id": "a", "status": "ok", "error": None, "energy_kwh": 1.0})
    first = store.flush()
    store.add({"run_id": "b", "status": "failed", "error": "boom", "p_gear_ratio": 3.0})
    store.add({"run_id": "a", "status": "ok", "error": None, "energy_kwh": 9.0})  # a run already stored
    second = store.flush()
    assert first != second and first.stat().st_size > 0 and len(list(store.parts.glob("part-*.parquet"))) == 2
    before = first.read_bytes()
    rows = sw.read_results(tmp_path).to_pylist()
    assert [r["run_id"] for r in rows] == ["a", "b"] and rows[0]["energy_kwh"] == 1.0 and rows[1]["error"] == "boom"
    assert first.read_bytes() == before  # appended, not rewritten
    import shutil
    saved = tmp_path / "saved"
    shutil.copytree(store.parts, saved)
    store.compact()
    assert not list(store.parts.glob("part-*.parquet")) and pq.read_table(store.path).num_rows == 2
    for part in saved.iterdir():  # the crash: the parts survived the compaction
        shutil.copy(part, store.parts / part.name)
    assert sw.pq_rows_on_disk(tmp_path) == 4
    again = sw.ResultStore(tmp_path)
    assert sorted(again.rows) == ["a", "b"] and again.rows["a"]["energy_kwh"] == 1.0
    assert sw.read_results(tmp_path).num_rows == 2
    again.compact()
    assert sw.pq_rows_on_disk(tmp_path) == 2


def test_a_worker_with_other_model_code_is_refused(setup, client, tmp_path):
    spec, params, runs, cycles, cat = setup
    stamp = dict(runs[0]["stamp"], code_hash="0" * 24)  # the runs of a client whose model code differs
    other = [dict(r, stamp=stamp) for r in runs[:2]]
    store = sw.ResultStore(tmp_path / "other")
    with pytest.raises(sw.CodeMismatchError, match=r"dask worker\(s\) tcp://127\.0\.0\.1:\d+ \(code hash [0-9a-f]{24}\)"
                       r".*run other model code than the sweep's runs \(0{24}"):
        sw.execute(other, params, cycles, cat, store, client=client, progress=False)
    assert not store.rows and sw.read_results(tmp_path / "other").num_rows == 0
    # a worker that joined after that check refuses each run itself, and no failed row is kept
    future = client.submit(sw.run_one, other[0], params, cycles, cat, pure=False)
    with pytest.raises(sw.CodeMismatchError, match=r"dask worker tcp://127\.0\.0\.1:\d+ runs other model code"):
        future.result()
    sw.check_code(runs[0])  # the sweep's own runs pass


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_killed_scheduler_is_a_resumed_sweep_nothing_lost_or_doubled(tmp_path):
    """`dask scheduler` and `dask worker` started by hand, the sweep through --scheduler; the
    scheduler SIGKILLed once rows are stored: the command ends with one error line (exit 2), the rows
    that arrived kept; the rerun (here in-process) adds only the missing ones, each run once."""
    spec = write_spec(tmp_path / "sched.yaml", """
name: sched
design: grid
settings: {dt: 0.2, mesh: [20, 20], grid: [17, 17]}
cycles: [sort3]
parameters:
  gear_ratio: [3.0, 3.25, 3.5, 3.75, 4.0, 4.25, 4.5, 4.75, 5.0, 5.25]
  oil_viscosity_scale: [0.6, 1.0, 1.5, 2.0, 2.5, 3.0]
""")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--no-dashboard"], **quiet)
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                               "--host", "127.0.0.1", "--no-dashboard"], **quiet)
    out = tmp_path / "out"
    try:
        proc = subprocess.Popen([sys.executable, "-m", "hhbus_bringup.cli", "sweep", str(spec), "--out", str(out),
                                 "--scheduler", address, "--no-progress"], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if sw.read_results(out).num_rows >= 4:
                break
            time.sleep(0.1)
        else:
            proc.kill()
            pytest.fail(f"no rows appeared: {proc.communicate()}")
        scheduler.kill()
        stdout, stderr = proc.communicate(timeout=90)
    finally:
        for p in (scheduler, worker):
            p.kill()
            p.wait()
    assert proc.returncode == 2, (stdout, stderr)
    error = [line for line in stderr.splitlines() if line.startswith("hhbus: error:")]
    assert error and "scheduler" in error[0] and "lost mid-sweep" in error[0] and "rerun to resume" in error[0], stderr
    assert stderr.strip().endswith(error[0]), stderr  # the last line (distributed logs its reconnect attempts before it)
    first = {r["run_id"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}  # compacted on the way out
    assert 4 <= len(first) < 60
    r = _cli("sweep", str(spec), "--out", str(out), "--serial", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert f"{len(first)} already in" in r.stdout and f"ran {60 - len(first)} runs" in r.stdout
    final = pq.read_table(out / "results.parquet").to_pylist()
    ids = [row["run_id"] for row in final]
    assert len(ids) == len(set(ids)) == 60 and sw.pq_rows_on_disk(out) == 60
    for row in final:
        if row["run_id"] in first:
            assert row["wall_s"] == first[row["run_id"]]["wall_s"]


def test_a_worker_from_a_checkout_with_other_model_code_is_refused(setup, tmp_path):
    """A second `dask worker` started from another environment whose hhbus_plant differs by one
    statement of the vehicle model joins the local cluster: the sweep is refused before any run,
    naming that worker, and nothing is stored."""
    import shutil
    from distributed import Client

    spec, params, runs, cycles, cat = setup
    import hhbus_plant
    other = tmp_path / "other_checkout"
    shutil.copytree(Path(hhbus_plant.__file__).resolve().parent, other / "hhbus_plant",
                    ignore=shutil.ignore_patterns("__pycache__"))
    vehicle = other / "hhbus_plant" / "vehicle.py"
    vehicle.write_text(vehicle.read_text() + "\nOTHER_MODEL_CONSTANT = 1.0\n")  # a statement: other model code
    cluster = sw.local_cluster(1)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(other), os.environ.get("PYTHONPATH", "")]))
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", cluster.scheduler_address,
                               "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard", "--name", "other"], env=env, cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    client = Client(cluster)
    try:
        client.wait_for_workers(2, timeout=60)
        hashes = client.run(sw.local_code_hash)
        assert len(set(hashes.values())) == 2 and sw.local_code_hash() in hashes.values()
        (bad,) = [a for a, h in hashes.items() if h != sw.local_code_hash()]
        store = sw.ResultStore(tmp_path / "out")
        with pytest.raises(sw.CodeMismatchError, match=rf"dask worker\(s\) {bad} \(code hash {hashes[bad]}\) run "
                                                      rf"other model code.*refused"):
            sw.execute(runs[:3], params, cycles, cat, store, client=client, progress=False)
        assert not store.rows and sw.read_results(tmp_path / "out").num_rows == 0
    finally:
        client.close()
        worker.kill()
        worker.wait()
        cluster.close()
