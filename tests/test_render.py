"""Offscreen renders: frames show the AERO where the state and the camera geometry say, videos have
the frames and duration a recording implies, the CLI commands work end to end, and a missing GL
backend is one sentence.

The geometric tests project a rotor site's world position through the named camera (pose from
MuJoCo's kinematics, pinhole with the model's fovy) into pixels and compare with where the rotor's
own colour (orange pitch-rotor blades, blue yaw-rotor blades) appears in the rendered RGB frame.
"""

from __future__ import annotations

import math
import ast
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, no_gl, run_cli
from twin.core import params
from twin.present import gl_context, scene, playback
from twin.core.errors import UserError
from twin.core.recording import Recording
from twin.present.video import parse_size

SIZE = (640, 480)
#: Pixels: how far a colour blob's centroid may sit from the projected site. The sites are the
#: rotors' hubs; the blobs are the blades, partly hidden by the shroud and the beam, and measured
#: 0.1-4.5 px from the projection in the poses below.
TOLERANCE_PX = 6.0


@pytest.fixture(scope="module")
def paper():
    return params.load("paper")


@pytest.fixture(scope="module")
def gl(paper):
    """The backend the GL tests render with.

    scripts/setup installs EGL and OSMesa, so a backend that cannot start is a failure, not a skip (a
    skip once hid a PyOpenGL upgrade that broke renders); set AERO_TWIN_ALLOW_NO_GL=1 to skip instead
    on a machine set up without them.
    """
    try:
        with scene.SceneRenderer(paper, (32, 32)) as r:
            return r.backend
    except UserError as exc:
        no_gl(str(exc))


def project(renderer, point):
    """Pixel (u right, v down) of a world point seen by the renderer's camera, as currently posed."""
    cid = renderer.camera.fixedcamid
    position = renderer.data.cam_xpos[cid]
    axes = renderer.data.cam_xmat[cid].reshape(3, 3)  # columns: camera x (right), y (up), z (backwards)
    p = axes.T @ (np.asarray(point) - position)
    assert p[2] < 0, "the point is behind the camera"
    focal = 0.5 * renderer.height / math.tan(math.radians(renderer.model.cam_fovy[cid]) / 2)
    return np.array([renderer.width / 2 + focal * p[0] / -p[2], renderer.height / 2 - focal * p[1] / -p[2]])


def site_pixel(renderer, name):
    import mujoco

    sid = mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_SITE, name)
    assert sid >= 0, name
    return project(renderer, renderer.data.site_xpos[sid])


def orange(img):
    """Pixels of the pitch rotor's blades and hub (material pitch_prop_orange, rgb 0.95 0.45 0.08)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (r > 120) & (r > 1.6 * g) & (g > 1.5 * b + 10)


def blue(img):
    """Pixels of the yaw rotor's blades and hub (material yaw_prop_blue, rgb 0.10 0.40 0.90), not the sky."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (b > 100) & (b > 2.5 * r) & (b > 1.6 * g)


def centroid(mask, min_pixels=30):
    ys, xs = np.nonzero(mask)
    assert len(xs) >= min_pixels, f"only {len(xs)} pixels of the rotor's colour in the frame"
    return np.array([xs.mean(), ys.mean()])


# -- the frame shows the state -------------------------------------------------------------------------
@pytest.mark.render
@pytest.mark.parametrize("camera, pitches", [("front", (-30, -15)), ("tracking", (-30, -15, 0))])
def test_front_rotor_is_where_the_camera_projects_it_and_rises_with_pitch(gl, paper, camera, pitches):
    # Pitches at which these cameras (above the beam) see the front rotor's blades from their top side.
    with scene.SceneRenderer(paper, SIZE, camera) as r:
        seen, predicted = [], []
        for pitch in pitches:
            frame = np.array(r.render(math.radians(pitch), 0.0))
            site = site_pixel(r, "pitch_rotor_site")
            blob = centroid(orange(frame))
            assert np.linalg.norm(blob - site) < TOLERANCE_PX, (pitch, blob, site)
            seen.append(blob[1])
            predicted.append(site[1])
    assert np.all(np.diff(predicted) < -15), predicted  # the camera geometry: up in the image, by tens of px
    assert np.all(np.diff(seen) < -15), seen  # the rendered rotor: up as well
    assert np.allclose(np.diff(seen), np.diff(predicted), atol=4.0)


