"""A lockstep vehicle on loopback (in a thread): equivalence, arming, parameters, signing, garbage, routing."""

import contextlib
import hashlib
import math
import os
import random
import threading
import time

import numpy as np
import pytest
from conftest import PD
from pymavlink.dialects.v20 import common as mavlink

from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.sim.loop import run_loop
from twin.io.mavlink import protocol as P
from twin.io.mavlink.frames import FrameParser
from twin.io.mavlink.channel import open_channel
from twin.io.mavlink.waits import wait
from twin.io.mavlink.remote_plant import RemotePlant
from twin.io.mavlink.vehicle import Vehicle
from twin.plants.plant_registry import make_plant
from twin.core.reference import AxisSignal, Reference

PAPER = paramsets.load("paper")
REF = Reference(AxisSignal("cos", math.radians(10), 1.0), AxisSignal("sin", math.radians(45), 0.25))
KEY = hashlib.sha256(b"test stand").digest()




def analytic_factory(dt=1e-3):
    return lambda d, r: make_plant("analytic", PAPER, control_period=dt, disturbance=d, realism=r)


@contextlib.contextmanager
def vehicle_thread(key=None, gcs_port=None, gcs_url=None, **kw):
    """A lockstep analytic vehicle on an ephemeral loopback port, served in a thread for at most 60 s."""
    control = open_channel("udpin:127.0.0.1:0", "control", *P.VEHICLE_ID, key=key, link_id=1)
    gcs_url = gcs_url or (f"udpout:127.0.0.1:{gcs_port}" if gcs_port else None)
    gcs = [open_channel(gcs_url, "gcs0", *P.VEHICLE_ID)] if gcs_url else []
    kw.setdefault("mode", "lockstep")
    veh = Vehicle(analytic_factory(), control, gcs, **kw)
    th = threading.Thread(target=veh.serve, kwargs={"duration_s": 60.0}, daemon=True)
    th.start()
    try:
        yield veh, control.link.address[1]
    finally:
        veh.stop()
        th.join(5.0)
        for ch in [control, *gcs]:
            ch.close()
        assert not th.is_alive()


def remote(port, key=None, **kw):
    ch = open_channel(f"udpout:127.0.0.1:{port}", "control", *P.CONTROLLER_ID, key=key)
    return RemotePlant(ch, connect_timeout_s=kw.pop("connect_timeout_s", 5.0), **kw), ch


def test_lockstep_run_equals_the_in_process_run():
    with vehicle_thread() as (veh, port):
        plant, ch = remote(port)
        try:
            assert plant.mode == "lockstep" and plant.control_period == 1e-3 and plant.v_max == PAPER.v_max
            over = run_loop(plant, PD(), REF, 0.5, initial_state=[0.1, -0.2, 0.0, 0.0])
        finally:
            plant.close()
            ch.close()
        assert veh.stats.steps == 500 and not veh.armed
    local = run_loop(make_plant("analytic", PAPER, control_period=1e-3), PD(), REF, 0.5,
                     initial_state=[0.1, -0.2, 0.0, 0.0])
    a, b = over.recording, local.recording
    assert a.channels == b.channels and a.data.shape == b.data.shape
    np.testing.assert_allclose(a.data, b.data, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(a["v_p"])) > 5.0          # the run did drive the rotors


def test_disarmed_vehicle_applies_nothing_and_arming_is_acknowledged():
    with vehicle_thread() as (veh, port):
        plant, ch = remote(port)
        try:
            m0 = veh.measurement
            assert not veh.armed and np.all(veh.applied_volts() == 0.0)
            for _ in range(5):                                   # commands while disarmed
                ch.send(P.command_message(veh.stamp, [10.0, 10.0], 24.0))
            assert plant.arm(True)
            deadline = time.monotonic() + 2
            while not veh.armed and time.monotonic() < deadline:
                time.sleep(0.01)
            assert veh.armed and veh.stats.rejected["disarmed"] == 5 and veh.stats.steps == 0
            assert veh.measurement is m0
            assert plant.arm(False) and not veh.armed
            end = time.monotonic() + 2.0                        # the HEARTBEAT that says so
            while plant.vehicle_armed and time.monotonic() < end:
                plant.poll()
                time.sleep(0.005)
            assert plant.vehicle_armed is False
        finally:
            ch.close()


