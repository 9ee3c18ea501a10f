"""``aero-twin render FILE.mcap -o video.mp4``: replay a logged run offscreen into an H.264 MP4
(or, with ``-o OUT.mcap``, into a copy of the log as a ``foxglove.CompressedVideo`` topic)."""

from __future__ import annotations

import argparse
import time

from twin.core.outputs import check_suffix, out_file
from twin.io.log import read_recording
from twin.present.gl_context import loaded_opengl_platform
from twin.present.playback import CAMERA_TOPIC, add_camera_to_log, frame_count, render_recording
from twin.present.progress import Progress
from twin.present.scene import CAMERAS, QUALITIES
from twin.present.video import parse_size


def register(sub) -> None:
    p = sub.add_parser(
        "render", help="replay a logged run as an MP4 video (offscreen, no display)",
        description="Replay an aero-twin MCAP log in the MuJoCo scene (floor, lights, cameras) without a display "
                    "and encode it as H.264 MP4, with the time, theta, psi and their references written into the "
                    "frames. OpenGL comes from EGL, or OSMesa when EGL cannot start; MUJOCO_GL=egl or osmesa forces "
                    "one. The 1 kHz recording is sampled and held at the video's frame times. With -o OUT.mcap "
                    "the frames go instead into a copy of the log, as the topic /aero/camera "
                    "(foxglove.CompressedVideo, H.264), so Foxglove shows the camera beside the plots.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  aero-twin render out/case1/run.mcap -o case1.mp4\n"
               "  aero-twin render run.mcap -o side.mp4 --camera side --fps 60 --size 1280x720 --ghost\n"
               "  aero-twin render run.mcap -o run-camera.mcap     the log plus its video, for Foxglove",
    )
    p.add_argument("file", metavar="FILE.mcap", help="a log written by 'aero-twin run' (or any McapRecorder)")
    p.add_argument("-o", "--output", required=True, metavar="VIDEO.mp4|LOG.mcap",
                   help="the video to write, or a new log: FILE.mcap's records plus the video (replaced)")
    p.add_argument("--fps", type=float, default=30.0, metavar="N", help="frames per second (default: %(default)g)")
    p.add_argument("--size", default="640x480", metavar="WxH", help="frame size in pixels, both even "
                                                                      "(default: %(default)s)")
    p.add_argument("--camera", default="tracking", choices=CAMERAS,
                   help="a camera of models/scene.xml (default: %(default)s)")
    p.add_argument("--ghost", action="store_true",
                   help="show the reference attitude as a translucent copy of the beam")
    p.add_argument("--quality", default="fast", choices=tuple(QUALITIES),
                   help="fast: no shadows, reflections or anti-aliasing; best: all of them, several times slower "
                        "(default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=_render)


def _render(args) -> int:
    # imported when the command runs: the CLI imports every command module to build its parser


    into_log = check_suffix(args.output, {".mp4": "an H.264 video", ".mcap": "a copy of the log with the video"}) \
        == ".mcap"
    out_file(args.output)                 # its directory made (or refused in one sentence) before any rendering
    size = parse_size(args.size)
    recording = read_recording(args.file)
    bars = []

    def progress(done, total):
        if not bars:
            bars.append(Progress(total, f"render {args.output}", enabled=not args.quiet))
        bars[0].update(done)

    options = dict(fps=args.fps, size=size, camera=args.camera, ghost=args.ghost, quality=args.quality,
                   progress=progress)
    start = time.monotonic()
    try:
        if into_log:
            add_camera_to_log(args.file, args.output, recording=recording, **options)
        else:
            render_recording(recording, args.output, **options)
    finally:
        for bar in bars:
            bar.close()
    wall = time.monotonic() - start
    frames = frame_count(recording.t, args.fps)
    what = f"the log with {CAMERA_TOPIC} (foxglove.CompressedVideo)" if into_log else "the video"
    print(f"wrote {what} {args.output}: {frames} frames, {frames / args.fps:.2f} s at {args.fps:g} fps, "
          f"{size[0]}x{size[1]}, camera {args.camera}, rendered with {loaded_opengl_platform()} at "
          f"{frames / wall:.0f} frames/s")
    return 0