@pytest.mark.render
@pytest.mark.parametrize("camera, poses", [
    ("side", [(-30, 0), (0, 0), (30, 0)]),
    ("tracking", [(-30, 0), (0, 0), (30, 0), (20, 60), (-10, -120)]),
])
def test_yaw_rotor_is_where_the_camera_projects_it(gl, paper, camera, poses):
    with scene.SceneRenderer(paper, SIZE, camera) as r:
        vs = []
        for pitch, yaw in poses:
            frame = np.array(r.render(math.radians(pitch), math.radians(yaw)))
            site = site_pixel(r, "yaw_rotor_site")
            blob = centroid(blue(frame))
            assert np.linalg.norm(blob - site) < TOLERANCE_PX, (pitch, yaw, blob, site)
            if yaw == 0:
                vs.append(blob[1])
    assert np.all(np.diff(vs) > 15), vs  # pitch up: the tail rotor goes down in the image


@pytest.mark.render
def test_ghost_follows_the_reference_not_the_state(gl, paper):
    state, ref = (math.radians(-20), 0.0), (math.radians(25), math.radians(40))
    with scene.SceneRenderer(paper, SIZE, "tracking", ghost=True) as r:
        with_ghost = np.array(r.render(*state, ref=ref)).astype(int)
        ghost_site = site_pixel(r, scene.GHOST_PREFIX + "pitch_rotor_site")
        real_site = site_pixel(r, "pitch_rotor_site")
        r.render(*ref)
        assert np.allclose(ghost_site, site_pixel(r, "pitch_rotor_site"))  # the ghost is posed at ref
    with scene.SceneRenderer(paper, SIZE, "tracking", ghost=False) as r:
        without = np.array(r.render(*state)).astype(int)
        assert np.allclose(real_site, site_pixel(r, "pitch_rotor_site"))  # the ghost moves nothing else
    changed = np.abs(with_ghost - without).sum(axis=-1) > 30
    u, v = np.round(ghost_site).astype(int)
    assert changed[v - 30:v + 31, u - 30:u + 31].sum() > 300  # the translucent rotor shows at ref's projection
    # and only there: the ghost's copy has no base or yoke, so far from its beam nothing changes
    assert changed[SIZE[1] - 100:, :].sum() == 0


def test_overlay_text_in_degrees_with_references():
    labels, values = scene.overlay_text(math.radians(10), math.radians(-45), (math.radians(12.5), 0.0), t=1.25)
    assert labels.split("\n") == ["t", "theta", "psi"]
    lines = values.split("\n")
    assert lines[0].split() == ["1.250", "s"]
    assert lines[1].split() == ["10.00", "deg", "ref", "12.50", "deg"]
    assert lines[2].split() == ["-45.00", "deg", "ref", "0.00", "deg"]
    labels, values = scene.overlay_text(0.0, 0.0)
    assert labels == "theta\npsi" and "ref" not in values


# -- resampling a recording ----------------------------------------------------------------------------
def step_recording(seconds=2.0, rate=1000.0, step_at=0.5, low=-0.5, high=0.5):
    t = np.arange(int(round(seconds * rate))) / rate
    theta = np.where(t < step_at, low, high)
    psi = 0.1 * t
    data = np.column_stack((t, theta, psi, theta + 0.01, psi + 0.02))
    return Recording(["t", "theta", "psi", "ref_theta", "ref_psi"], data, {"params": "paper"})


def test_frame_count_covers_the_recording():
    t = np.arange(2000) / 1000.0  # 2 s at 1 kHz: samples 0 .. 1.999 s, each held 1 ms
    assert playback.frame_count(t, 30) == 60
    assert playback.frame_count(t, 24) == 48
    assert playback.frame_count(np.arange(2050) / 1000.0, 24) == 49  # 2.05 s -> 49.2 frames -> 49
    assert playback.frame_count(np.array([0.0]), 30) == 1