def test_vehicle_parameters_set_refuse_and_echo():
    with vehicle_thread() as (veh, port):
        plant, ch = remote(port)
        try:
            assert plant.set_vehicle_param("VOLT_MAX", 12.0) == 12.0 and veh.volt_max == 12.0
            assert plant.set_vehicle_param("VOLT_MAX", 30.0) == 12.0      # above the plant's 24 V: refused
            assert plant.set_vehicle_param("VOLT_MAX", math.nan) == 12.0
            assert plant.set_vehicle_param("CTRL_RATE", 500.0) == 1000.0  # read-only
            assert plant.set_vehicle_param("DIST_PITCH", 0.5) == 0.5 and veh.disturbance.pitch == 0.5
            assert not veh.plant.disturbance.active                      # in force only while armed
            assert plant.set_vehicle_param("REAL_ENC_P", 2048.5) == 0.0   # not a whole number
            assert veh.params.refused >= 4 and veh.volt_max == 12.0      # (a refused set may be resent once)
            plant.reset([0.0, 0.0, 0.0, 0.0])
            m = plant.step([24.0, -24.0])                                # clamped to the new limit
            np.testing.assert_allclose(m.volts, [12.0, -12.0])
        finally:
            plant.close()
            ch.close()


def test_meas_accel_says_whether_aero_meas_carries_the_true_acceleration():
    with vehicle_thread() as (veh, port):
        plant, ch = remote(port)
        try:
            assert plant.vehicle_params["MEAS_ACCEL"] == 1.0               # on by default, as before
            first = plant.reset([0.1, 0.0, 0.0, 0.0])
            with_accel = plant.step([3.0, -2.0])
            assert first.accel is not None and with_accel.accel is not None
            assert plant.set_vehicle_param("MEAS_ACCEL", 0.0) == 0.0 and not veh.plant.report_accel
            assert plant.step([3.0, -2.0]).accel is None                    # from the next step
            plant.close()
            assert plant.reset([0.1, 0.0, 0.0, 0.0]).accel is None          # and after a reset (a new plant)
            assert plant.step([3.0, -2.0]).accel is None
            assert plant.set_vehicle_param("MEAS_ACCEL", 1.0) == 1.0
            again = plant.step([3.0, -2.0])
            assert again.accel is not None and np.all(np.isfinite(again.accel))
        finally:
            plant.close()
            ch.close()


def test_signed_control_link_accepts_the_key_and_rejects_unsigned_and_wrong_keys():
    with vehicle_thread(key=KEY) as (veh, port):
        plant, ch = remote(port, key=KEY)
        try:
            run_loop(plant, PD(), REF, 0.05)
        finally:
            plant.close()
            ch.close()
        assert veh.stats.steps == 50
        sig = veh.control.verifier.counters
        good_before = sig.good
        for key in (None, hashlib.sha256(b"wrong").digest()):
            with pytest.raises(UserError, match="no vehicle answered"):
                remote(port, key=key, connect_timeout_s=0.5)
        raw = open_channel(f"udpout:127.0.0.1:{port}", "x", *P.CONTROLLER_ID)
        for _ in range(20):
            raw.send(P.command_message(veh.stamp, [5.0, 5.0], 24.0))
        raw.close()
        time.sleep(0.2)
        assert veh.stats.steps == 50 and sig.good == good_before
        assert sig.unsigned >= 20 and sig.bad_signature >= 1
        bad_before = sig.bad_signature
        forger = open_channel(f"udpout:127.0.0.1:{port}", "x", *P.CONTROLLER_ID, key=hashlib.sha256(b"wrong").digest())
        for _ in range(20):        # the per-step command, signed with the wrong key: never reaches the plant
            forger.send(P.command_prepacked(veh.stamp, [5.0, 5.0], 24.0))
        forger.close()
        time.sleep(0.2)
        assert veh.stats.steps == 50 and sig.good == good_before and sig.bad_signature == bad_before + 20


