"""The lockstep's per-step frames packed and read in C (``step_codec.c``), with the Python path beside it.

A lockstep step carries two frames, the controller's command (SET_ACTUATOR_CONTROL_TARGET) and the
vehicle's measurement (DEBUG_FLOAT_ARRAY ``AERO_MEAS``), and each side packs one and reads the
other. In Python those four cost about as much as the plant's step and the controller's law
together (docs/performance.md §4.2). This module does them in a small CPython extension, built like
the compiled loop (:mod:`twin.sim.kernel.build`): on first use (or by ``scripts/setup``) with the
machine's C compiler against this Python's headers, cached per user beside the kernel, rebuilt when
the source, flags, compiler or Python change.

The C is a second copy of :mod:`twin.io.mavlink.protocol`'s encoding for the plain case only. Each
function here returns None where the frame or the values are anything else (a signed link, a value
beyond float32, a non-finite voltage, a frame that is not exactly one such message, a command the
vehicle must refuse); the callers then take the Python path, which does what it always did. So
the C never decides a refusal, and tests/test_step_codec.py checks that both paths give the same
bytes and the same values (and pymavlink's bytes).

``AERO_TWIN_STEP_CODEC=python`` turns the C off (the bench's comparison, the tests of the Python path);
``c``, the default, uses it where it builds. Without a compiler or Python headers the Python path is
used and :data:`ENGINE` says so.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys
import sysconfig
from importlib import resources
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from twin.io.mavlink import protocol as P
from twin.io.mavlink.frames import _ACTUATOR_SIZE, _FLOAT_ARRAY_SIZE
from twin.sim.kernel.build import cached_library, compile_into

SOURCE = resources.files(__package__).joinpath("step_codec.c")
CFLAGS = ("-O2", "-std=c11", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Werror",
          "-fvisibility=hidden")
#: The environment variable that turns the C path off (value ``python``).
ENV = "AERO_TWIN_STEP_CODEC"


class CodecUnavailable(RuntimeError):
    """The extension cannot be built or loaded here; the message says why in one sentence."""


def library_path() -> Path:
    """Where the extension for this source, compiler and Python is (or would be) cached."""
    return cached_library("step_codec", SOURCE.read_bytes(), " ".join(CFLAGS).encode(), sys.version.encode(),
                          str(sysconfig.get_config_var("EXT_SUFFIX")).encode())


def build(force: bool = False) -> Path:
    """Compile the extension if it is not cached yet; return its path.

    Raises
    ------
    CodecUnavailable
        No compiler, no Python headers, an unwritable cache, or a compiler error (its first line).
    """
    out = library_path()
    if out.is_file() and not force:
        return out
    include = sysconfig.get_paths()["include"]
    if not os.path.isfile(os.path.join(include, "Python.h")):
        raise CodecUnavailable(f"this Python's headers are not installed (no Python.h in {include}).")
    return compile_into(out, SOURCE, [*CFLAGS, f"-I{include}"], ["-lm"], "the step codec", CodecUnavailable)


def load():
    """The configured extension module (built first if needed).

    Raises
    ------
    CodecUnavailable
        As :func:`build`, or when the library does not load.
    """
    path = build()
    loader = importlib.machinery.ExtensionFileLoader("_step_codec", str(path))
    spec = importlib.util.spec_from_file_location("_step_codec", str(path), loader=loader)
    try:
        mod = importlib.util.module_from_spec(spec)
        loader.exec_module(mod)
    except ImportError as exc:
        raise CodecUnavailable(f"cannot load the step codec {path}: {exc}.") from exc
    mod.configure(mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
                  mavlink.MAVLink_set_actuator_control_target_message.crc_extra, _ACTUATOR_SIZE,
                  mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY, mavlink.MAVLink_debug_float_array_message.crc_extra,
                  _FLOAT_ARRAY_SIZE, P.MEAS_NAME.encode(), len(P.MEAS_LAYOUT), P.FLAG_STATE, P.FLAG_ACCEL,
                  P.FLAG_DIST, P.MAX_REMAINDER)
    return mod


def _loaded():
    asked = os.environ.get(ENV, "").strip().lower()
    if asked == "python":
        return None, "python (AERO_TWIN_STEP_CODEC=python)"
    if asked not in ("", "c"):
        print(f"aero-twin: {ENV} must be 'c' or 'python', not {os.environ[ENV]!r}; using c where it builds.",
              file=sys.stderr, flush=True)
    try:
        return load(), "c"
    except CodecUnavailable as exc:
        return None, f"python ({exc})"


_C, _WHY = _loaded()
#: Who packs and reads the per-step frames in this process: ``"c"`` or ``"python"``.
ENGINE = "c" if _C is not None else "python"
#: :data:`ENGINE` with the reason when it is Python (for a record of what ran).
ENGINE_DETAIL = _WHY


# -- the four per-step operations: C where it applies, else the Python path -------------------------
def pack_measurement(ch, step: int, m, time_usec: int, flags: int) -> bytes:
    """The AERO_MEAS frame for channel ``ch`` (:func:`protocol.measurement_message` packed by
    ``ch.pack``: ``ch``'s ids, next sequence number and signature)."""
    if _C is not None and ch.key is None:
        mav = ch.mav
        buf = _C.pack_measurement(mav.seq, mav.srcSystem, mav.srcComponent, time_usec, step, flags, m.angles,
                                  m.rates, m.state, m.volts, m.accel, m.disturbance)
        if buf is not None:
            mav.seq = (mav.seq + 1) & 0xFF
            return buf
    return ch.pack(P.measurement_message(step, m, time_usec, flags))


def pack_command(ch, time_usec: int, volts, v_max: float, target) -> bytes:
    """The command frame for channel ``ch`` (:func:`protocol.command_prepacked` packed by ``ch.pack``);
    ``volts`` is the pair of Python floats, V (the caller keeps it to resend)."""
    if _C is not None and ch.key is None:
        mav = ch.mav
        v0, v1 = volts
        buf = _C.pack_command(mav.seq, mav.srcSystem, mav.srcComponent, time_usec, v0, v1, v_max, target[0],
                              target[1])
        if buf is not None:
            mav.seq = (mav.seq + 1) & 0xFF
            return buf
    return ch.pack(P.command_prepacked(time_usec, volts, v_max, target))


#: ``read_measurement(frame, sysid, compid, out)``: ``(time_usec, step, flags)`` with the 16 doubles of
#: :data:`protocol.MEAS_LAYOUT` in ``out``, or None (not a plain AERO_MEAS from that sender: take the
#: general path). None when the C path is off.
read_measurement = _C.read_measurement if _C is not None else None
#: ``read_command(frame, target_system, target_component)``: ``(sysid, compid, time_usec, u0, u1)`` of a
#: command the vehicle accepts as it is, or None (take the general path). None when the C path is off.
read_command = _C.read_command if _C is not None else None


def main() -> int:
    """``python -m twin.io.mavlink.step_codec``: build the extension now (``scripts/setup`` does), print its path."""
    try:
        print(build())
    except CodecUnavailable as exc:
        print(f"step codec: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