def test_sample_and_hold_at_frame_times():
    rec = step_recording()
    track = playback.frame_track(rec, 30)
    assert len(track) == 60
    assert np.allclose(track.t, np.arange(60) / 30)
    # frame k shows the last sample at or before k/30 s: the step at 0.5 s is first shown by frame 15
    assert np.all(track.theta[:15] == -0.5) and np.all(track.theta[15:] == 0.5)
    k = np.arange(60)
    expected_psi = 0.1 * np.floor(k / 30 * 1000 + 1e-9) / 1000
    assert np.allclose(track.psi, expected_psi, atol=1e-12)
    assert np.allclose(track.ref[:, 0], track.theta + 0.01) and np.allclose(track.ref[:, 1], track.psi + 0.02)


def test_hardware_recordings_replay_the_measured_angles():
    t = np.arange(100) / 1000.0
    data = np.column_stack((t, np.full(100, np.nan), np.full(100, np.nan), 0.2 + 0 * t, -0.3 + 0 * t))
    rec = Recording(["t", "theta", "psi", "meas_theta", "meas_psi"], data, {})
    track = playback.frame_track(rec, 50)
    assert np.all(track.theta == 0.2) and np.all(track.psi == -0.3) and track.ref is None


@pytest.mark.parametrize("bad, words", [
    (Recording(["t", "theta", "psi"], np.empty((0, 3))), "no samples"),
    (Recording(["t", "x"], np.zeros((3, 2))), "'theta'"),
])
def test_unusable_recordings_are_refused(bad, words):
    with pytest.raises(UserError, match=words):
        playback.frame_track(bad, 30)


def test_recording_params_prefer_logged_values(paper):
    values = dict(paper.values(), r_p=0.2)
    rec = Recording(["t"], np.zeros((1, 1)), {"params": "mine", "params_values": values})
    p = playback.recording_params(rec)
    assert p.name == "mine" and p.r_p == 0.2
    assert playback.recording_params(Recording(["t"], np.zeros((1, 1)), {})).name == "paper"


# -- videos ------------------------------------------------------------------------------------------
@pytest.mark.render
def test_video_has_the_expected_frames_duration_and_content(gl, paper, tmp_path):
    from twin.present.video import read_frames, read_video_info

    rec = step_recording(seconds=1.0, step_at=0.5, low=math.radians(-30), high=math.radians(30))
    out = tmp_path / "step.mp4"
    calls = []
    playback.render_recording(rec, out, fps=20, size=SIZE, camera="side", progress=lambda d, n: calls.append((d, n)))
    info = read_video_info(out)
    assert info.frames == 20 and info.size == SIZE and info.codec.startswith("h264")
    assert info.fps == pytest.approx(20) and info.duration_s == pytest.approx(1.0, abs=1 / 20)
    assert calls[-1] == (20, 20)
    frames = read_frames(out)
    assert frames.shape == (20, SIZE[1], SIZE[0], 3)
    with scene.SceneRenderer(paper, SIZE, "side") as r:
        expected = []
        for pitch in (-30, 30):
            r.pose(math.radians(pitch), 0.0)
            expected.append(site_pixel(r, "yaw_rotor_site"))
    # frames 0-9 hold the state before the step at 0.5 s, frames 10-19 the state after it; the
    # image is the right way up (a flipped frame would put the tail rotor at 480 - v)
    for k in (0, 9, 10, 19):
        blob = centroid(blue(frames[k]))
        assert np.linalg.norm(blob - expected[k >= 10]) < TOLERANCE_PX + 2, (k, blob)  # + H.264 chroma


@pytest.mark.render
def test_ghost_needs_reference_channels(gl, tmp_path):
    rec = Recording(["t", "theta", "psi"], np.zeros((10, 3)), {})
    with pytest.raises(UserError, match="ref_theta"):
        playback.render_recording(rec, tmp_path / "x.mp4", ghost=True)


