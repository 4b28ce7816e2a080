"""The report's bag reading and drawing (issue 15): the columnar reading equals the message-by-message
reading it replaced (kept here as the oracle), the summary is the same, and the thinned lines draw the
figure the whole lines draw."""
from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest

pytest.importorskip("rosbags")

from hhbus_bringup.bag import BagWriter, read_columns, read_messages, typestore
from hhbus_bringup.inprocess_bag import TOPIC_TYPES, write_run_bag
from hhbus_bringup.report import TOPICS, aligned, bag_summary, drawn, last_of_each_step, load_bag_series


def oracle_load_bag_series(path):
    """load_bag_series as it was (commit 25ce698): every message deserialised by rosbags, one dict by step."""
    by_step = {key: {} for key, _ in TOPICS.values()}
    for topic, _, msg in read_messages(path, topics=list(TOPICS)):
        key, _ = TOPICS[topic]
        by_step[key][int(msg.step)] = msg
    out = {}
    for topic, (key, sample_type) in TOPICS.items():
        messages = [by_step[key][k] for k in sorted(by_step[key])]
        out[key] = {f.name: np.array([getattr(m, f.name) for m in messages]) for f in fields(sample_type)}
    return out


def oracle_aligned(data, key, name, steps):
    source_steps = data[key]["step"]
    values = data[key][name].astype(float)
    index = {int(s): i for i, s in enumerate(source_steps)}
    return np.array([values[index[s]] if s in index else math.nan for s in steps])


def assert_same_series(new, old):
    assert new.keys() == old.keys()
    for key in old:
        assert new[key].keys() == old[key].keys(), key
        for name in old[key]:
            a, b = new[key][name], old[key][name]
            assert a.dtype == b.dtype, (key, name, a.dtype, b.dtype)
            np.testing.assert_array_equal(a, b, err_msg=f"{key}.{name}")


