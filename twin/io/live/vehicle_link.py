"""``aero-twin vehicle --foxglove``: the vehicle's live view, parameters and commands in Foxglove.

:func:`attach` gives a :class:`~twin.io.mavlink.vehicle.Vehicle` a Foxglove server with

- the vehicle's log rows (true and measured state, applied volts, disturbance, armed, failsafe,
  latency, lateness) as the topics and schemas of its MCAP log (:class:`LiveRecorder`), every step;
- its MAVLink parameters as Foxglove parameters (:class:`~twin.io.live.tuning.ParamBridge`), and
  those of the controller flying it, learned and set over MAVLink as ``controller/NAME``
  (:class:`~twin.io.live.controller_params.ControllerParams`);
- services ``arm``, ``disarm`` and ``reset`` (JSON request and response).

Everything a client asks is carried out in the vehicle's own thread, between ticks (the vehicle
calls its ``between_ticks`` hooks from its housekeeping), by the vehicle's own MAVLink handlers:
a service call is handed to the vehicle as the COMMAND_LONG a ground station would send
(MAV_CMD_COMPONENT_ARM_DISARM, the twin's reset MAV_CMD_USER_1) on a link of its own that is not
the control link, from system 255, component 25 (:data:`FOXGLOVE_ID`). So the rules are the
MAVLink rules, from one place:

- **arming** from Foxglove is refused when the control link is signed (MAVLink 2 signing: only the
  signed control link arms), and allowed on an unsigned vehicle as from any ground station. The
  Foxglove WebSocket carries no signature and no authentication at all, so it is exactly as trusted
  as an unsigned ground-station link; letting it arm a signed vehicle would bypass the key. An armed
  vehicle then expects commands within CMD_TIMEOUT and the arming party's heartbeat: Foxglove sends
  no MAVLink heartbeat, so unless a controller takes over, the vehicle disarms (HB_TIMEOUT) as it
  does for a silent ground station.
- **disarming** is always accepted;
- **reset** is refused while armed; ``"arm": true`` in its request arms afterwards, by the arming rule.

The response says what the vehicle answered (``result``: the MAV_RESULT name) and its state after.
"""

from __future__ import annotations

import json
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from twin.io.live.controller_params import ControllerParams
from twin.io.live.mailbox import Mailbox, MailboxClosed
from twin.io.live.recorder import LiveRecorder, TeeRecorder
from twin.io.live.server import LiveServer
from twin.io.live.tuning import ParamBridge
from twin.io.mavlink import protocol as P
from twin.io.mavlink.frames import Frame

#: The MAVLink identity Foxglove's commands come from: a ground station's system id (255) and
#: MAV_COMP_ID_USER1.
FOXGLOVE_ID = (255, mavlink.MAV_COMP_ID_USER1)

_EMPTY = {"type": "object", "properties": {}, "additionalProperties": False}
_RESET = {"type": "object", "additionalProperties": False, "properties": {
    "theta_deg": {"type": "number", "description": "initial pitch, deg (default 0)"},
    "psi_deg": {"type": "number", "description": "initial yaw, deg (default 0)"},
    "theta_dot_deg_s": {"type": "number", "description": "initial pitch rate, deg/s (default 0)"},
    "psi_dot_deg_s": {"type": "number", "description": "initial yaw rate, deg/s (default 0)"},
    "arm": {"type": "boolean", "description": "arm after the reset (default false)"}}}
_RESPONSE = {"type": "object", "properties": {
    "accepted": {"type": "boolean"}, "result": {"type": "string"}, "armed": {"type": "boolean"},
    "failsafe": {"type": ["string", "null"]}, "step": {"type": "integer"}}}


class _ServiceLink:
    """Where the vehicle's answers to Foxglove's commands go (its COMMAND_ACK): not a MAVLink link."""

    name = "foxglove"
    signed = False

    def __init__(self):
        self.sent: list = []

    def send(self, *msgs) -> None:
        self.sent.extend(msgs)


