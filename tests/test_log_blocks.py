"""Rows handed over a block at a time (``record_block``): the same recording, the same MCAP messages
(channels, log times, sequence numbers, payloads) and the same chunk boundaries as one ``record()``
per row; blocks that straddle a chunk boundary, blocks of one row, empty blocks; the publish time of
a block; the crash bounds with blocks."""

from __future__ import annotations

import json
import shutil
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from conftest import sigkill_logging_child
from twin.io.log import McapRecorder, read_log, read_recording, recover
from twin.io.log.reader import chunk_records, decompress
from twin.sim.rows import BASE_CHANNELS
from twin.core.recording import MemoryRecorder, record_block

ROOT = Path(__file__).resolve().parents[1]
CHANNELS = list(BASE_CHANNELS) + ["ctrl.k_p1", "ctrl.k_p2", "ctrl.dhat_p", "link.rtt_s", "odd name!"]
#: Block sizes of the file tests, for 2500 rows and chunks of 700 steps: single rows, a block that
#: ends exactly on the boundary (700), ones that straddle one (698..1701 spans 700 and 1400), one
#: longer than a whole chunk, empty blocks.
SIZES = [1, 1, 0, 696, 2, 1003, 1, 0, 5, 790, 1]


def make_rows(n: int, seed: int = 1) -> np.ndarray:
    """Rows with awkward values (NaN with a payload, inf, -0.0, a subnormal) and NaN angles."""
    rng = np.random.default_rng(seed)
    rows = rng.standard_normal((n, len(CHANNELS)))
    rows[:, 0] = np.arange(n) * 1e-3
    rows[3:9, 1] = np.nan
    rows[10, 2] = np.inf
    rows[11, 3] = -0.0
    rows[12, 4] = 5e-324
    rows[13, 5] = np.frombuffer(np.uint64(0x7FF8DEADBEEF0001).tobytes(), dtype=np.float64)[0]
    return rows


def blocks(rows: np.ndarray, sizes) -> list[np.ndarray]:
    """``rows`` cut into consecutive blocks of ``sizes`` (the rest as one last block)."""
    out, i = [], 0
    for k in sizes:
        out.append(rows[i:i + k])
        i += k
    if i < len(rows):
        out.append(rows[i:])
    assert sum(len(b) for b in out) == len(rows)
    return out


EVENTS = {0: ("info", "start"), 700: ("warning", "at a boundary"), 1500: ("error", "in a block")}


def write(path, rows, sizes=None, **kw):
    """Record ``rows`` per row (``sizes`` None) or in blocks of ``sizes``; events before the same rows."""
    rec = McapRecorder(path, model_xml="<mujoco/>", **kw)
    rec.begin(CHANNELS, {"scenario": "blocks", "control_rate_hz": 1000.0})
    if sizes is None:
        for i, row in enumerate(rows):
            if i in EVENTS:
                rec.event(row[0], *EVENTS[i])
            rec.record(row)
    else:
        i = 0
        for block in blocks(rows, sizes):
            for j in EVENTS:   # an event due within a block is given before the block
                if i <= j < i + len(block):
                    rec.event(rows[j, 0], *EVENTS[j])
            rec.record_block(block)
            i += len(block)
    rec.end({"ok": True})


def messages(path) -> list[tuple]:
    """Every message as (topic, sequence, log time, payload), in a canonical order; and the publish
    times of the row topics by sequence."""
    out, pub = [], {}
    with open(path, "rb") as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=False):
            out.append((channel.topic, m.sequence, m.log_time, bytes(m.data)))
            if channel.topic == "/aero/state":
                pub[m.sequence] = m.publish_time
    return sorted(out), pub