def test_commands_not_for_the_vehicle_alone_are_still_routed():
    """The per-step command's short cut in Vehicle._dispatch is only for commands addressed to (1, 1)."""
    def frame(msg, sysid, compid):
        return FrameParser().feed(msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)))[0]
    control = open_channel("udpin:127.0.0.1:0", "control", *P.VEHICLE_ID, link_id=1)
    with socket_gcs() as (gcs, gcs_port):
        out = open_channel(f"udpout:127.0.0.1:{gcs_port}", "gcs0", *P.VEHICLE_ID)
        veh = Vehicle(analytic_factory(), control, [out])
        try:
            veh._dispatch(out, frame(mavlink.MAVLink_heartbeat_message(2, 0, 0, 0, 4, 3), 7, 1))  # (7, 1) lives there
            veh._dispatch(control, frame(P.command_message(veh.stamp, [1.0, 1.0], 24.0, target=(7, 1)), 1, 191))
            got = await_message(gcs, "SET_ACTUATOR_CONTROL_TARGET")
            assert (got.target_system, got.target_component) == (7, 1)
            assert veh.stats.rejected["disarmed"] == 0         # not for the vehicle: not acted upon
            veh._dispatch(control, frame(P.command_message(veh.stamp, [1.0, 1.0], 24.0, target=(0, 0)), 1, 191))
            got = await_message(gcs, "SET_ACTUATOR_CONTROL_TARGET")
            assert (got.target_system, got.target_component) == (0, 0)
            assert veh.stats.rejected["disarmed"] == 1         # a broadcast: forwarded and acted upon (disarmed)
            forwarded = veh.router.forwarded
            veh._dispatch(control, frame(P.command_message(veh.stamp, [1.0, 1.0], 24.0), 1, 191))
            assert veh.stats.rejected["disarmed"] == 2 and veh.router.forwarded == forwarded
            assert (1, 191) in veh.router._seen[id(control)]   # its source is learned all the same
            veh._dispatch(out, frame(P.command_message(veh.stamp, [1.0, 1.0], 24.0), 255, 190))
            assert veh.stats.rejected["not_control_link"] == 1
        finally:
            veh.plant.close()
            control.close()
            out.close()


def test_only_the_signed_link_may_arm():
    with socket_gcs() as (gcs, gcs_port):
        with vehicle_thread(key=KEY, gcs_port=gcs_port) as (veh, port):
            await_message(gcs, "HEARTBEAT")       # the vehicle streams to us: now we know where it is
            gcs.send(P.arm_message(True))
            ack = await_message(gcs, "COMMAND_ACK")
            assert ack.result == mavlink.MAV_RESULT_DENIED and not veh.armed


def test_ten_thousand_random_or_corrupted_datagrams_change_nothing():
    rng = random.Random(1234)
    with vehicle_thread() as (veh, port):
        plant, ch = remote(port)
        try:
            plant.reset([0.05, 0.0, 0.0, 0.0])      # armed, lockstep: any accepted command would step it
            steps, m = veh.stats.steps, veh.measurement
            sock = open_channel(f"udpout:127.0.0.1:{port}", "fuzz", *P.CONTROLLER_ID)
            good = P.command_message(veh.stamp, [20.0, -20.0], 24.0).pack(sock.mav)
            bad_values = [P.command_message(veh.stamp, [0, 0], 24.0) for _ in range(3)]
            bad_values[0].controls = [math.nan] + [0.0] * 7
            bad_values[1].controls = [3.0, 0.0] + [0.0] * 6
            bad_values[2].group_mlx = 1
            for i in range(10_000):
                kind = i % 4
                if kind == 0:
                    data = os.urandom(rng.randrange(1, 300))
                elif kind == 1:
                    data = bytearray(good)
                    for _ in range(rng.randrange(1, 4)):
                        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
                    if data == good:                      # two flips of one bit undo each other
                        data[5] ^= 0x10
                    data = bytes(data)
                elif kind == 2:
                    data = bytes([0xFD]) + os.urandom(rng.randrange(0, 280))
                else:
                    data = bad_values[i % 3].pack(sock.mav)
                sock.link.write(data)
                if i % 500 == 0:
                    time.sleep(0.005)     # let the vehicle drain its socket: we test its parser, not its buffer
            sock.close()
            time.sleep(0.3)
            assert veh.stats.steps == steps and veh.measurement is m and veh.armed
            assert veh.stats.rejected["non_finite"] + veh.stats.rejected["out_of_range"] \
                + veh.stats.rejected["bad_group"] >= 1000
            assert veh.control.parser.counters.rejected >= 5000
            # still serving: a parameter read and a real step
            assert plant.set_vehicle_param("GCS_RATE", 10.0) == 10.0
            m1 = plant.step([1.0, 1.0])
            assert veh.stats.steps == steps + 1 and m1.t == pytest.approx(1e-3)
        finally:
            plant.close()
            ch.close()


