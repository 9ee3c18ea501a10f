"""``aero-twin snapshot --pitch DEG --yaw DEG -o aero.png``: one offscreen frame of the twin as a PNG."""

from __future__ import annotations

import argparse

from twin.core import params
from twin.core.errors import UserError
from twin.core.outputs import check_suffix, out_file
from twin.core.units import rad
from twin.present.gl_context import loaded_opengl_platform
from twin.present.playback import render_snapshot
from twin.present.scene import CAMERAS, QUALITIES
from twin.present.video import parse_size


def register(sub) -> None:
    p = sub.add_parser(
        "snapshot", help="render the AERO at one attitude as a PNG (offscreen, no display)",
        description="Render the MuJoCo scene at one attitude into a PNG without a display (EGL, or OSMesa when "
                    "EGL cannot start). The parameter set sets the rotor arms' lengths. --ref-pitch/--ref-yaw add "
                    "a translucent ghost of the beam at a reference attitude.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  aero-twin snapshot --pitch 15 --yaw 30 -o aero.png\n"
               "  aero-twin snapshot --pitch 20 --camera side --ref-pitch 0 --overlay -o side.png",
    )
    p.add_argument("--pitch", type=float, default=0.0, metavar="DEG",
                   help="theta, degrees, positive raises the front rotor (default: %(default)g)")
    p.add_argument("--yaw", type=float, default=0.0, metavar="DEG", help="psi, degrees (default: %(default)g)")
    p.add_argument("--params", default="paper", metavar="NAME|FILE",
                   help="parameter set, for the rotor arms' lengths (default: %(default)s)")
    p.add_argument("--camera", default="tracking", choices=CAMERAS,
                   help="a camera of models/scene.xml (default: %(default)s)")
    p.add_argument("--size", default="640x480", metavar="WxH", help="image size in pixels (default: %(default)s)")
    p.add_argument("--ref-pitch", type=float, default=None, metavar="DEG",
                   help="the ghost's pitch, degrees (default: --pitch when --ref-yaw is given)")
    p.add_argument("--ref-yaw", type=float, default=None, metavar="DEG",
                   help="the ghost's yaw, degrees (default: --yaw when --ref-pitch is given)")
    p.add_argument("--overlay", action="store_true", help="write the angles (and references) into the image")
    p.add_argument("--quality", default="best", choices=tuple(QUALITIES),
                   help="best: shadows, reflections, anti-aliasing; fast: none of them (default: %(default)s)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.png", help="the image to write (replaced)")
    p.set_defaults(func=_snapshot)


def _snapshot(args) -> int:
    # imported when the command runs: the CLI imports every command module to build its parser
    import math


    for name in ("pitch", "yaw", "ref_pitch", "ref_yaw"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise UserError(f"--{name.replace('_', '-')} must be a finite angle in degrees, got {value}.")

    check_suffix(args.output, {".png": "a PNG image"})
    out_file(args.output)
    size = parse_size(args.size, even=False)
    ref = None
    if args.ref_pitch is not None or args.ref_yaw is not None:
        ref = (rad(args.pitch if args.ref_pitch is None else args.ref_pitch),
               rad(args.yaw if args.ref_yaw is None else args.ref_yaw))
    render_snapshot(rad(args.pitch), rad(args.yaw), args.output, params.load(args.params), camera=args.camera,
                    size=size, ref=ref, overlay=args.overlay, quality=args.quality)
    print(f"wrote {args.output} ({size[0]}x{size[1]}, camera {args.camera}, pitch {args.pitch:g} deg, "
          f"yaw {args.yaw:g} deg, rendered with {loaded_opengl_platform()})")
    return 0