def steps_per_chunk(path) -> list[int]:
    """Row steps (``/aero/state`` messages) in each chunk, in file order."""
    out = []
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        state = next(cid for cid, ch in summary.channels.items() if ch.topic == "/aero/state")
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(ci.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            out.append(sum(1 for r in chunk_records(decompress(chunk))
                           if isinstance(r, Message) and r.channel_id == state))
    return out


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.fixture(scope="module")
def row_file(tmp_path_factory):
    rows = make_rows(2500)
    path = tmp_path_factory.mktemp("rows") / "rows.mcap"
    write(path, rows, chunk_steps=700, flush_interval_s=1e6)   # chunks closed by the cap only
    return path, rows


@pytest.mark.parametrize("sizes", [SIZES, [1] * 2500, [2500], [699, 2, 699, 700]],
                         ids=["mixed", "single-rows", "one-block", "straddling"])
@pytest.mark.parametrize("in_loop", [True, False], ids=["writes-in-loop", "writer-thread"])
def test_blocks_give_the_same_messages_and_chunks_as_rows(row_file, tmp_path, sizes, in_loop):
    by_row, rows = row_file
    by_block = tmp_path / "blocks.mcap"
    write(by_block, rows, sizes, chunk_steps=700, flush_interval_s=1e6, writes_in_loop=in_loop)
    a, b = read_log(by_row), read_log(by_block)
    assert b.recording.channels == a.recording.channels == CHANNELS
    assert np.array_equal(bits(b.recording.data), bits(rows))
    assert b.recording.events == a.recording.events
    assert b.end["steps"] == len(rows) and b.recording.meta["summary"] == {"ok": True}
    msgs_a, _ = messages(by_row)
    msgs_b, pub_b = messages(by_block)
    assert msgs_b == msgs_a       # every message of every topic: sequence, log time and payload
    assert steps_per_chunk(by_block) == steps_per_chunk(by_row) == [700, 700, 700, 400]
    # publish time: one per block (its arrival), the same for each of its rows, never decreasing
    starts = np.cumsum([0] + [len(x) for x in blocks(rows, sizes)])
    for lo, hi in zip(starts[:-1], starts[1:]):
        assert len({pub_b[s] for s in range(lo, hi)}) <= 1
    assert all(pub_b[s] <= pub_b[s + 1] for s in range(len(rows) - 1))


def test_a_block_is_copied_so_the_caller_may_reuse_its_array(tmp_path):
    rows = make_rows(300)
    path = tmp_path / "reuse.mcap"
    rec = McapRecorder(path, writes_in_loop=True)
    rec.begin(CHANNELS, {})
    scratch = np.empty((50, len(CHANNELS)))
    for i in range(0, 300, 50):
        scratch[:] = rows[i:i + 50]
        rec.record_block(scratch)
    scratch[:] = np.nan
    rec.end()
    assert np.array_equal(bits(read_recording(path).data), bits(rows))


def test_a_block_of_the_wrong_shape_is_refused(tmp_path):
    rec = McapRecorder(tmp_path / "bad.mcap")
    rec.begin(CHANNELS, {})
    try:
        for bad in (np.zeros(len(CHANNELS)), np.zeros((3, len(CHANNELS) - 1))):
            with pytest.raises(ValueError, match="shape"):
                rec.record_block(bad)
    finally:
        rec.end()
    mem = MemoryRecorder()
    mem.begin(CHANNELS, {})
    with pytest.raises(ValueError, match="shape"):
        mem.record_block(np.zeros((2, 3)))


@pytest.mark.parametrize("expected", [1, 16, 5000])
def test_memory_recorder_blocks_equal_rows(expected):
    rows = make_rows(2500)
    by_row, by_block = MemoryRecorder(expected), MemoryRecorder(expected)
    for rec in (by_row, by_block):
        rec.begin(CHANNELS, {"scenario": "blocks"})
    for row in rows:
        by_row.record(row)
    for block in blocks(rows, SIZES):
        by_block.record_block(block)
    by_row.end({"ok": 1})
    by_block.end({"ok": 1})
    a, b = by_row.recording, by_block.recording
    assert b.channels == a.channels and b.meta == a.meta
    assert np.array_equal(bits(b.data), bits(a.data)) and np.array_equal(bits(b.data), bits(rows))


def test_record_block_falls_back_to_record_for_a_recorder_without_it():
    class RowsOnly:
        def __init__(self):
            self.rows = []

        def record(self, row):
            self.rows.append(np.array(row))

    rows = make_rows(20)[:7]
    target = RowsOnly()
    record_block(target, rows)
    assert np.array_equal(bits(np.array(target.rows)), bits(rows))
    mem = MemoryRecorder()
    mem.begin(CHANNELS, {})
    record_block(mem, rows)
    assert np.array_equal(bits(mem.recording.data), bits(rows))


# --- crash safety with blocks ---------------------------------------------------------------------

@pytest.mark.parametrize("in_loop", [False, True], ids=["writer-thread", "writes-in-loop"])
def test_a_stalled_block_loop_still_gets_its_rows_to_the_os_within_the_flush_interval(tmp_path, in_loop):
    path = tmp_path / "stall.mcap"
    rec = McapRecorder(path, flush_interval_s=0.2, writes_in_loop=in_loop)
    rec.begin(CHANNELS, {})
    rows = make_rows(250)
    rec.record_block(rows[:100])
    rec.record_block(rows[100:])
    time.sleep(0.4)   # nothing calls record_block() for 2 intervals
    snapshot = tmp_path / "snapshot.mcap"
    shutil.copyfile(path, snapshot)   # what a SIGKILL now would leave
    rec.end()
    recover(snapshot, tmp_path / "fixed.mcap")
    assert np.array_equal(bits(read_recording(tmp_path / "fixed.mcap").data), bits(rows))


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from twin.io.log import McapRecorder
    rec = McapRecorder(sys.argv[1], writes_in_loop=sys.argv[2] == "in-loop")
    rec.begin(["t", "wall", "theta", "psi"], {"scenario": "kill"})
    print("ready", flush=True)
    block = np.zeros((20, 4))
    k = 0
    while True:
        block[:, 0] = (k + np.arange(20)) * 1e-3
        block[:, 1] = time.time()
        block[:, 2] = 0.1 * np.sin(block[:, 0])
        rec.record_block(block)
        k += 20
        time.sleep(0.01)   # about real time: 20 steps computed at once, then handed over
""")


@pytest.mark.parametrize("mode", ["writer-thread", "in-loop"])
def test_a_sigkilled_block_run_keeps_all_but_its_last_second(tmp_path, mode):
    rec, killed_at = sigkill_logging_child(tmp_path, CHILD, mode)
    n = rec.data.shape[0]
    assert n > 0 and n % 20 == 0
    assert np.array_equal(rec["t"], np.arange(n) * 1e-3)   # every step from the first, none missing
    assert rec["wall"][-1] >= killed_at - 1.0


# --- the encoding: /tf inside the step records, wide and interleaved topics ------------------------

def test_tf_in_the_file_is_the_reference_block_encoding(row_file):
    from twin.io.log import wellknown

    path, rows = row_file
    col = {n: i for i, n in enumerate(CHANNELS)}
    theta = np.where(np.isfinite(rows[:, col["theta"]]), rows[:, col["theta"]], rows[:, col["meas_theta"]])
    psi = np.where(np.isfinite(rows[:, col["psi"]]), rows[:, col["psi"]], rows[:, col["meas_psi"]])
    log_ns = np.rint(rows[:, 0] * 1e9).astype(np.uint64)
    expected = wellknown.frame_transforms_block(log_ns, theta, psi)
    with open(path, "rb") as f:
        tf = {m.sequence: bytes(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/tf"])}
    assert sorted(tf) == list(range(len(rows)))
    assert all(tf[s] == expected[s].tobytes() for s in range(len(rows)))


def test_fixed_width_varints_are_the_byte_by_byte_definition():
    from twin.io.log import wellknown

    v = np.array([0, 1, 127, 128, 16383, 16384, 999_999_999, 2**28 - 1, 2**28, 2**35 - 1,
                  (2**64 - 1) // 10**9], dtype=np.uint64)
    low, high = wellknown._varint_parts(v)
    laid = np.concatenate([low.astype("<u4").view(np.uint8).reshape(-1, 4), high[:, None]], axis=1)
    assert np.array_equal(laid, wellknown._fixed_varints(v))


def test_a_wide_topic_with_interleaved_columns_decodes_with_the_protobuf_runtime(tmp_path):
    # 20 controller internals (fields 16+ take two-byte tags) interleaved with other topics' channels
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    names = ["t", "theta", "psi"]
    for i in range(20):
        names += [f"ctrl.x{i}", f"v_{i}"] if i % 3 == 0 else [f"ctrl.x{i}"]
    rng = np.random.default_rng(3)
    rows = rng.standard_normal((1500, len(names)))
    rows[:, 0] = np.arange(1500) * 1e-3
    path = tmp_path / "wide.mcap"
    rec = McapRecorder(path, chunk_steps=600, writes_in_loop=True)
    rec.begin(names, {})
    for block in blocks(rows, [1, 598, 2, 3, 700]):
        rec.record_block(block)
    rec.end()
    assert np.array_equal(bits(read_recording(path).data), bits(rows))
    classes, checked = {}, 0
    with open(path, "rb") as f:
        for schema, channel, m in make_reader(f).iter_messages(topics=["/aero/controller", "/aero/voltage"]):
            if channel.topic not in classes:   # the message class from the file's own schema
                pool = descriptor_pool.DescriptorPool()
                for fdp in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                    pool.Add(fdp)
                cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
                cols = [names.index(n) for n in json.loads(channel.metadata["aero_twin.channels"])]
                classes[channel.topic] = cls, sorted(cls.DESCRIPTOR.fields, key=lambda fd: fd.number), cols
            cls, fields, cols = classes[channel.topic]
            msg = cls.FromString(m.data)
            assert len(fields) == len(cols) and (channel.topic != "/aero/controller" or len(fields) == 20)
            assert np.array_equal(bits([getattr(msg, fd.name) for fd in fields]), bits(rows[m.sequence, cols]))
            checked += 1
    assert checked == 2 * len(rows)