@pytest.mark.parametrize("text, words", [("641x480", "even"), ("640", "WIDTHxHEIGHT"), ("8x8", "between"),
                                         ("axb", "WIDTHxHEIGHT")])
def test_bad_sizes_are_refused(text, words):
    with pytest.raises(UserError, match=words):
        parse_size(text)
    assert parse_size("1280X720") == (1280, 720)


@pytest.mark.parametrize("value, expected", [("", ("egl", "osmesa")), ("egl", ("egl",)), ("OSMesa", ("osmesa",))])
def test_backend_order(value, expected):
    assert gl_context.requested_backends({"MUJOCO_GL": value}) == expected


def test_display_backends_are_refused_with_a_sentence():
    with pytest.raises(UserError, match="MUJOCO_GL='glfw' is not an offscreen backend"):
        gl_context.requested_backends({"MUJOCO_GL": "glfw"})


# -- the commands, end to end ----------------------------------------------------------------------
@pytest.mark.render
def test_snapshot_cli_writes_the_png(gl, tmp_path):
    from PIL import Image

    out = tmp_path / "aero.png"
    done = run_cli("snapshot", "--pitch", "15", "--yaw", "30", "--size", "320x240", "--camera", "side",
                   "--ref-pitch", "-10", "--overlay", "-o", out)
    assert done.returncode == 0, done.stderr
    assert f"wrote {out}" in done.stdout
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape == (240, 320, 3)
    assert blue(image).sum() > 20 and orange(image).sum() > 0  # the two rotors are in it
    bad = run_cli("snapshot", "--size", "4x4", "-o", out)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr.strip().splitlines() == ["aero-twin: error: --size: the width must be between 16 and 4096 "
                                               "pixels, got 4."]


@pytest.mark.render
def test_render_cli_replays_an_mcap_log(gl, tmp_path):
    from twin.present.video import read_video_info

    log = write_log(step_recording(seconds=1.5), tmp_path / "run.mcap")
    out = tmp_path / "run.mp4"
    done = run_cli("render", log, "-o", out, "--fps", "10", "--size", "320x240", "--ghost", "--quiet")
    assert done.returncode == 0, done.stderr
    assert "15 frames" in done.stdout
    info = read_video_info(out)
    assert info.frames == 15 and info.size == (320, 240)
    missing = run_cli("render", tmp_path / "nope.mcap", "-o", out)
    assert missing.returncode == 2 and "Traceback" not in missing.stderr and "nope.mcap" in missing.stderr


def write_log(rec, path):
    from twin.io.log import McapRecorder

    recorder = McapRecorder(path)
    recorder.begin(rec.channels, dict(rec.meta))
    for row in rec.data:
        recorder.record(row)
    recorder.end()
    return path


@pytest.mark.render
def test_camera_video_in_the_log_is_one_h264_access_unit_per_frame(gl, tmp_path):
    from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
    from mcap.reader import make_reader

    from twin.io.log import read_recording
    from twin.present.video import NAL_AUD, NAL_IDR, NAL_PPS, NAL_SPS, nal_units, read_video_info

    rec = step_recording(seconds=1.5)
    log = write_log(rec, tmp_path / "run.mcap")
    out = tmp_path / "run-camera.mcap"
    done = run_cli("render", log, "-o", out, "--fps", "10", "--size", "160x120", "--quiet")
    assert done.returncode == 0, done.stderr
    before, after = read_recording(log), read_recording(out)
    assert after.channels == before.channels and after.meta == before.meta
    assert np.array_equal(after.data, before.data, equal_nan=True)  # every row copied bit for bit
    with open(out, "rb") as f:
        messages = [(m.log_time, CompressedVideo.FromString(m.data))
                    for _, _, m in make_reader(f).iter_messages(topics=[playback.CAMERA_TOPIC])]
    assert [t for t, _ in messages] == [round(k / 10 * 1e9) for k in range(15)]  # frame k at k/fps s
    assert all(v.format == "h264" and v.frame_id == "tracking" for _, v in messages)
    kinds = [[kind for _, kind in nal_units(v.data)] for _, v in messages]
    assert all(k[0] == NAL_AUD and k.count(NAL_AUD) == 1 for k in kinds)  # one frame per message
    for k in (0, 10):  # a keyframe every second carries its SPS and PPS
        assert {NAL_SPS, NAL_PPS, NAL_IDR} <= set(kinds[k])
    stream = tmp_path / "camera.h264"
    stream.write_bytes(b"".join(v.data for _, v in messages))
    info = read_video_info(stream)
    assert info.frames == 15 and info.size == (160, 120)
    same = run_cli("render", log, "-o", log)
    assert same.returncode == 2 and "new file" in same.stderr


