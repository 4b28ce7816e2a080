"""``./hhbus export`` (issue 28, exports): a bag's topics as MF4, Parquet and CSV channels with units,
read back by readers we did not write (asammdf, pyarrow) and compared with the bag's own columns."""
from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("asammdf")

from hhbus_bringup.bag import BagWriter, read_columns, typestore
from hhbus_bringup.export import export, message_units
from hhbus_bringup.inprocess_bag import write_run_bag

ROOT = Path(__file__).resolve().parents[1]
STATE = "/hhbus/plant/state"


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    """5 s of SORT 1, in-process, written as a bag with the graph's topics, plus /clock and /diagnostics."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = load_cycle("sort1", dt=0.01)
    n = 500
    cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                    grade=cycle.grade[:n])
    result = run_closed_loop(cycle, "fuzzy", params, 0.01)
    run_dir = tmp_path_factory.mktemp("run")
    write_run_bag(result, run_dir / "bag")
    return run_dir


@pytest.fixture(scope="module")
def diag_bag(tmp_path_factory):
    """/clock and /diagnostics only, as the graph's nodes write them (nested messages)."""
    store = typestore()
    t = store.types
    path = tmp_path_factory.mktemp("diag") / "bag"
    writer = BagWriter(path, {"/clock": "rosgraph_msgs/msg/Clock", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"})
    for k in range(3):
        ns = k * 10_000_000
        stamp = t["builtin_interfaces/msg/Time"](sec=0, nanosec=ns)
        clock = t["rosgraph_msgs/msg/Clock"](clock=stamp)
        writer.write("/clock", ns, bytes(store.serialize_cdr(clock, "rosgraph_msgs/msg/Clock")))
        values = [t["diagnostic_msgs/msg/KeyValue"](key="silent_ms", value=str(1.5 * k)),
                  t["diagnostic_msgs/msg/KeyValue"](key="safe_state", value="True" if k == 2 else "False"),
                  t["diagnostic_msgs/msg/KeyValue"](key="note", value="text is no channel")]
        status = t["diagnostic_msgs/msg/DiagnosticStatus"](level=k % 3, name="plant_node", message="m",
                                                           hardware_id="", values=values)
        header = t["std_msgs/msg/Header"](stamp=stamp, frame_id="")
        array = t["diagnostic_msgs/msg/DiagnosticArray"](header=header, status=[status])
        writer.write("/diagnostics", ns, bytes(store.serialize_cdr(array, "diagnostic_msgs/msg/DiagnosticArray")))
    writer.close()
    return path


def test_units_come_from_the_message_definitions():
    units = message_units()["hhbus_msgs/msg/PlantState"]
    assert units["vehicle_speed"] == "m/s"
    assert units["pressure"] == "Pa"
    assert units["motor_flow"] == "m^3/s"
    assert units["tractive_torque"] == "N*m"
    assert units["motor_displacement_fraction"] == "1"
    assert units["step"] == "" and units["limit_violations"] == "" and units["valve_mode"] == ""
    assert message_units()["hhbus_msgs/msg/HstCommand"]["reference_emotor_speed"] == "rad/s"


def test_mf4_reads_back_in_asammdf_with_the_bags_values_and_units(run_bag, tmp_path):
    from asammdf import MDF

    target, tables = export(run_bag, "mf4", tmp_path / "run.mf4")
    columns = read_columns(run_bag / "bag", [t.topic for t in tables])
    units = message_units()
    with MDF(target) as mdf:
        groups = {g.channel_group.acq_name: i for i, g in enumerate(mdf.groups)}
        assert set(groups) == set(columns) == {"/hhbus/plant/state", "/hhbus/cycle/reference",
                                                "/hhbus/driver/command", "/hhbus/hst/command"}
        for table in tables:
            field_units = units[table.msgtype]
            for name, values in columns[table.topic].items():
                sig = mdf.get(name, group=groups[table.topic])
                assert sig.unit == field_units[name], (table.topic, name)
                np.testing.assert_array_equal(sig.samples, values.astype(sig.samples.dtype), err_msg=name)
                np.testing.assert_array_equal(sig.timestamps, table.timestamps)
        speed = mdf.get("vehicle_speed", group=groups[STATE])
        assert speed.unit == "m/s" and len(speed.samples) == 501 and speed.samples.max() > 1.0
        assert speed.timestamps[100] == pytest.approx(1.0)


def test_parquet_and_csv_read_back_in_pyarrow(run_bag, tmp_path):
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    target, _tables = export(run_bag, "parquet", tmp_path / "pq", topics=[STATE])
    assert sorted(p.name for p in target.iterdir()) == ["hhbus.plant.state.parquet"]
    table = pq.read_table(target / "hhbus.plant.state.parquet")
    cols = read_columns(run_bag / "bag", [STATE])[STATE]
    assert table.schema.metadata[b"topic"] == STATE.encode()
    assert table.schema.field("pressure").metadata[b"unit"] == b"Pa"
    assert table.schema.field("timestamp").metadata[b"unit"] == b"s"
    for name, values in cols.items():
        np.testing.assert_array_equal(table.column(name).to_numpy(), values, err_msg=name)

    target, _tables = export(run_bag, "csv", tmp_path / "csv")
    assert len(list(target.glob("*.csv"))) == 4
    csv = pcsv.read_csv(target / "hhbus.plant.state.csv")
    assert "vehicle_speed [m/s]" in csv.column_names and "step" in csv.column_names
    np.testing.assert_array_equal(csv.column("vehicle_speed [m/s]").to_numpy(), cols["vehicle_speed"])
    np.testing.assert_array_equal(csv.column("energy_electric [J]").to_numpy(), cols["energy_electric"])


def test_nested_topics_become_channels(diag_bag, tmp_path):
    import pyarrow.parquet as pq

    target, tables = export(diag_bag, "parquet", tmp_path / "pq")
    diag = pq.read_table(target / "diagnostics.parquet")
    assert diag.column("plant_node.silent_ms").to_pylist() == [0.0, 1.5, 3.0]
    assert diag.schema.field("plant_node.silent_ms").metadata[b"unit"] == b"ms"
    assert diag.column("plant_node.safe_state").to_pylist() == [0.0, 0.0, 1.0]
    assert diag.column("plant_node.level").to_pylist() == [0.0, 1.0, 2.0]
    assert "plant_node.note" not in diag.column_names
    clock = pq.read_table(target / "clock.parquet")
    assert clock.column("clock").to_pylist() == [0.0, 0.01, 0.02]


def _cli(*args):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "export", *map(str, args)],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)


