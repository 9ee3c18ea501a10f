"""``--live``, ``--speed`` and ``--exit`` for ``run``, ``compare`` and ``fly``: a run in Foxglove as it happens.

The server is :mod:`twin.io.live`; docs/live.md says how to connect Foxglove to it.
"""

from __future__ import annotations

import argparse
import sys
import time

from twin.core.errors import UserError
from twin.io.live.recorder import LiveRecorder
from twin.io.live.server import LiveServer, parse_address
from twin.plants.mujoco_plant import model_xml


def add_live_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("live view in Foxglove (docs/live.md)")
    g.add_argument("--live", default=None, metavar="[HOST:]PORT",
                   help="serve the run over Foxglove's WebSocket protocol on HOST:PORT (HOST 127.0.0.1 unless "
                        "given): the log's topics, 3D frames and events as they happen; open "
                        "ws://HOST:PORT in Foxglove with docs/foxglove-layout.json")
    g.add_argument("--speed", type=float, default=None, metavar="X",
                   help="with --live: simulated seconds per second of wall clock (default 1, real time; 0 as fast "
                        "as the loop goes)")
    g.add_argument("--exit", action="store_true",
                   help="with --live: leave when the run ends instead of serving until Ctrl-C")
    g.add_argument("--wait-client", type=float, default=None, metavar="S",
                   help="with --live: once the run's channels are advertised, wait up to S seconds for a Foxglove "
                        "client to subscribe before the first step (default: start at once)")


class LiveSession:
    """The ``--live`` server of one command (nothing at all without ``--live``).

    Raises
    ------
    UserError
        ``--speed``/``--exit`` without ``--live``, a bad address or speed, a port that cannot be served.
    """

    def __init__(self, args, name: str, quiet: bool = False, listener=None):
        self.args = args
        self.quiet = quiet
        self.server = None
        self._recorder = None
        wait = getattr(args, "wait_client", None)
        if args.live is None:
            if args.speed is not None or args.exit or wait is not None:
                raise UserError("--speed, --exit and --wait-client go with --live [HOST:]PORT.")
            return
        if wait is not None and not (wait >= 0 and wait < 1e6):
            raise UserError(f"--wait-client must be a number of seconds >= 0, got {wait}.")
        speed = 1.0 if args.speed is None else args.speed
        if not (speed >= 0 and speed < 1e6):
            raise UserError(f"--speed must be a number >= 0 (1 real time, 0 as fast as it goes), got {speed}.")
        self.speed = speed
        host, port = parse_address(args.live)
        self.server = LiveServer(host, port, name=name, listener=listener)
        if listener is not None:
            listener.live = self.server
        # said even with --quiet: with --live 0 it is the only way to learn the port
        print(f"live: Foxglove on {self.server.url} (open connection, Foxglove WebSocket; layout "
              f"docs/foxglove-layout.json){'' if speed == 1 else f', {speed:g}x real time' if speed else ', unpaced'}",
              file=sys.stderr, flush=True)
        self.wait_client_s = wait or 0.0

    def recorders(self, mailbox=None) -> list:
        """``[the live recorder]`` (the same one for every run of the command), or ``[]``."""
        if self.server is None:
            return []
        if self._recorder is None:
            self._recorder = LiveRecorder(self.server, speed=self.speed, mailbox=mailbox,
                                          wait_client_s=self.wait_client_s)
        else:
            self.server.new_session()     # a new run: clients start over
            self._recorder.mailbox = mailbox
        return [self._recorder]

    def make_recorders(self, inner=None):
        """A ``make_recorders`` for :func:`twin.sim.experiment.run_scenario`: ``inner``'s recorders (the
        MCAP log) and the live recorder, whose 3D scene is drawn from the run's MJCF."""
        def make(true_params):
            out = list(inner(true_params)) if inner is not None else []
            live = self.recorders()
            if live:
                live[0].model_xml = model_xml(true_params)
            return out + live
        return make

    def linger(self) -> None:
        """After the run: serve until Ctrl-C (the last step and the scene repeated each second), unless ``--exit``."""
        if self.server is None or self.args.exit:
            return
        self._say(f"live: the run has ended; still serving {self.server.url} (its last step) until Ctrl-C")
        try:
            while True:
                time.sleep(1.0)
                if self._recorder is not None:
                    self._recorder.repeat_last()
        except KeyboardInterrupt:
            self._say("live: stopped")

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()

    def _say(self, text: str) -> None:
        if not self.quiet:
            print(text, file=sys.stderr, flush=True)
