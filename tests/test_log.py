"""MCAP logging: exact round trip, a file the mcap reader accepts with correct indexes, Foxglove's
schemas, recovery of cut and SIGKILLed files, and the ``aero-twin log`` command."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.reader import make_reader
from mcap.records import Chunk, Message, MessageIndex
from mcap.stream_reader import StreamReader

from conftest import sigkill_logging_child
from twin.core.errors import UserError
from twin.io.log import McapRecorder, read_log, read_recording, recover
from twin.io.log.reader import chunk_records, decompress
from twin.io.log.schemas import CHANNELS_KEY, place, row_topics
from twin.sim.rows import BASE_CHANNELS

ROOT = Path(__file__).resolve().parents[1]
CTRL = ["ctrl.k_p1", "ctrl.k_p2", "ctrl.k_y1", "ctrl.k_y2", "ctrl.dhat_p", "ctrl.dhat_y", "ctrl.c"]
CHANNELS = list(BASE_CHANNELS) + CTRL + ["link.rtt_s", "link.lost", "odd name!"]


def cli_command():
    exe = ROOT / ".venv" / "bin" / "aero-twin"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "twin"]


def run_cli(*args):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([*cli_command(), *map(str, args)], capture_output=True, text=True, timeout=120,
                          cwd=ROOT, env=env)


def make_rows(n: int, seed: int = 0) -> np.ndarray:
    """Rows with awkward values: NaN (with a payload), +-inf, -0.0, subnormals, huge numbers."""
    rng = np.random.default_rng(seed)
    rows = rng.standard_normal((n, len(CHANNELS))) * 10.0 ** rng.integers(-12, 12, (n, len(CHANNELS)))
    rows[:, 0] = np.arange(n) * 1e-3
    rows[3:7, 1] = np.nan
    rows[8, 2] = np.inf
    rows[9, 3] = -np.inf
    rows[10, 4] = -0.0
    rows[11, 5] = 5e-324
    rows[12, 6] = np.frombuffer(np.uint64(0x7FF8DEADBEEF0001).tobytes(), dtype=np.float64)[0]
    return rows


def write_log(path, rows, *, events=(), summary=None, **kw) -> dict:
    meta = {"scenario": "case1", "controller": "learning", "gain": np.float64(2.5), "vec": np.arange(3),
            "nested": {"a": [1, 2.25, None]}, "control_rate_hz": 1000.0, "duration_s": len(rows) * 1e-3}
    rec = McapRecorder(path, model_xml="<mujoco model='aero'/>", extra_meta={"argv": ["run"]}, **kw)
    rec.begin(CHANNELS, meta)
    for row in rows:
        for t, level, text in events:
            if abs(t - row[0]) < 1e-12:
                rec.event(t, level, text)
        rec.record(row)
    rec.end(summary)
    return meta


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    rows = make_rows(2500)
    events = [(0.1, "warning", "link slow"), (1.2, "info", "disturbance on"), (2.0, "error", "failsafe")]
    meta = write_log(path, rows, events=events, summary={"steps": 2500, "rms": [0.1, 0.2]}, chunk_steps=700)
    return path, rows, meta, events


# --- schemas ------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, topic, field", [
    ("t", "/aero/state", "t"), ("theta", "/aero/state", "theta"), ("meas_psi_dot", "/aero/state", "meas_psi_dot"),
    ("ref_theta_ddot", "/aero/reference", "ref_theta_ddot"), ("err_psi", "/aero/error", "err_psi"),
    ("v_cmd_p", "/aero/voltage", "v_cmd_p"), ("v_y", "/aero/voltage", "v_y"),
    ("dist_p", "/aero/disturbance", "dist_p"), ("ctrl.k_p1", "/aero/controller", "k_p1"),
    ("link.rtt_s", "/aero/link", "rtt_s"), ("imu.ax", "/aero/imu", "ax"), ("odd name!", "/aero/other", "odd_name_"),
    ("ctrl.2nd", "/aero/controller", "_2nd"),
])
def test_channels_are_placed_by_name(name, topic, field):
    assert place(name)[0] == topic and place(name)[2] == field


def test_every_channel_lands_in_exactly_one_topic_and_sanitized_clashes_stay_apart():
    names = CHANNELS + ["ctrl.a b", "ctrl.a_b"]
    topics = row_topics(names)
    placed = [c for t in topics for c in t.channels]
    assert sorted(placed) == sorted(names)
    ctrl = next(t for t in topics if t.topic == "/aero/controller")
    assert len(set(ctrl.fields)) == len(ctrl.fields)
    with pytest.raises(ValueError):
        row_topics(["t", "t"])


# --- round trip -----------------------------------------------------------------------------------

def test_values_read_back_bit_for_bit(small_log):
    path, rows, meta, events = small_log
    contents = read_log(path)
    rec = contents.recording
    assert rec.channels == CHANNELS
    assert rec.data.shape == rows.shape
    assert np.array_equal(bits(rec.data), bits(rows))  # NaN payloads, -0.0 and subnormals included
    assert rec.meta["scenario"] == "case1" and rec.meta["gain"] == 2.5 and rec.meta["vec"] == [0, 1, 2]
    assert rec.meta["nested"] == {"a": [1, 2.25, None]} and rec.meta["argv"] == ["run"]
    assert rec.meta["aero_twin_version"]
    assert rec.meta["summary"] == {"steps": 2500, "rms": [0.1, 0.2]}
    assert [(lv, tx) for _, lv, tx in rec.events] == [(lv, tx) for _, lv, tx in events]
    assert np.allclose([t for t, _, _ in rec.events], [t for t, _, _ in events], atol=1e-9, rtol=0)
    assert contents.attachments == {"model.xml": b"<mujoco model='aero'/>"}
    assert contents.end["steps"] == 2500 and contents.end["wall_time_s"] > 0
    assert np.array_equal(bits(read_recording(path)["theta_dot"]), bits(rows[:, 3]))


def test_a_run_without_steps_is_a_valid_empty_log(tmp_path):
    path = tmp_path / "empty.mcap"
    rec = McapRecorder(path)
    rec.begin(CHANNELS, {"scenario": "none"})
    rec.end()
    back = read_recording(path)
    assert back.data.shape == (0, len(CHANNELS)) or back.channels == CHANNELS


# --- the file as other MCAP readers see it ----------------------------------------------------------

def test_summary_statistics_and_crcs_as_the_mcap_package_reads_them(small_log):
    path, rows, _, events = small_log
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
                  for cid, ch in summary.channels.items()}
        names = [m.name for m in reader.iter_metadata()]
        state = [m for _, _, m in reader.iter_messages(topics=["/aero/state"], log_time_order=True)]
    for topic in ("/aero/state", "/aero/reference", "/aero/error", "/aero/voltage", "/aero/disturbance",
                  "/aero/controller", "/aero/link", "/aero/other", "/tf"):
        assert counts[topic] == len(rows), topic
    assert counts["/log"] == len(events) and counts["/aero/scene"] == 1
    assert names == ["aero-twin", "aero-twin.recording", "aero-twin.end"]
    assert summary.statistics.message_end_time == int(round(rows[-1, 0] * 1e9))
    assert [m.log_time for m in state] == [int(round(t * 1e9)) for t in rows[:, 0]]
    assert [m.sequence for m in state] == list(range(len(rows)))
    with open(path, "rb") as f:  # the data section and every chunk's CRC check
        assert sum(1 for _ in StreamReader(f, validate_crcs=True).records) > len(rows)


def test_message_indexes_point_at_the_messages_they_name(small_log):
    path = small_log[0]
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert len(summary.chunk_indexes) >= 4
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            assert isinstance(chunk, Chunk)
            data = decompress(chunk)
            seen = 0
            for cid, offset in ci.message_index_offsets.items():
                f.seek(offset)
                idx = next(StreamReader(f, skip_magic=True).records)
                assert isinstance(idx, MessageIndex) and idx.channel_id == cid
                for log_time, pos in idx.records:
                    msg = next(chunk_records(data[pos:]))
                    assert isinstance(msg, Message) and msg.channel_id == cid and msg.log_time == log_time
                    assert ci.message_start_time <= log_time <= ci.message_end_time
                    seen += 1
            assert seen == sum(1 for r in chunk_records(data) if isinstance(r, Message))


def _classes_from_file(path) -> tuple[dict, dict]:
    """Message classes built from the schemas stored in the file; messages grouped by topic."""
    classes, by_topic = {}, {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic not in classes:
                pool = descriptor_pool.DescriptorPool()
                for fdp in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                    pool.Add(fdp)
                classes[channel.topic] = (schema, channel,
                                          message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)))
            by_topic.setdefault(channel.topic, []).append(message)
    return classes, by_topic


def test_row_topics_decode_with_the_protobuf_runtime_from_the_files_own_schemas(small_log):
    path, rows, _, _ = small_log
    classes, by_topic = _classes_from_file(path)
    for topic, (schema, channel, cls) in classes.items():
        if CHANNELS_KEY not in channel.metadata:
            continue
        assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
        names = json.loads(channel.metadata[CHANNELS_KEY])
        fields = sorted(cls.DESCRIPTOR.fields, key=lambda f: f.number)
        assert [f.type for f in fields] == [FieldDescriptor.TYPE_DOUBLE] * len(names)
        cols = [CHANNELS.index(n) for n in names]
        for m in by_topic[topic]:
            msg = cls.FromString(m.data)
            assert len(UnknownFieldSet(msg)) == 0
            assert msg.ByteSize() <= len(m.data)  # the runtime drops +0.0 fields; we write every field
            got = np.array([getattr(msg, f.name) for f in fields])
            assert np.array_equal(bits(got), bits(rows[m.sequence, cols])), topic


def _check_against_package(classes, topic, package_class):
    schema, channel, _ = classes[topic]
    assert schema.name == package_class.DESCRIPTOR.full_name and schema.encoding == "protobuf"
    stored = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    names = [f.name for f in stored.file]
    assert package_class.DESCRIPTOR.file.name == names[-1]
    for fdp in stored.file:  # every file the schema carries is the package's own definition
        ours = descriptor_pb2.FileDescriptorProto()
        package_class.DESCRIPTOR.file.pool.FindFileByName(fdp.name).CopyToProto(ours)
        assert fdp == ours


def test_frame_transforms_are_valid_foxglove_messages_that_turn_the_beam(small_log):
    path, rows, _, _ = small_log
    classes, by_topic = _classes_from_file(path)
    _check_against_package(classes, "/tf", FrameTransforms)
    col = {n: i for i, n in enumerate(CHANNELS)}
    assert len(by_topic["/tf"]) == len(rows)
    for m in by_topic["/tf"]:
        msg = FrameTransforms.FromString(m.data)
        assert len(UnknownFieldSet(msg)) == 0 and msg.IsInitialized()
        yoke, beam = msg.transforms
        assert (yoke.parent_frame_id, yoke.child_frame_id, beam.parent_frame_id, beam.child_frame_id) == \
            ("world", "yoke", "yoke", "beam")
        for tr in (yoke, beam):
            assert tr.timestamp.seconds * 10**9 + tr.timestamp.nanos == m.log_time
            q = tr.rotation
            assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-12)
        row = rows[m.sequence]
        theta = row[col["theta"]] if math.isfinite(row[col["theta"]]) else row[col["meas_theta"]]
        psi = row[col["psi"]] if math.isfinite(row[col["psi"]]) else row[col["meas_psi"]]
        psi = psi if math.isfinite(psi) else 0.0
        theta = theta if math.isfinite(theta) else 0.0
        assert yoke.rotation.x == yoke.rotation.y == 0 and beam.rotation.x == beam.rotation.z == 0
        # the double-angle of each quaternion is the joint angle: (cos, sin) of psi about z, theta about -y
        yz, yw, by, bw = yoke.rotation.z, yoke.rotation.w, beam.rotation.y, beam.rotation.w
        assert math.isclose(yw * yw - yz * yz, math.cos(psi), abs_tol=1e-12)
        assert math.isclose(2 * yw * yz, math.sin(psi), abs_tol=1e-12)
        assert math.isclose(bw * bw - by * by, math.cos(theta), abs_tol=1e-12)
        assert math.isclose(-2 * bw * by, math.sin(theta), abs_tol=1e-12)


def test_log_and_scene_messages_are_valid_foxglove_messages(small_log):
    path, _, _, events = small_log
    classes, by_topic = _classes_from_file(path)
    _check_against_package(classes, "/log", Log)
    _check_against_package(classes, "/aero/scene", SceneUpdate)
    logs = [Log.FromString(m.data) for m in by_topic["/log"]]
    assert [(Log.Level.Name(x.level), x.message) for x in logs] == \
        [(lv.upper(), tx) for _, lv, tx in events]
    for m, x in zip(by_topic["/log"], logs):
        assert len(UnknownFieldSet(x)) == 0 and x.timestamp.seconds * 10**9 + x.timestamp.nanos == m.log_time
    scene = SceneUpdate.FromString(by_topic["/aero/scene"][0].data)
    assert len(UnknownFieldSet(scene)) == 0
    assert {e.frame_id for e in scene.entities} == {"world", "yoke", "beam"}
    assert all(e.frame_locked for e in scene.entities)


# --- crash safety ---------------------------------------------------------------------------------

def _steps_per_chunk(path) -> list[tuple[int, int, int]]:
    """(start and end offsets of the chunk record, steps in it), in file order."""
    out = []
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        state = next(cid for cid, ch in summary.channels.items() if ch.topic == "/aero/state")
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(ci.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            n = sum(1 for r in chunk_records(decompress(chunk)) if isinstance(r, Message) and r.channel_id == state)
            out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, n))
    return out


def test_a_file_cut_anywhere_recovers_every_chunk_before_the_cut(small_log, tmp_path):
    path, rows, _, _ = small_log
    data = path.read_bytes()
    chunks = _steps_per_chunk(path)
    preamble = chunks[0][0]  # header, schemas, channels, metadata, the model: all before the first chunk
    ends = [end for _, end, _ in chunks]
    cuts = [40, preamble // 2, preamble, (preamble + ends[0]) // 2, ends[0] - 1, ends[0], ends[1] + 7,
            (ends[1] + ends[2]) // 2, ends[-1] - 3, ends[-1], len(data) - 5]
    for cut in cuts:
        broken = tmp_path / f"cut{cut}.mcap"
        broken.write_bytes(data[:cut])
        with pytest.raises(UserError, match="recover"):
            read_log(broken)
        fixed = tmp_path / f"fixed{cut}.mcap"
        recover(broken, fixed)
        expected = sum(n for _, end, n in chunks if end <= cut)
        with open(fixed, "rb") as f:
            assert make_reader(f).get_summary() is not None
        if cut < preamble:  # cut before the channels were all written: perhaps nothing to read back
            try:
                assert read_recording(fixed).data.shape[0] == 0
            except UserError as exc:
                assert "holds no aero-twin recording" in str(exc)
            continue
        back = read_log(fixed)
        assert back.complete
        assert back.recording.data.shape[0] == expected, cut
        assert np.array_equal(bits(back.recording.data), bits(rows[:expected]))
        assert back.recording.meta["scenario"] == "case1"
        assert back.attachments == {"model.xml": b"<mujoco model='aero'/>"}


@pytest.mark.parametrize("in_loop", [False, True], ids=["writer-thread", "writes-in-loop"])
def test_a_stalled_loop_still_gets_its_rows_to_the_os_within_the_flush_interval(tmp_path, in_loop):
    # writes_in_loop: the loop writes its own chunks, so a stalled loop relies on the watchdog thread.
    path = tmp_path / "stall.mcap"
    rec = McapRecorder(path, flush_interval_s=0.2, writes_in_loop=in_loop)
    rec.begin(CHANNELS, {})
    rows = make_rows(25)
    for row in rows:
        rec.record(row)
    time.sleep(0.4)  # the loop is blocked (a link timeout, say): nothing calls record() for 2 intervals
    snapshot = tmp_path / "snapshot.mcap"
    shutil.copyfile(path, snapshot)  # what a SIGKILL now would leave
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
    row = np.zeros(4)
    k = 0
    while True:
        row[0] = k * 1e-3
        row[1] = time.time()
        row[2] = 0.1 * np.sin(row[0])
        rec.record(row)
        k += 1
        if k % 20 == 0:
            time.sleep(0.01)   # about real time, as a device loop would run
""")


