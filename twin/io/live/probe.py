"""A small Foxglove WebSocket client, written from the protocol (not the SDK's): for the benchmark
and the tests, and for checking a live server from a terminal.

``python -m twin.io.live.probe ws://127.0.0.1:8765 --seconds 5`` connects, subscribes to every
channel, and prints as JSON the channels (topic, schema name) and, per topic, how many messages
arrived and at what rate.

The protocol is Foxglove's WebSocket protocol v1 (https://github.com/foxglove/ws-protocol,
docs/spec.md): JSON text messages with an ``op`` field, binary messages with a one-byte opcode,
little-endian integers. foxglove-sdk 0.30 names the subprotocol ``foxglove.sdk.v1`` and refuses the
older name ``foxglove.websocket.v1`` (HTTP 400); this client offers both, as the Foxglove app does.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import itertools
import json
import struct
import sys
import time

#: Subprotocols offered, newest first.
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
OP_MESSAGE_DATA = 0x01          # server -> client
OP_SERVICE_RESPONSE = 0x03      # server -> client
OP_SERVICE_REQUEST = 0x02       # client -> server
#: Channels are taken as all advertised when none has been for this long, s: foxglove-sdk 0.30 may
#: refuse ("unknown channel") a subscription sent the instant a channel is advertised.
SETTLE_S = 0.25


class ProtocolError(RuntimeError):
    """The server said something the protocol does not allow, or refused a request."""


class FoxgloveClient:
    """One connection; use ``async with FoxgloveClient(url) as c``.

    Attributes
    ----------
    channels : dict
        Advertised channels by id (the advertisement's JSON: ``topic``, ``encoding``, ``schemaName``,
        ``schema``, ``schemaEncoding``).
    services : dict
        Advertised services by name.
    server_info : dict
    statuses : list of dict
        Status messages received.
    messages : dict
        Topic -> list of (receive time on this host s, log time ns, payload bytes), when ``keep``.
    counts : dict
        Topic -> messages received.
    """

    def __init__(self, url: str, *, keep: bool = True):
        self.url = url
        self.keep = keep
        self.channels: dict[int, dict] = {}
        self.services: dict[str, dict] = {}
        self.server_info: dict = {}
        self.statuses: list = []
        self.parameters: dict[str, object] = {}
        self.messages: dict[str, list] = {}
        self.counts: dict[str, int] = {}
        self._subs: dict[int, str] = {}
        self._sub_ids = itertools.count(1)
        self._req_ids = itertools.count(1)
        self._pending: dict = {}
        self._advertised = asyncio.Event()
        self._advertised_at = 0.0
        self._task = None
        self.ws = None

    async def __aenter__(self):
        import websockets
        self.ws = await websockets.connect(self.url, subprotocols=list(SUBPROTOCOLS), proxy=None, max_size=None,
                                           compression=None, open_timeout=10)
        self._task = asyncio.create_task(self._reader())
        return self

    async def __aexit__(self, *exc):
        await self.close()

    async def close(self) -> None:
        """Close the connection (the server sees the client leave)."""
        if self.ws is not None:
            await self.ws.close()
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, Exception):
                pass

    # -- requests ----------------------------------------------------------------------------------
    async def wait_for_channels(self, topics=(), timeout_s: float = 10.0) -> dict[str, dict]:
        """Wait until the server has advertised channels with all of ``topics``; topic -> channel."""
        end = time.monotonic() + timeout_s
        while True:
            have = {c["topic"]: c for c in self.channels.values()}
            if self.channels and all(t in have for t in topics) and time.monotonic() - self._advertised_at > SETTLE_S:
                return have
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"channels {sorted(set(topics) - have.keys())} not advertised; have {sorted(have)}")
            self._advertised.clear()
            try:
                await asyncio.wait_for(self._advertised.wait(), min(left, SETTLE_S))
            except asyncio.TimeoutError:
                pass

    async def subscribe(self, topics=None) -> None:
        """Subscribe to the channels of ``topics`` (all advertised channels if None)."""
        subs = []
        for cid, ch in self.channels.items():
            if (topics is None or ch["topic"] in topics) and cid not in self._subs.values():
                sid = next(self._sub_ids)
                self._subs[sid] = cid
                subs.append({"id": sid, "channelId": cid})
        if subs:
            await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def get_parameters(self, names=(), timeout_s: float = 5.0) -> dict[str, object]:
        """Parameter values by name (all of them for no names)."""
        rid = f"get-{next(self._req_ids)}"
        fut = self._expect(rid)
        await self.ws.send(json.dumps({"op": "getParameters", "parameterNames": list(names), "id": rid}))
        return await asyncio.wait_for(fut, timeout_s)

    async def set_parameters(self, values: dict, timeout_s: float = 5.0) -> dict[str, object]:
        """Set parameters; returns the values the server answers with (those in force)."""
        rid = f"set-{next(self._req_ids)}"
        fut = self._expect(rid)
        params = [{"name": k, "value": v, **({"type": "float64"} if isinstance(v, float) else {})}
                  for k, v in values.items()]
        await self.ws.send(json.dumps({"op": "setParameters", "parameters": params, "id": rid}))
        return await asyncio.wait_for(fut, timeout_s)

    async def subscribe_parameters(self, names=()) -> None:
        """Ask to be told when these parameters change (all for no names): ``parameters`` follows."""
        await self.ws.send(json.dumps({"op": "subscribeParameterUpdates", "parameterNames": list(names)}))

    async def call_service(self, name: str, request: dict, timeout_s: float = 5.0) -> dict:
        """Call service ``name`` with a JSON request; its JSON response."""
        svc = self.services[name]
        call = next(self._req_ids)
        fut = self._expect(("call", call))
        enc = b"json"
        await self.ws.send(struct.pack("<BIII", OP_SERVICE_REQUEST, svc["id"], call, len(enc)) + enc
                           + json.dumps(request).encode())
        return json.loads(await asyncio.wait_for(fut, timeout_s))

    def _expect(self, key):
        fut = asyncio.get_running_loop().create_future()
        self._pending[key] = fut
        return fut

    # -- incoming ----------------------------------------------------------------------------------
    async def _reader(self):
        async for msg in self.ws:
            if isinstance(msg, bytes):
                self._binary(msg)
            else:
                self._text(json.loads(msg))

    def _text(self, m: dict) -> None:
        op = m.get("op")
        if op == "serverInfo":
            self.server_info = m
        elif op == "advertise":
            for ch in m["channels"]:
                self.channels[ch["id"]] = ch
            self._advertised_at = time.monotonic()
            self._advertised.set()
        elif op == "unadvertise":
            for cid in m["channelIds"]:
                self.channels.pop(cid, None)
        elif op == "advertiseServices":
            for s in m["services"]:
                self.services[s["name"]] = s
        elif op == "status":
            self.statuses.append(m)
        elif op == "parameterValues":
            values = {p["name"]: p.get("value") for p in m["parameters"]}
            self.parameters.update(values)
            fut = self._pending.pop(m.get("id"), None)
            if fut is not None and not fut.done():
                fut.set_result(values)
        elif op == "serviceCallFailure":
            fut = self._pending.pop(("call", m["callId"]), None)
            if fut is not None and not fut.done():
                fut.set_exception(ProtocolError(f"service call failed: {m.get('message')}"))

    def _binary(self, data: bytes) -> None:
        op = data[0]
        if op == OP_MESSAGE_DATA:
            sid, log_ns = struct.unpack_from("<IQ", data, 1)
            cid = self._subs.get(sid)
            if cid is None or cid not in self.channels:
                return
            topic = self.channels[cid]["topic"]
            self.counts[topic] = self.counts.get(topic, 0) + 1
            if self.keep:
                self.messages.setdefault(topic, []).append((time.monotonic(), log_ns, data[13:]))
        elif op == OP_SERVICE_RESPONSE:
            _sid, call, n = struct.unpack_from("<III", data, 1)
            fut = self._pending.pop(("call", call), None)
            if fut is not None and not fut.done():
                fut.set_result(data[13 + n:])


def schema_bytes(channel: dict) -> bytes:
    """An advertised channel's schema as bytes (protobuf schemas are sent base64-encoded)."""
    schema = channel.get("schema", "")
    if channel.get("schemaEncoding", channel.get("encoding")) == "protobuf":
        return base64.b64decode(schema)
    return schema.encode()


async def watch(url: str, seconds: float) -> dict:
    """Connect, subscribe to everything, count for ``seconds``; what :func:`main` prints."""
    async with FoxgloveClient(url, keep=False) as c:
        await c.wait_for_channels()
        await c.subscribe()
        t0 = time.monotonic()
        await asyncio.sleep(seconds)
        span = time.monotonic() - t0
        return {"url": url, "seconds": span,
                "channels": sorted((ch["topic"], ch["schemaName"]) for ch in c.channels.values()),
                "messages": dict(sorted(c.counts.items())),
                "rate_hz": {k: v / span for k, v in sorted(c.counts.items())}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m twin.io.live.probe",
                                description="Connect to a Foxglove WebSocket server, subscribe to every channel and "
                                            "print the channels and the message rates as JSON.")
    p.add_argument("url", help="e.g. ws://127.0.0.1:8765")
    p.add_argument("--seconds", type=float, default=5.0, help="how long to count (default: %(default)s)")
    args = p.parse_args(argv)
    try:
        print(json.dumps(asyncio.run(watch(args.url, args.seconds)), indent=2))
    except (OSError, TimeoutError) as exc:
        print(f"probe: cannot watch {args.url}: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