class VehicleLink:
    """A vehicle's Foxglove server (see the module docstring); :func:`attach` builds it."""

    def __init__(self, vehicle, host: str, port: int, model_xml: str | None = None):
        self.vehicle = vehicle
        self.mailbox = Mailbox()
        self.controller = ControllerParams(vehicle, self.mailbox, FOXGLOVE_ID,
                                           publish=lambda values: self.bridge.publish(values),
                                           status=lambda text, level: self.server.status(text, level))
        self.bridge = ParamBridge(vehicle.params, self.mailbox, remote=self.controller)
        self.server = LiveServer(host, port, name="aero-twin vehicle", listener=self.bridge,
                                 services=self._services())
        self.bridge.live = self.server
        self.recorder = LiveRecorder(self.server, model_xml=model_xml)
        vehicle.recorder = TeeRecorder(vehicle.recorder, self.recorder) if vehicle.recorder else self.recorder
        vehicle.between_ticks.append(self._between_ticks)
        vehicle.also_handle(mavlink.MAVLINK_MSG_ID_HEARTBEAT, self.controller.on_heartbeat)
        vehicle.also_handle(mavlink.MAVLINK_MSG_ID_PARAM_VALUE, self.controller.on_param_value)
        vehicle.also_handle(mavlink.MAVLINK_MSG_ID_STATUSTEXT, self.controller.on_statustext)

    def _between_ticks(self) -> None:
        self.mailbox.run_pending()
        self.bridge.poll_changes()
        self.controller.tick()

    def close(self) -> None:
        self.mailbox.close("the vehicle has stopped")
        self.controller.close()
        self.server.stop()

    # -- services ----------------------------------------------------------------------------------
    def _services(self):
        from foxglove import MessageSchema, Schema, Service, ServiceSchema

        def schema(name, body):
            return MessageSchema(encoding="json", schema=Schema(name=name, encoding="jsonschema",
                                                               data=json.dumps(body).encode()))

        def service(name, request, handler):
            return Service(name, schema=ServiceSchema(f"aero_twin.{name}", request=schema(f"aero_twin.{name}.Request", request),
                                                      response=schema("aero_twin.CommandResult", _RESPONSE)),
                           handler=handler)

        return [service("arm", _EMPTY, lambda req: self._call(req, self._arm_msg(True))),
                service("disarm", _EMPTY, lambda req: self._call(req, self._arm_msg(False))),
                service("reset", _RESET, lambda req: self._call(req, self._reset_msg(req)))]

    @staticmethod
    def _arm_msg(arm: bool):
        return lambda body: P.arm_message(arm)

    @staticmethod
    def _reset_msg(req):
        def build(body):
            x = [body.get(k, 0.0) for k in ("theta_deg", "psi_deg", "theta_dot_deg_s", "psi_dot_deg_s")]
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in x):
                raise ValueError(f"reset: the initial state must be finite numbers, got {x}")
            msg = P.reset_message(np.radians(np.array(x, dtype=float)))
            msg.param7 = 1.0 if body.get("arm") is True else 0.0
            return msg
        return build

    def _call(self, request, build) -> bytes:
        """Decode the JSON request, hand the command to the vehicle in its thread, answer in JSON."""
        body = json.loads(bytes(request.payload) or b"{}") if request.payload else {}
        if not isinstance(body, dict):
            raise ValueError("the request must be a JSON object")
        msg = build(body)
        try:
            return json.dumps(self.mailbox.call(lambda: self._command(msg))).encode()
        except MailboxClosed as exc:
            raise RuntimeError(f"the vehicle did not take the command: {exc}") from None

    def _command(self, msg) -> dict:
        """The vehicle's thread: the command as from a ground station on a link of its own."""
        v = self.vehicle
        link = _ServiceLink()
        frame = Frame(raw=b"", msg=msg, msgid=msg.get_msgId(), sysid=FOXGLOVE_ID[0], compid=FOXGLOVE_ID[1], seq=0,
                      signed=False, version=2)
        v._on_command_long(link, frame)       # the MAVLink handler itself: the same rules, one place
        acks = [m for m in link.sent if m.get_type() == "COMMAND_ACK"]
        result = acks[-1].result if acks else None
        names = mavlink.enums["MAV_RESULT"]
        return {"accepted": result == mavlink.MAV_RESULT_ACCEPTED,
                "result": names[result].name if result in names else "NO_ANSWER",
                "armed": bool(v.armed), "failsafe": v.failsafe, "step": int(v.step_index)}


def attach(vehicle, host: str, port: int, model_xml: str | None = None) -> VehicleLink:
    """Serve ``vehicle`` in Foxglove on ``host:port``; call before ``vehicle.serve()``, and
    ``close()`` the result after it. ``model_xml``: the MJCF whose geometry the 3D scene draws."""
    return VehicleLink(vehicle, host, port, model_xml)
