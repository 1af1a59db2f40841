"""One end of the fish's serial link: MAVLink 2 frames out, validated messages in (no I/O).

:class:`LinkEndpoint` packs messages of the fish dialect (signed, sequence-numbered) and turns a
byte stream into the messages it can trust. A frame is accepted only if all of these hold, and
every refusal is counted (:class:`LinkCounters`):

1. MAVLink 2 framing: start byte 0xFD, no unknown incompatibility flag, a message id of the
   dialect, a payload length the message can have;
2. the CRC-16/MCRF4XX with the message's CRC_EXTRA (``crc_errors``);
3. signed (``unsigned``), the 48-bit HMAC-SHA256 signature with the shared key
   (``bad_signature``), and a timestamp newer than the last accepted one of its stream, or for a
   new stream at most one minute older than ours (``replayed``);
4. sent by the expected peer (system and component id, ``wrong_sender``).

The framer resynchronises after a CRC or signature failure one byte further, not a whole frame
further, so a corrupted length byte or a frame cut short (whose CRC may pass while its
"signature" is the start of the next frame) costs that frame only. The signature is checked
before its timestamp is believed: pymavlink 2.4.50 stores a stream's timestamp before it
verifies the signature, so one frame whose signature bytes were hit by a byte error (its CRC
does not cover them) blocks every later genuine frame of the stream as a replay. Sequence
numbers count frames lost on the way
(``seq_gaps``).
"""

from __future__ import annotations

import hashlib
import struct
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.wire import codec, dialect

# --- identities (docs/serial_protocol.md) -------------------------------------------------
#: The fish: system 1, MAV_COMP_ID_AUTOPILOT1.
FISH_ID = (1, 1)
#: The bridge: system 1, MAV_COMP_ID_ONBOARD_COMPUTER.
HOST_ID = (1, 191)
#: Signing link ids of the two directions.
FISH_LINK_ID = 1
HOST_LINK_ID = 2
#: Length of the shared signing key [bytes] (MAVLink 2 signing).
KEY_BYTES = 32
#: Unix time of 2015-01-01 00:00 UTC, the origin of MAVLink signing timestamps.
SIGNING_EPOCH_S = 1420070400
#: A new stream may start at most this far behind our own timestamp [10 us] (one minute,
#: MAVLink signing specification and pymavlink).
NEW_STREAM_WINDOW = 60 * 100_000

STX_V2 = 0xFD
HEADER_LEN = 10
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01


def signing_time_now() -> int:
    """Wall-clock signing timestamp: 10 us units since 2015-01-01 UTC (MAVLink 2 signing)."""
    return int((time.time() - SIGNING_EPOCH_S) * 100_000)


def read_key(path: str) -> bytes:
    """The 32-byte signing key of a key file (64 hex digits, whitespace ignored).

    Raises:
        FishConfigError: unreadable file or not 64 hex digits (names the file and the length).
    """
    try:
        text = "".join(open(path, encoding="ascii").read().split())  # noqa: SIM115
    except (OSError, UnicodeDecodeError) as exc:
        raise FishConfigError(f"signing key file {path!r}: cannot read it: {exc}") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise FishConfigError(
            f"signing key file {path!r} must hold {2 * KEY_BYTES} hex digits"
        ) from None
    if len(key) != KEY_BYTES:
        raise FishConfigError(
            f"signing key file {path!r} holds {len(key)} bytes; a key has {KEY_BYTES}"
        )
    return key


@dataclass
class LinkCounters:
    """What the receiving side of a link accepted and refused, by reason (module docstring)."""

    frames: int = 0
    garbage_bytes: int = 0
    bad_header: int = 0
    unknown_msgid: int = 0
    crc_errors: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    wrong_sender: int = 0
    seq_gaps: int = 0

    @property
    def rejected(self) -> int:
        """Candidate frames refused for any reason."""
        return (
            self.bad_header
            + self.unknown_msgid
            + self.crc_errors
            + self.unsigned
            + self.bad_signature
            + self.replayed
            + self.wrong_sender
        )

    def as_dict(self) -> dict[str, int]:
        """The counters by name, with ``rejected``."""
        return {**asdict(self), "rejected": self.rejected}