def test_bad_input_is_one_line_and_nothing_is_half_written(run_bag, tmp_path):
    not_a_bag = tmp_path / "empty"
    not_a_bag.mkdir()
    r = _cli(not_a_bag, "--format", "mf4")
    assert r.returncode == 2 and r.stderr.startswith("hhbus: error: ") and r.stderr.count("\n") == 1, r.stderr
    r = _cli(run_bag, "--format", "csv", "--topics", "/nope", "--out", tmp_path / "x")
    assert r.returncode == 2 and "/nope" in r.stderr and not (tmp_path / "x").exists()
    # an .mf4 target that is a directory: refused after writing, the directory untouched, no temporary left
    (tmp_path / "d.mf4").mkdir()
    (tmp_path / "d.mf4" / "keep").write_text("x")
    r = _cli(run_bag, "--format", "mf4", "--out", tmp_path / "d.mf4")
    assert r.returncode == 2 and "is a directory" in r.stderr, r.stderr
    assert (tmp_path / "d.mf4" / "keep").read_text() == "x"
    # a truncated bag: an error, nothing written
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_bytes((run_bag / "bag" / "metadata.yaml").read_bytes())
    data = (run_bag / "bag" / "bag.mcap").read_bytes()
    (broken / "bag.mcap").write_bytes(data[: len(data) // 2])
    r = _cli(broken, "--format", "parquet", "--out", tmp_path / "from_broken")
    assert r.returncode == 2 and r.stderr.startswith("hhbus: error: "), r.stderr
    assert not (tmp_path / "from_broken").exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