@pytest.mark.render
def test_osmesa_is_the_fallback_when_egl_cannot_start(gl, tmp_path):
    # MUJOCO_EGL_DEVICE_ID out of range makes MuJoCo's EGL start fail (a RuntimeError in the probe);
    # the render then has to come from OSMesa, in the same process.
    import ctypes.util

    if ctypes.util.find_library("OSMesa") is None:
        pytest.skip("OSMesa (libosmesa6) is not installed")
    out = tmp_path / "o.png"
    done = run_cli("snapshot", "--size", "64x48", "--quality", "fast", "-o", out,
                   env={"MUJOCO_EGL_DEVICE_ID": "99", "MUJOCO_GL": ""})
    assert done.returncode == 0, done.stderr
    assert "rendered with osmesa" in done.stdout


def test_no_gl_backend_is_one_sentence_naming_the_packages(tmp_path):
    # PyOpenGL made unimportable in the CLI's process: neither EGL nor OSMesa can start there.
    code = ("import sys; sys.modules['OpenGL'] = None; from twin.cli import main; "
            f"sys.exit(main(['snapshot', '-o', {str(tmp_path / 'x.png')!r}]))")
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    env.pop("PYOPENGL_PLATFORM", None)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env,
                          timeout=120)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("aero-twin: error: no offscreen OpenGL backend could start (EGL: ")
    assert "OSMESA: " in lines[0]
    for package in ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libopengl0", "libosmesa6"):
        assert package in lines[0]
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("value", ["glfw", "invalid"])
def test_unusable_mujoco_gl_from_the_cli_is_one_sentence(tmp_path, value):
    # "invalid" also makes `import mujoco` raise: the CLI checks MUJOCO_GL before it imports a command.
    done = run_cli("snapshot", "-o", tmp_path / "x.png", env={"MUJOCO_GL": value})
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"aero-twin: error: MUJOCO_GL='{value}' is not an offscreen backend; aero-twin renders with "
        "MUJOCO_GL=egl or MUJOCO_GL=osmesa, or chooses itself when MUJOCO_GL is unset."]


def test_a_mujoco_gl_mujoco_cannot_import_with_is_refused_by_every_command_and_glfw_runs_without_rendering(tmp_path):
    done = run_cli("run", "--duration", "0.05", "--no-log", "--quiet", "--out", tmp_path / "r",
                   env={"MUJOCO_GL": "invalid"})
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "MUJOCO_GL='invalid'" in done.stderr
    assert not (tmp_path / "r").exists()
    ok = run_cli("run", "--duration", "0.05", "--no-log", "--quiet", "--out", tmp_path / "g", env={"MUJOCO_GL": "glfw"})
    assert ok.returncode == 0, ok.stderr


def test_the_values_the_cli_lets_through_are_mujocos_own():
    """gl_context.MUJOCO_IMPORTABLE copies what ``import mujoco`` accepts; this holds it to MuJoCo's list
    (read in a child with MUJOCO_GL unset, where MuJoCo defines it) and its switch-off words."""
    from twin.present.gl_context import MUJOCO_IMPORTABLE
    code = "import mujoco.rendering.classic.gl_context as g; print(repr(g._VALID_MUJOCO_GL))"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 0, p.stderr
    valid = set(ast.literal_eval(p.stdout)) | {"disable", "disabled", "off", "false", "0"}
    assert set(MUJOCO_IMPORTABLE) == valid
