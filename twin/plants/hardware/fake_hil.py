"""A stand-in for Quanser's ``quanser.hardware.HIL`` card, with the methods the AERO backend uses.

It keeps what was written (analog voltages, digital enables, watchdog state) and serves encoder
counts and velocities that a test sets, so :class:`twin.plants.hardware.quanser.QuanserPlant` can be
checked without a stand: conversions, clamping, 0 V on every exit path, the watchdog.
Channel arguments follow the real API: ``(channels, num_channels, buffer)``.
"""

from __future__ import annotations


class FakeHILError(Exception):
    """What the fake raises when told to fail (like Quanser's HILError)."""

    def get_error_message(self) -> str:
        return str(self)


class FakeHIL:
    """A HIL card in memory.

    Attributes
    ----------
    analog : dict
        Last voltage written per analog channel.
    analog_log : list of dict
        Every analog write, in order.
    digital : dict
        Last state per digital channel.
    encoder : dict
        Counts per encoder channel (set by the test; ``set_encoder_counts`` writes them).
    other : dict
        Values per "other" channel (velocities, counts/s).
    watchdog_timeout : float or None
        Set by ``watchdog_start``.
    expired : bool
        If True, ``watchdog_reload`` reports an expiry (False) and the analog outputs go to the
        expiration state.
    closed : bool
    fail_on_write : bool
        Make ``write_analog`` raise (an exit path under a card error).
    """

    def __init__(self):
        self.analog: dict[int, float] = {}
        self.analog_log: list[dict] = []
        self.digital: dict[int, int] = {}
        self.encoder: dict[int, int] = {}
        self.other: dict[int, float] = {}
        self.expiration: dict[int, float] = {}
        self.watchdog_timeout = None
        self.watchdog_reloads = 0
        self.expired = False
        self.closed = False
        self.fail_on_write = False

    def _check_open(self):
        if self.closed:
            raise FakeHILError("card is closed")

    def write_analog(self, channels, num_channels, buffer):
        self._check_open()
        if self.fail_on_write:
            raise FakeHILError("write failed")
        if self.expired:
            raise FakeHILError("watchdog expired: outputs locked")
        for c, v in zip(list(channels)[:num_channels], list(buffer)[:num_channels]):
            self.analog[int(c)] = float(v)
        self.analog_log.append(dict(self.analog))

    def write_digital(self, channels, num_channels, buffer):
        self._check_open()
        for c, v in zip(list(channels)[:num_channels], list(buffer)[:num_channels]):
            self.digital[int(c)] = int(v)

    def read_encoder(self, channels, num_channels, buffer):
        self._check_open()
        for i, c in enumerate(list(channels)[:num_channels]):
            buffer[i] = self.encoder.get(int(c), 0)

    def read_other(self, channels, num_channels, buffer):
        self._check_open()
        for i, c in enumerate(list(channels)[:num_channels]):
            buffer[i] = self.other.get(int(c), 0.0)

    def set_encoder_counts(self, channels, num_channels, buffer):
        self._check_open()
        for c, v in zip(list(channels)[:num_channels], list(buffer)[:num_channels]):
            self.encoder[int(c)] = int(v)

    def watchdog_set_analog_expiration_state(self, channels, num_channels, voltages):
        for c, v in zip(list(channels)[:num_channels], list(voltages)[:num_channels]):
            self.expiration[int(c)] = float(v)

    def watchdog_start(self, timeout):
        self.watchdog_timeout = float(timeout)

    def watchdog_reload(self):
        self.watchdog_reloads += 1
        if self.expired:
            for c, v in self.expiration.items():
                self.analog[c] = v
            return False
        return True

    def watchdog_stop(self):
        self.watchdog_timeout = None

    def close(self):
        self.closed = True