def test_lost_controller_heartbeat_disarms_with_a_failsafe():
    with vehicle_thread(heartbeat_timeout_s=0.5) as (veh, port):
        raw = open_channel(f"udpout:127.0.0.1:{port}", "silent", *P.CONTROLLER_ID)
        try:
            raw.send(P.arm_message(True))           # arms, then never sends a heartbeat
            deadline = time.monotonic() + 2.0
            while not veh.armed and time.monotonic() < deadline:
                time.sleep(0.01)
            assert veh.armed
            while veh.armed and time.monotonic() < deadline + 2.0:
                time.sleep(0.02)
            assert not veh.armed and veh.failsafe and "heartbeat" in veh.failsafe
            assert np.all(veh.applied_volts() == 0.0)
            assert veh.heartbeat_message().system_status == mavlink.MAV_STATE_CRITICAL
            raw.send(P.arm_message(True))           # a re-arm clears the failsafe
            t = time.monotonic() + 2.0
            while not veh.armed and time.monotonic() < t:
                time.sleep(0.01)
            assert veh.armed and veh.failsafe is None
        finally:
            raw.send(P.arm_message(False))
            raw.close()


# -- a ground station on the vehicle's GCS link ------------------------------------------------------
@contextlib.contextmanager
def socket_gcs():
    ch = open_channel("udpin:127.0.0.1:0", "gcs", 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    try:
        yield ch, ch.link.address[1]
    finally:
        ch.close()


def await_message(ch, mtype, timeout=3.0, pump=None, where=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pump:
            pump()
        for f in ch.receive():
            if f.msg.get_type() == mtype and (where is None or where(f)):
                return f.msg
        wait([ch], 0.01)
    raise AssertionError(f"no {mtype} within {timeout} s")


def test_ground_station_sees_the_vehicle_and_the_controller_and_tunes_it():
    from controllers.learning import LearningController
    from twin.io.mavlink.tunables import controller_table
    ctl = LearningController(paramsets.load("paper"), 1e-3)
    with socket_gcs() as (gcs, gcs_port):
        with vehicle_thread(gcs_port=gcs_port) as (veh, port):
            plant, ch = remote(port, tunables=controller_table(ctl))
            try:
                hb = await_message(gcs, "HEARTBEAT", pump=plant.poll, where=lambda f: f.compid == 1)
                assert hb.type == mavlink.MAV_TYPE_HELICOPTER and hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
                plant._next_heartbeat = 0.0
                await_message(gcs, "HEARTBEAT", pump=plant.poll, where=lambda f: f.compid == 191)
                gcs.send(mavlink.MAVLink_param_request_list_message(1, 191))
                names = set()
                end = time.monotonic() + 3
                while time.monotonic() < end and len(names) < len(plant.server.table):
                    plant.poll()
                    names |= {f.msg.param_id for f in gcs.receive() if f.msg.get_type() == "PARAM_VALUE"
                              and f.compid == 191}
                    time.sleep(0.005)
                assert {"K_P1", "KDES_P1", "ALPHA_P1", "ALPHA_YD"} <= names
                gcs.send(mavlink.MAVLink_param_set_message(1, 191, b"ALPHA_P1", 2.5, 9))
                echo = await_message(gcs, "PARAM_VALUE", pump=plant.poll, where=lambda f: f.msg.param_id == "ALPHA_P1")
                assert echo.param_value == 2.5
                assert ctl.config.pitch.alpha_1 == 2.5 and ctl.config.yaw.alpha_1 == 1.0
                gcs.send(mavlink.MAVLink_param_set_message(1, 191, b"ALPHA_P1", -1.0, 9))
                echo = await_message(gcs, "PARAM_VALUE", pump=plant.poll, where=lambda f: f.msg.param_id == "ALPHA_P1")
                assert echo.param_value == 2.5 and ctl.config.pitch.alpha_1 == 2.5
                gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"VOLT_MAX", -1))
                v = await_message(gcs, "PARAM_VALUE", pump=plant.poll, where=lambda f: f.compid == 1)
                assert v.param_id == "VOLT_MAX" and v.param_value == 24.0
            finally:
                ch.close()