class LinkEndpoint:
    """Pack and validate MAVLink 2 frames of the fish dialect (module docstring).

    Args:
        key: the shared 32-byte signing key.
        own: (system id, component id) of this end.
        peer: (system id, component id) of the other end; frames from anyone else are refused.
        link_id: the signing link id of this end's outgoing frames.
        clock: this end's signing clock [10 us since 2015-01-01]; the outgoing timestamp is
            the larger of it and the last timestamp sent or accepted, plus one.
    """

    def __init__(
        self,
        key: bytes,
        *,
        own: tuple[int, int],
        peer: tuple[int, int],
        link_id: int,
        clock: Callable[[], int] = signing_time_now,
        initial_timestamp: int = 0,
    ) -> None:
        if len(key) != KEY_BYTES:
            raise FishConfigError(f"signing key has {len(key)} bytes; it must have {KEY_BYTES}")
        self.m: Any = dialect.load()
        self.mav: Any = self.m.MAVLink(None, srcSystem=own[0], srcComponent=own[1])
        self.mav.signing.secret_key = key
        self.mav.signing.link_id = link_id
        self.mav.signing.sign_outgoing = True
        self.mav.signing.timestamp = initial_timestamp
        self.mav.check_signature = self._check_signature  # HMAC before timestamp (docstring)
        self.key = key
        self.own = own
        self.peer = peer
        self.clock = clock
        self.counters = LinkCounters()
        self.streams: dict[tuple[int, int, int], int] = {}
        self._buf = bytearray()
        self._last_seq: int | None = None
        self._sig_reason = ""
        self._map: dict[int, Any] = self.m.mavlink_map
        self._crc = self.m.x25crc

    # --- sending ----------------------------------------------------------------------------
    @property
    def signing_timestamp(self) -> int:
        """The timestamp the next outgoing frame will carry at least [10 us]."""
        return int(self.mav.signing.timestamp)

    def pack(self, msg: Any) -> bytes:
        """One signed MAVLink 2 frame of ``msg`` (a message object of the dialect)."""
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, self.clock())
        buf: bytes = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def state(self, s: codec.FishState) -> bytes:
        """A FISH_STATE frame."""
        return self.pack(self.m.MAVLink_fish_state_message(**codec.state_fields(s)))

    def tail(self, t: codec.FishTail) -> bytes:
        """A FISH_TAIL frame."""
        return self.pack(self.m.MAVLink_fish_tail_message(**codec.tail_fields(t)))

    def command(self, c: codec.FinCommand) -> bytes:
        """A FISH_FIN_COMMAND frame (FishConfigError if a value cannot be encoded)."""
        return self.pack(self.m.MAVLink_fish_fin_command_message(**codec.command_fields(c)))

    def heartbeat(self, *, fish: bool, armed: bool = False, status: int | None = None) -> bytes:
        """A HEARTBEAT: the fish's (MAV_TYPE_SUBMARINE) or the bridge's (onboard controller)."""
        m = self.m
        if status is None:
            status = m.MAV_STATE_ACTIVE
        return self.pack(
            m.MAVLink_heartbeat_message(
                m.MAV_TYPE_SUBMARINE if fish else m.MAV_TYPE_ONBOARD_CONTROLLER,
                m.MAV_AUTOPILOT_GENERIC if fish else m.MAV_AUTOPILOT_INVALID,
                m.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0,
                0,
                status,
                3,  # mavlink_version: MAVLink 2's heartbeat carries 3
            )
        )

    def arm(self, arm: bool) -> bytes:
        """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM (param1 1 = arm, 0 = disarm)."""
        m = self.m
        return self.pack(
            m.MAVLink_command_long_message(
                self.peer[0],
                self.peer[1],
                m.MAV_CMD_COMPONENT_ARM_DISARM,
                0,
                1.0 if arm else 0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )
        )

    def ack(self, command: int, result: int) -> bytes:
        """COMMAND_ACK of ``command`` with MAV_RESULT ``result``."""
        return self.pack(
            self.m.MAVLink_command_ack_message(
                command, result, target_system=self.peer[0], target_component=self.peer[1]
            )
        )

    def status(
        self,
        *,
        time_boot_ms: int,
        faults: int,
        rx_crc_errors: int,
        rx_sig_errors: int,
        cmd_rejected: int,
        missed_ticks: int,
        cmd_latency_max_us: int,
        flags: int,
    ) -> bytes:
        """A FISH_STATUS frame (counters wrap at 16 bits, the latency saturates)."""
        return self.pack(
            self.m.MAVLink_fish_status_message(
                time_boot_ms=time_boot_ms & 0xFFFFFFFF,
                faults=faults & 0xFFFFFFFF,
                rx_crc_errors=rx_crc_errors & 0xFFFF,
                rx_sig_errors=rx_sig_errors & 0xFFFF,
                cmd_rejected=cmd_rejected & 0xFFFF,
                missed_ticks=missed_ticks & 0xFFFF,
                cmd_latency_max=min(max(cmd_latency_max_us, 0), 0xFFFF),
                flags=flags & 0xFF,
            )
        )

    def statustext(self, text: str, *, error: bool = True) -> bytes:
        """A STATUSTEXT (severity ERROR or INFO), at most 50 characters."""
        m = self.m
        severity = m.MAV_SEVERITY_ERROR if error else m.MAV_SEVERITY_INFO
        return self.pack(m.MAVLink_statustext_message(severity, text.encode()[:50]))

    # --- receiving --------------------------------------------------------------------------
    def reset_sequence(self) -> None:
        """Forget the peer's last sequence number (a reboot restarts it)."""
        self._last_seq = None

    def drop_buffer(self) -> None:
        """Forget bytes of an incomplete frame (a port reopened)."""
        self.counters.garbage_bytes += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[Any]:
        """Validated messages that ``data`` completes, in order; everything else is counted.

        ``data`` is appended to what is buffered; a message must pass every check of the module
        docstring.
        """
        buf = self._buf
        buf += data
        c = self.counters
        out: list[Any] = []
        i, n = 0, len(buf)
        while i < n:
            j = buf.find(STX_V2, i)
            if j < 0:
                c.garbage_bytes += n - i
                i = n
                break
            c.garbage_bytes += j - i
            i = j
            if n - i < HEADER_LEN:
                break
            plen, incompat = buf[i + 1], buf[i + 2]
            msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            cls = self._map.get(msgid)
            if incompat & ~IFLAG_SIGNED or cls is None or not 1 <= plen <= cls.unpacker.size:
                if cls is None and not incompat & ~IFLAG_SIGNED:
                    c.unknown_msgid += 1
                else:
                    c.bad_header += 1
                c.garbage_bytes += 1
                i += 1
                continue
            signed = bool(incompat & IFLAG_SIGNED)
            total = HEADER_LEN + plen + CRC_LEN + (SIGNATURE_LEN if signed else 0)
            if n - i < total:
                break
            end = i + HEADER_LEN + plen
            crc = self._crc(buf[i + 1 : end])
            crc.accumulate(bytes((cls.crc_extra,)))
            if crc.crc != buf[end] | (buf[end + 1] << 8):
                c.crc_errors += 1
                c.garbage_bytes += 1
                i += 1  # resynchronise on the next byte, not after the claimed length
                continue
            frame = bytearray(buf[i : i + total])
            if not signed:
                c.unsigned += 1
                i += total
                continue
            self._sig_reason = ""
            try:
                msg = self.mav.decode(frame)
            except self.m.MAVError:
                if self._sig_reason == "replayed":
                    c.replayed += 1  # a genuine frame: skip it whole
                    i += total
                else:  # the "signature" may be the start of the next frame (a cut frame)
                    c.bad_signature += 1
                    c.garbage_bytes += 1
                    i += 1
                continue
            i += total
            if (msg.get_srcSystem(), msg.get_srcComponent()) != self.peer:
                c.wrong_sender += 1
                continue
            seq = msg.get_seq()
            if self._last_seq is not None:
                c.seq_gaps += (seq - self._last_seq - 1) % 256
            self._last_seq = seq
            c.frames += 1
            out.append(msg)
        del buf[:i]
        return out

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """Hook of pymavlink's decode: the HMAC first, then the timestamp (module docstring)."""
        digest = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            self._sig_reason = "bad_signature"
            return False
        low, high = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = low + (high << 32)
        stream = (msgbuf[-13], src_system, src_component)
        last = self.streams.get(stream)
        if (last is not None and timestamp <= last) or (
            last is None and timestamp + NEW_STREAM_WINDOW < self.mav.signing.timestamp
        ):
            self._sig_reason = "replayed"
            return False
        self.streams[stream] = timestamp
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, timestamp)
        return True


def fish_endpoint(
    key: bytes, clock: Callable[[], int], initial_timestamp: int = 0
) -> LinkEndpoint:
    """The fish's end (firmware or emulator): sends states, accepts the bridge's frames."""
    return LinkEndpoint(
        key,
        own=FISH_ID,
        peer=HOST_ID,
        link_id=FISH_LINK_ID,
        clock=clock,
        initial_timestamp=initial_timestamp,
    )


def host_endpoint(key: bytes, clock: Callable[[], int] = signing_time_now) -> LinkEndpoint:
    """The bridge's end: sends commands, accepts the fish's frames."""
    return LinkEndpoint(key, own=HOST_ID, peer=FISH_ID, link_id=HOST_LINK_ID, clock=clock)