@pytest.mark.parametrize("mode", ["writer-thread", "in-loop"])
def test_a_sigkilled_run_keeps_all_but_its_last_second(tmp_path, mode):
    rec, killed_at = sigkill_logging_child(tmp_path, CHILD, mode)
    n = rec.data.shape[0]
    assert n > 0
    assert np.array_equal(rec["t"], np.arange(n) * 1e-3)  # every step from the first, none missing
    assert rec["wall"][-1] >= killed_at - 1.0
    assert rec.meta["scenario"] == "kill"


# --- the command line ---------------------------------------------------------------------------------

def test_log_info_lists_topics_counts_time_range_metadata_and_attachments(small_log):
    path = small_log[0]
    r = run_cli("log", "info", path)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "indexed" in out and "NOT indexed" not in out
    assert "/aero/state" in out and "aero_twin.State" in out and "2500 messages" in out
    assert "/tf" in out and "foxglove.FrameTransforms" in out and "foxglove.Log" in out
    assert "0.000 s to 2.499 s" in out
    assert "aero-twin:" in out and 'scenario = "case1"' in out and "model.xml" in out


def test_log_recover_end_to_end_and_info_on_the_broken_file(small_log, tmp_path):
    path, rows, _, _ = small_log
    data = path.read_bytes()
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(data[: len(data) * 2 // 3])
    r = run_cli("log", "info", broken)
    assert r.returncode == 0 and "NOT indexed" in r.stdout and "log recover" in r.stdout
    fixed = tmp_path / "fixed.mcap"
    r = run_cli("log", "recover", broken, "-o", fixed)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "ended before its summary" in r.stdout
    n = read_recording(fixed).data.shape[0]
    assert 0 < n < len(rows)
    r = run_cli("log", "info", fixed)
    assert r.returncode == 0 and f"{n} messages" in r.stdout and "NOT indexed" not in r.stdout


@pytest.mark.parametrize("content", [b"", b"this is not an mcap file\n", None])
def test_bad_files_get_one_sentence_and_exit_2(tmp_path, content):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    for args in (("log", "info", path), ("log", "recover", path, "-o", tmp_path / "out.mcap")):
        r = run_cli(*args)
        assert r.returncode == 2
        assert "Traceback" not in r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("aero-twin: error:") and str(path) in lines[0]

# A log from a `fly` run (MAVLink, 'link.*' channels on /aero/link) is tested in tests/test_review.py.


def test_every_path_of_the_foxglove_layout_exists_in_a_runs_log(tmp_path):
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    internals = ["k_p1", "k_p2", "k_y1", "k_y2", "dhat_p", "dhat_y", "c_p", "c_y", "e2dot_p", "e2dot_y"]
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path)
    rec.begin(list(BASE_CHANNELS) + ["ctrl." + k for k in internals], {})
    rec.end()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    fields = {}
    for ch in summary.channels.values():
        fds = descriptor_pb2.FileDescriptorSet.FromString(summary.schemas[ch.schema_id].data)
        fields[ch.topic] = {fl.name for m in fds.file[-1].message_type for fl in m.field}
    paths = [p["value"] for panel in layout["configById"].values() for p in panel.get("paths", [])]
    assert paths
    for p in paths:
        topic, _, rest = p.partition(".")
        assert topic in fields and rest.split(".")[0] in fields[topic], p
    assert layout["configById"]["RosOut!events"]["topicToRender"] in fields
    assert set(layout["configById"]["3D!aero"]["topics"]) <= set(fields)


def test_tf_laid_out_a_batch_at_a_time_is_the_message_protobuf_builds():
    from twin.io.log import wellknown

    ns = np.array([0, 1_000_000, 999_000_000, 59_999_000_000, 3_600_123_456_789], dtype=np.uint64)
    theta = np.array([0.0, 0.3, -1.2, np.nan, 0.7])
    psi = np.array([0.0, -0.5, 2.0, 1.0, np.nan])
    block = wellknown.frame_transforms_block(ns, theta, psi)
    reference = wellknown.frame_transforms(ns, theta, psi)      # one protobuf object per step
    assert block.shape[0] == len(ns)
    for ours, theirs in zip(block, reference):
        mine = FrameTransforms.FromString(ours.tobytes())
        assert mine == FrameTransforms.FromString(theirs) and len(UnknownFieldSet(mine)) == 0
    last = FrameTransforms.FromString(wellknown.frame_transforms_block(
        np.array([2**64 - 1], dtype=np.uint64), np.zeros(1), np.zeros(1))[0].tobytes())
    assert last.transforms[0].timestamp.seconds == (2**64 - 1) // 10**9   # the longest log time fits
