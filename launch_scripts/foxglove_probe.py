"""A headless Foxglove WebSocket client: subscribe every channel, count what arrives.

  python -m launch_scripts.foxglove_probe [ws://127.0.0.1:8765] [--seconds S] [--json]

Speaks the Foxglove WebSocket protocol (subprotocol ``foxglove.sdk.v1``, the server's
``advertise`` JSON, ``subscribe``, binary ``MessageData`` frames: opcode 1, uint32
subscription id, uint64 log time [ns], payload) through the ``websockets`` package. It checks
a live view where no display is (docs/watching.md) and is the client of the live-view tests
and measurements: what a Foxglove app would get, counted per topic with the receive times.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

#: Subprotocols offered, newest first (foxglove-sdk servers accept both).
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
_MESSAGE_DATA = 0x01
_HEAD = struct.Struct("<BIQ")


@dataclass
class Received:
    """What a probe received, per topic.

    Attributes:
        channels: topic -> the server's advertisement of its channel (schemaName, encoding ...).
        counts: topic -> messages received.
        log_times: topic -> log times [ns] of the messages, in order of arrival.
        recv_ns: topic -> receive times (``time.perf_counter_ns``) of the messages.
        payloads: topic -> the last payload received (the CDR bytes).
    """

    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    log_times: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    recv_ns: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    payloads: dict[str, bytes] = field(default_factory=dict)


class FoxgloveProbe:
    """Connects to ``url``, subscribes every channel advertised, records in a thread.

    Use :meth:`start`, then :meth:`wait_for_channels`; :meth:`stop` closes the connection.
    """

    def __init__(self, url: str, keep_payloads: bool = True) -> None:
        self.url = url
        self.keep_payloads = keep_payloads
        self.received = Received()
        self._subs: dict[int, str] = {}
        self._next_id = 1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: Any = None
        self.error: BaseException | None = None
        #: the server closed the connection in order (not an error: e.g. LiveView.close)
        self.closed_by_server = False

    def start(self, timeout: float = 10.0) -> FoxgloveProbe:
        """Connect (retrying until ``timeout`` [s]) and start receiving in a thread."""
        from websockets.sync.client import connect  # the test extra
        from websockets.typing import Subprotocol

        deadline = time.monotonic() + timeout
        while True:
            try:
                self._conn = connect(
                    self.url,
                    subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS],
                    max_size=None,
                    open_timeout=2.0,
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosedOK  # the test extra, as in start()

        rec = self.received
        try:
            with self._conn as conn:  # closes the connection when the loop ends
                self._loop(conn, rec)
        except ConnectionClosedOK:  # the server's orderly close (its end of the stream)
            self.closed_by_server = True
        except Exception as exc:  # noqa: BLE001 - an abnormal end, reported to the caller
            if not self._stop.is_set():
                self.error = exc

    def _loop(self, conn: Any, rec: Received) -> None:
        while not self._stop.is_set():
            try:
                frame = conn.recv(timeout=0.1)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                self._on_json(json.loads(frame))
                continue
            now = time.perf_counter_ns()
            if frame[0] != _MESSAGE_DATA:
                continue
            _, sub_id, log_time = _HEAD.unpack_from(frame)
            topic = self._subs.get(sub_id)
            if topic is None:
                continue
            rec.counts[topic] += 1
            rec.log_times[topic].append(log_time)
            rec.recv_ns[topic].append(now)
            if self.keep_payloads:
                rec.payloads[topic] = bytes(frame[_HEAD.size :])

    def _on_json(self, msg: dict[str, Any]) -> None:
        if msg.get("op") != "advertise":
            return
        subscriptions = []
        for ch in msg.get("channels", []):
            self.received.channels[ch["topic"]] = ch
            sub_id = self._next_id
            self._next_id += 1
            self._subs[sub_id] = ch["topic"]
            subscriptions.append({"id": sub_id, "channelId": ch["id"]})
        if subscriptions:
            self._conn.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def wait_for_channels(self, n: int, timeout: float = 10.0) -> bool:
        """True once at least ``n`` channels are advertised and subscribed."""
        deadline = time.monotonic() + timeout
        while len(self._subs) < n:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        time.sleep(0.05)  # the subscribe message on its way
        return True

    def stop(self) -> Received:
        """Close the connection; returns what was received."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:  # noqa: BLE001 - already closed by the server
                pass
        return self.received


def main(argv: list[str] | None = None) -> int:
    """Entry point: print per topic how many messages arrived in ``--seconds``."""
    p = argparse.ArgumentParser(prog="foxglove_probe", description=__doc__.splitlines()[0])
    p.add_argument("url", nargs="?", default="ws://127.0.0.1:8765")
    p.add_argument("--seconds", type=float, default=5.0, help="how long to listen [s]")
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    args = p.parse_args(argv)
    try:
        probe = FoxgloveProbe(args.url, keep_payloads=False).start()
    except OSError as exc:
        print(f"foxglove_probe: cannot connect to {args.url}: {exc}", file=sys.stderr)
        return 1
    time.sleep(args.seconds)
    rec = probe.stop()
    if args.json:
        print(json.dumps({"channels": sorted(rec.channels), "counts": dict(rec.counts)}))
    else:
        for topic in sorted(rec.channels):
            schema = rec.channels[topic].get("schemaName", "?")
            print(f"{topic:32s} {schema:36s} {rec.counts.get(topic, 0):7d} messages")
    return 0 if rec.channels else 1


if __name__ == "__main__":
    sys.exit(main())