def test_a_ground_station_joining_an_idle_lockstep_vehicle_sees_its_attitude():
    """Nobody steps the vehicle, so nothing is published per step; the attitude still comes once a
    second with the heartbeat, for a ground station that connects late (MAVProxy's 'status')."""
    with vehicle_thread(gcs_url="tcpin:127.0.0.1:0") as (veh, port):
        time.sleep(0.3)                      # its start-up publish has gone out to nobody
        tcp_port = veh.gcs[0].link.address[1]
        gcs = open_channel(f"tcp:127.0.0.1:{tcp_port}", "gcs", 255, 190)
        try:
            att = await_message(gcs, "ATTITUDE", timeout=3.0)
            assert att.pitch == 0.0 and att.yaw == 0.0 and veh.step_index == 0
        finally:
            gcs.close()


def test_a_ground_station_over_tcp():
    with vehicle_thread(gcs_url="tcpin:127.0.0.1:0") as (veh, port):
        tcp_port = veh.gcs[0].link.address[1]
        gcs = open_channel(f"tcp:127.0.0.1:{tcp_port}", "gcs", 255, 190)
        try:
            hb = await_message(gcs, "HEARTBEAT", where=lambda f: f.compid == 1)
            assert hb.type == mavlink.MAV_TYPE_HELICOPTER
            gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"CMD_TIMEOUT", -1))
            v = await_message(gcs, "PARAM_VALUE")
            assert v.param_id == "CMD_TIMEOUT" and abs(v.param_value - 0.05) < 1e-7
        finally:
            gcs.close()


@pytest.mark.parametrize("use_pyserial", [False, True])
def test_a_ground_station_over_a_serial_line(monkeypatch, use_pyserial):
    """The vehicle's GCS link on a pseudo-terminal: what a radio or a USB serial cable looks like."""
    import sys
    import tty
    if use_pyserial:
        pytest.importorskip("serial")
    else:
        monkeypatch.setitem(sys.modules, "serial", None)      # the POSIX tty path, without pyserial
    master, slave = os.openpty()
    tty.setraw(master)
    try:
        with vehicle_thread(gcs_url=f"{os.ttyname(slave)},115200") as (veh, port):
            from twin.io.mavlink.frames import FrameParser
            parser = FrameParser(stream=True)
            os.set_blocking(master, False)

            def frames(timeout=3.0):
                end = time.monotonic() + timeout
                while time.monotonic() < end:
                    try:
                        data = os.read(master, 4096)
                    except BlockingIOError:
                        time.sleep(0.01)
                        continue
                    for f in parser.feed(data):
                        yield f
            hb = next(f for f in frames() if f.msgid == 0 and f.compid == 1)
            assert hb.msg.type == mavlink.MAV_TYPE_HELICOPTER
            req = mavlink.MAVLink_param_request_read_message(1, 1, b"VOLT_MAX", -1).pack(
                mavlink.MAVLink(None, 255, 190))
            os.write(master, req[:5])                           # a byte stream: split anywhere
            time.sleep(0.02)
            os.write(master, req[5:])
            v = next(f for f in frames() if f.msgid == mavlink.MAVLINK_MSG_ID_PARAM_VALUE)
            assert v.msg.param_id == "VOLT_MAX" and v.msg.param_value == 24.0
    finally:
        os.close(master)
        os.close(slave)