def same_summary(a: dict, b: dict) -> bool:
    def norm(v):
        return "nan" if isinstance(v, float) and math.isnan(v) else v
    return {k: norm(v) for k, v in a.items()} == {k: norm(v) for k, v in b.items()}


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    """30 s of SORT 1 with regeneration, in-process, written as a bag (the graph's topics and bytes)."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = load_cycle("sort1", dt=0.01)
    n = 3000
    cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                    grade=cycle.grade[:n])
    strategy = make_strategy("fuzzy", params, 0.01, regeneration=True)
    result = run_closed_loop(cycle, "fuzzy", params, 0.01, strategy=strategy)
    bag = tmp_path_factory.mktemp("run") / "bag"
    write_run_bag(result, bag)
    return result, bag


def test_columnar_reading_equals_the_message_reading(run_bag):
    _result, bag = run_bag
    new, old = load_bag_series(bag), oracle_load_bag_series(bag)
    assert_same_series(new, old)
    assert same_summary(bag_summary(new, cycle="sort1", strategy="fuzzy", mode="lockstep", rate_hz=100.0),
                        bag_summary(old, cycle="sort1", strategy="fuzzy", mode="lockstep", rate_hz=100.0))
    steps = new["state"]["step"]
    for key, name, at in (("hst", "reference_emotor_speed", steps - 1), ("reference", "reference_speed", steps),
                          ("driver", "brake_pedal", steps - 1)):
        np.testing.assert_array_equal(aligned(new, key, name, at), oracle_aligned(old, key, name, at))


def _message_bytes(store, msgtype, values: dict, stamp_ns: int, frame_id: str = "") -> bytes:
    types = store.types
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=frame_id)
    return bytes(store.serialize_cdr(types[msgtype](header=header, **values), msgtype))


def _hst(step, dm, mode=0, enabled=True):
    return {"step": step, "motor_displacement_fraction": dm, "pump_displacement_fraction": 1.0,
            "reference_emotor_speed": math.nan if step % 7 == 0 else 100.0 + step, "valve_mode": mode,
            "emotor_enabled": enabled}


@pytest.mark.parametrize("frame_id, compression", [("", "none"), ("bench", "none"), ("", "zstd"),
                                                    ("bench", "lz4")])
def test_a_replayed_step_and_a_frame_id_read_as_the_oracle_does(run_bag, tmp_path, frame_id, compression):
    """Steps recorded twice keep their last message; a bag of the recorder's layout is read through
    the MCAP's indexes (chunks compressed or not), a topic with a message of another layout (a
    frame_id) through rosbags (message by message); both equal the oracle."""
    from hhbus_bringup.bag import _indexed_columns

    result, _bag = run_bag
    store = typestore()
    bag = tmp_path / "bag"
    writer = BagWriter(bag, TOPIC_TYPES, chunk_bytes=2048, compression=compression)
    state_codec = result.states[:40]
    try:
        for k, state in enumerate(state_codec):
            values = {f.name: getattr(state, f.name) for f in fields(state)}
            writer.write("/hhbus/plant/state", k * 10**7,
                         _message_bytes(store, TOPIC_TYPES["/hhbus/plant/state"], values, k * 10**7))
        # the hst commands with a frame_id on one message: that topic is read message by message
        for k in range(30):
            writer.write("/hhbus/hst/command", k * 10**7, _message_bytes(
                store, TOPIC_TYPES["/hhbus/hst/command"], _hst(k, 0.5 + k / 100, k % 3, k % 2 == 0), k * 10**7,
                frame_id=frame_id if k == 11 else ""))
        # a replay of steps 5..9 of the states, later in the bag, with other values: they win
        for k in range(5, 10):
            values = {f.name: getattr(state_codec[k], f.name) for f in fields(state_codec[k])}
            values["vehicle_speed"] = -1.0 - k
            writer.write("/hhbus/plant/state", (100 + k) * 10**7,
                         _message_bytes(store, TOPIC_TYPES["/hhbus/plant/state"], values, (100 + k) * 10**7))
    finally:
        writer.close()
    indexed = _indexed_columns(bag / "bag.mcap", set(TOPICS), store)
    assert indexed["/hhbus/plant/state"] is not None and "/hhbus/driver/command" not in indexed
    assert (indexed["/hhbus/hst/command"] is None) == bool(frame_id)  # mixed lengths: through rosbags
    new, old = load_bag_series(bag), oracle_load_bag_series(bag)
    assert_same_series(new, old)
    assert list(new["state"]["vehicle_speed"][5:10]) == [-6.0, -7.0, -8.0, -9.0, -10.0]
    assert len(new["driver"]["step"]) == 0 and new["driver"]["step"].dtype == np.float64  # no message: empty
    assert same_summary(bag_summary(new), bag_summary(old))
    columns = read_columns(bag, ["/hhbus/hst/command"])["/hhbus/hst/command"]
    assert columns["valve_mode"].dtype == np.int64 and columns["emotor_enabled"].dtype == np.bool_


def test_last_of_each_step_is_a_dict_by_step_sorted():
    rng = np.random.default_rng(3)
    steps = rng.integers(0, 50, 400)
    by_step = {}
    for i, s in enumerate(steps):
        by_step[int(s)] = i
    assert list(last_of_each_step(steps)) == [by_step[s] for s in sorted(by_step)]


def test_drawn_keeps_each_buckets_first_last_extremes_and_gaps():
    rng = np.random.default_rng(1)
    n, buckets = 82_071, 2_200
    t = np.arange(n) * 0.01
    y = np.cumsum(rng.normal(size=n))
    y[[17, 18, 40_000, n - 3]] = math.nan
    x_kept, y_kept = drawn(t, y, buckets)
    assert len(x_kept) < 5 * buckets
    kept = np.rint(x_kept / 0.01).astype(int)
    assert kept[0] == 0 and kept[-1] == n - 1 and np.all(np.diff(kept) > 0)
    np.testing.assert_array_equal(y_kept, y[kept])
    for gap in (17, 18, 40_000, n - 3):
        assert {gap - 1, gap, gap + 1} <= set(kept)
    size = -(-n // buckets)
    for start in range(0, n, size):
        block = y[start:start + size]
        inside = (kept >= start) & (kept < start + size)
        assert np.nanmin(block) == np.nanmin(y[kept[inside]]) and np.nanmax(block) == np.nanmax(y[kept[inside]])
    short = np.arange(100.0)
    assert drawn(short, short, buckets)[1] is not None and len(drawn(short, short, buckets)[1]) == 100


def test_thinned_line_draws_the_whole_lines_figure(tmp_path):
    """The same line drawn whole and through drawn()'s points, at the report's size and
    resolution: the pixels that differ by more than a quarter are fewer than 0.5 %."""
    from hhbus_common.figures import pyplot

    plt = pyplot()
    rng = np.random.default_rng(2)
    n = 82_071
    t = np.arange(n) * 0.01
    y = np.cumsum(rng.normal(size=n)) + 20 * np.sin(t / 30)
    images = []
    for thin in (False, True):
        fig, ax = plt.subplots(figsize=(10, 3.5))
        ax.plot(*(drawn(t, y, 2 * 1100) if thin else (t, y)), lw=0.8)
        fig.tight_layout()
        path = tmp_path / f"line_{thin}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        images.append(plt.imread(path))
    differ = np.abs(images[0] - images[1]).max(axis=2) > 0.25
    assert differ.mean() < 0.005


def test_column_sink_grows_past_a_short_count_and_orders_by_time_then_position():
    """The reader's column store: a count the summary gave too small is grown into, and rows out of
    time order come back in (log time, file position) order, as rosbags orders them."""
    from hhbus_bringup.bag import _ColumnSink

    layout = np.dtype({"names": ["__encapsulation", "x", "flag", "n"], "formats": ["u1", "<f4", "?", "<u8"],
                       "offsets": [1, 4, 8, 12], "itemsize": 20})
    rng = np.random.default_rng(0)
    sink = _ColumnSink(layout, 3)
    stamps_all, positions_all, rows_all = [], [], []
    for batch in range(5):
        k = 7
        stamps = rng.integers(0, 20, k).astype(np.uint64)
        positions = (batch << 32) + np.arange(k, dtype=np.int64)
        rows = np.zeros(k, dtype=layout)
        rows["x"], rows["flag"], rows["n"] = rng.normal(size=k), rng.random(k) < 0.5, rng.integers(0, 99, k)
        sink.add(stamps, positions, rows)
        stamps_all.append(stamps), positions_all.append(positions), rows_all.append(rows)
    out = sink.finish()
    rows = np.concatenate(rows_all)
    order = np.lexsort((np.concatenate(positions_all), np.concatenate(stamps_all)))
    np.testing.assert_array_equal(out["x"], rows["x"][order].astype(np.float64))
    np.testing.assert_array_equal(out["flag"], rows["flag"][order])
    np.testing.assert_array_equal(out["n"], rows["n"][order].astype(np.int64))
    assert out["x"].dtype == np.float64 and out["n"].dtype == np.int64 and out["flag"].dtype == np.bool_