def test_a_new_controller_takes_over_a_vehicle_left_armed():
    with vehicle_thread() as (veh, port):
        old = open_channel(f"udpout:127.0.0.1:{port}", "old", *P.CONTROLLER_ID)
        old.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3), P.arm_message(True))
        end = time.monotonic() + 2.0
        while not veh.armed and time.monotonic() < end:
            time.sleep(0.01)
        old.close()                                        # gone without disarming
        assert veh.armed
        plant, ch = remote(port)
        try:
            res = run_loop(plant, PD(), REF, 0.05)
        finally:
            plant.close()
            ch.close()
        assert res.completed and veh.stats.steps == 50 and not veh.armed


@pytest.mark.parametrize("kind, realism", [
    ("mujoco", None),
    ("mujoco", "realistic"),
    ("analytic", "realistic"),
])
def test_the_compiled_plant_step_gives_the_python_plants_measurements(kind, realism):
    # The vehicle steps its plant through the compiled loop's C (twin.sim.kernel.stepper); every
    # field of every measurement must be the Python plant's, through a disturbance switched on by
    # time, one changed between steps (as DIST_* parameters do), MEAS_ACCEL turned off and a reset.
    from twin.plants.plant_base import Disturbance
    from twin.plants.sensors import Realism
    from twin.sim.kernel.stepper import CompiledPlant
    real = Realism(encoder_counts=(2048, 4096), rate_from_encoder=True, noise_std_rad=1e-3, seed=7,
                   rotor_tau_s=0.01) if realism else Realism()
    dist = Disturbance("acceleration", 0.5, -0.3, start_s=0.05)

    def plant():
        return make_plant(kind, PAPER, control_period=1e-3, disturbance=dist, realism=real)
    py, c = plant(), CompiledPlant(plant())
    assert c.engine == "compiled" and c.name == py.name and c.params == py.params
    rng = np.random.default_rng(3)
    for x0 in ([0.1, -0.2, 0.0, 0.0], [0.0, 0.3, 0.5, -0.1]):
        a, b = py.reset(x0), c.reset(x0)
        np.testing.assert_array_equal(a.angles, b.angles)
        for k in range(300):
            if k == 150:
                for p in (py, c):
                    p.disturbance = Disturbance("torque", 0.02, 0.01)
            if k == 220:
                for p in (py, c):
                    p.report_accel = False
            v = rng.uniform(-24, 24, 2)
            a, b = py.step(v), c.step(v)
            assert a.t == b.t
            for f in ("angles", "rates", "state", "volts", "accel", "disturbance", "rotor_speeds"):
                x, y = getattr(a, f), getattr(b, f)
                assert (x is None) == (y is None), f
                if x is not None:
                    np.testing.assert_allclose(x, y, rtol=0, atol=1e-12, err_msg=f"{f} at step {k}")
        for p in (py, c):
            p.report_accel = True
    assert np.any(a.disturbance != 0.0)
    c.close()
    py.close()


def test_one_stale_disarmed_heartbeat_after_the_reset_is_not_a_disarm_but_a_second_one_or_a_disarmed_step_is():
    from twin.io.mavlink.remote_plant import VehicleStopped
    disarmed = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0,
                                                 mavlink.MAV_STATE_STANDBY, 3)
    armed = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC,
                                              mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0, mavlink.MAV_STATE_ACTIVE, 3)
    with vehicle_thread() as (veh, port):
        plant, ch = remote(port)
        try:
            plant.reset([0.0, 0.0, 0.0, 0.0])
            plant._on_heartbeat(disarmed)            # as if sent before the reset: the run goes on
            plant.step(np.zeros(2))
            plant._on_heartbeat(armed)
            plant._on_heartbeat(disarmed)
            with pytest.raises(VehicleStopped, match="disarmed during the run"):
                plant._on_heartbeat(disarmed)
            plant.reset([0.0, 0.0, 0.0, 0.0])
            veh.disarm("by the test")                # the vehicle really disarms: the next step says so
            with pytest.raises(VehicleStopped, match="disarmed during the run"):
                plant.step(np.zeros(2))
        finally:
            plant.close()
            ch.close()
