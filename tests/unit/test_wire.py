"""The serial link's wire protocol (fish_msgs_py.wire): round trips and every rejection."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.wire import codec, dialect, link

pytestmark = pytest.mark.unit

KEY = bytes(range(32))
#: Signing timestamp of the examples: 2026-09 in 10 us since 2015 (docs/serial_protocol.md).
TS = 37_000_000_000_000


def pair(
    key_fish: bytes = KEY, key_host: bytes = KEY
) -> tuple[link.LinkEndpoint, link.LinkEndpoint]:
    clock = {"t": TS}
    fish = link.fish_endpoint(key_fish, clock=lambda: clock["t"], initial_timestamp=TS)
    host = link.host_endpoint(key_host, clock=lambda: clock["t"])
    return fish, host


STATE = codec.FishState(1230, 0.5, -0.25, 1.5707963, 0.1234, -0.0056, 0.0789, 1)


# --- the dialect ---------------------------------------------------------------------------------
def test_dialect_ids_and_crc_extras_are_pinned() -> None:
    """A change of fish.xml that changes the wire fails here (firmware must be regenerated)."""
    m = dialect.load()
    got = {
        name: (
            getattr(m, f"MAVLINK_MSG_ID_{name}"),
            m.mavlink_map[getattr(m, f"MAVLINK_MSG_ID_{name}")].crc_extra,
        )
        for name in (
            "FISH_STATE",
            "FISH_FIN_COMMAND",
            "FISH_STATUS",
            "FISH_TAIL",
            "HEARTBEAT",
            "COMMAND_LONG",
        )
    }
    assert got == {
        "FISH_STATE": (42800, 149),
        "FISH_FIN_COMMAND": (42801, 239),
        "FISH_STATUS": (42802, 100),
        "FISH_TAIL": (42803, 254),
        "HEARTBEAT": (0, 50),
        "COMMAND_LONG": (76, 152),
    }


def test_worked_example_of_the_docs() -> None:
    """docs/serial_protocol.md's byte-level example, byte for byte."""
    fish, _ = pair()
    frame = fish.state(STATE)
    assert frame.hex(" ") == (
        "fd 15 01 00 00 01 01 30 a7 00 ce 04 00 00 f4 01 00 00 06 ff ff ff 5c 3d d2 04 c8 ff "
        "15 03 01 ae 7a 01 00 50 db bb a6 21 d4 f9 9c 29 ce 34"
    )
    assert len(frame) == 46
    _, host = pair()
    host.heartbeat(fish=False)
    host.arm(True)
    cmd = host.command(codec.FinCommand(1230, 3.3, -0.4, 0.7854, 100))
    assert cmd.hex(" ") == (
        "fd 0b 01 00 02 01 bf 31 a7 00 ce 04 00 00 e4 0c 60 f0 ae 1e 64 1c 16 02 02 50 db bb a6 "
        "21 86 42 49 18 86 1f"
    )


def test_frame_sizes_fit_the_link_budget() -> None:
    """At 115200 baud (11520 B/s) the 100 Hz streams leave room: docs' byte budget."""
    fish, host = pair()
    state = len(fish.state(STATE))
    cmd = len(host.command(codec.FinCommand(1230, 3.3, -0.4, 0.785, 100)))
    tail = len(fish.tail(codec.FishTail(1230, 1.0, 3.3, 0.1)))
    assert (state, cmd, tail) == (46, 36, 35)
    up = 100 * state + 10 * tail + len(fish.heartbeat(fish=True)) + 2 * 30
    assert up / 11520 < 0.5
    assert 100 * cmd / 11520 < 0.35


# --- round trips ---------------------------------------------------------------------------------
finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(
    t=st.integers(0, 2**32 - 1),
    x=st.floats(-2000.0, 2000.0),
    y=st.floats(-2000.0, 2000.0),
    psi=st.floats(-50.0, 50.0),
    u=st.floats(-3.2, 3.2),
    v=st.floats(-3.2, 3.2),
    r=st.floats(-3.2, 3.2),
    flags=st.integers(0, 7),
)
def test_state_round_trip_within_the_scales(
    t: int,
    x: float,
    y: float,
    psi: float,
    u: float,
    v: float,
    r: float,
    flags: int,
) -> None:
    fish, host = pair()
    s = codec.FishState(t, x, y, psi, u, v, r, flags)
    msgs = host.feed(fish.state(s))
    assert len(msgs) == 1
    got = codec.state_from_fields(msgs[0])
    assert got.time_boot_ms == t and got.flags == flags and not got.saturated
    assert abs(got.x - x) <= codec.POS_SCALE / 2 + 1e-12
    assert abs(got.y - y) <= codec.POS_SCALE / 2 + 1e-12
    assert abs(codec.wrap_angle(got.psi - psi)) <= codec.ANGLE_SCALE / 2 + 1e-9
    for a, b in ((got.u, u), (got.v, v), (got.r, r)):
        assert abs(a - b) <= 0.5e-4 + 1e-12


@settings(max_examples=200, deadline=None)
@given(
    t=st.integers(0, 2**32 - 1),
    phase=st.floats(-100.0, 100.0),
    freq=st.floats(0.0, 60.0),
    bias=st.floats(-3.2, 3.2),
)
def test_tail_round_trip(t: int, phase: float, freq: float, bias: float) -> None:
    fish, host = pair()
    got = codec.tail_from_fields(host.feed(fish.tail(codec.FishTail(t, phase, freq, bias)))[0])
    assert got.time_boot_ms == t
    assert abs(codec.wrap_angle(got.phase - phase)) <= codec.PHASE_SCALE / 2 + 1e-9
    assert abs(got.frequency - freq) <= 0.5e-3 + 1e-12
    assert abs(got.bias - bias) <= 0.5e-4 + 1e-12


@pytest.mark.parametrize(
    "field, value", [("u", 3.5), ("v", -4.0), ("r", 1e12), ("x", 3e6), ("u", math.nan)]
)
def test_a_state_beyond_its_encoding_is_flagged_saturated(field: str, value: float) -> None:
    s = codec.FishState(**{**STATE.__dict__, field: value})
    fish, host = pair()
    got = codec.state_from_fields(host.feed(fish.state(s))[0])
    assert got.saturated


@settings(max_examples=200, deadline=None)
@given(
    t=st.integers(0, 2**32 - 1),
    f=st.floats(0.0, 65.0),
    b=st.floats(-3.2, 3.2),
    a=st.floats(0.0, 6.5),
    valid=st.integers(0, 65535),
)
def test_command_round_trip(t: int, f: float, b: float, a: float, valid: int) -> None:
    fish, host = pair()
    c = codec.FinCommand(t, f, b, a, valid)
    got = codec.command_from_fields(fish.feed(host.command(c))[0])
    assert got.state_time_boot_ms == t and got.valid_ms == valid
    assert abs(got.frequency - f) <= 0.5e-3 + 1e-12
    assert abs(got.bias - b) <= 0.5e-4 + 1e-12
    assert abs(got.amplitude - a) <= 0.5e-4 + 1e-12


@pytest.mark.parametrize(
    "c",
    [
        codec.FinCommand(0, math.nan, 0.0, 0.0, 100),
        codec.FinCommand(0, -0.1, 0.0, 0.0, 100),
        codec.FinCommand(0, 1.0, 4.0, 0.0, 100),
        codec.FinCommand(0, 1.0, 0.0, 0.0, 70000),
        codec.FinCommand(-1, 1.0, 0.0, 0.0, 100),
    ],
)
def test_a_command_is_never_saturated_silently(c: codec.FinCommand) -> None:
    _, host = pair()
    with pytest.raises(FishConfigError, match="must be"):
        host.command(c)


# --- rejections ----------------------------------------------------------------------------------
def test_every_single_bit_flip_is_rejected_and_the_next_frame_still_arrives() -> None:
    fish, host = pair()
    frames = [
        fish.state(codec.FishState(10 * k, 0.01 * k, 0.0, 0.0, 0.1, 0.0, 0.0)) for k in range(2)
    ]
    first, second = frames
    host.feed(first)  # the stream is known
    for i in range(len(second)):
        for bit in range(8):
            bad = bytearray(second)
            bad[i] ^= 1 << bit
            ep = link.host_endpoint(KEY, clock=lambda: TS)
            ep.feed(first)
            good = fish.state(codec.FishState(30, 0.3, 0.0, 0.0, 0.1, 0.0, 0.0))
            msgs = ep.feed(bytes(bad) + good)
            assert [codec.state_from_fields(m).time_boot_ms for m in msgs] == [30], (i, bit)
            assert ep.counters.rejected + ep.counters.garbage_bytes >= 1


def test_a_hit_signature_timestamp_does_not_block_the_stream() -> None:
    """pymavlink 2.4.50 stores the timestamp before checking the HMAC; ours does not."""
    fish, host = pair()
    host.feed(fish.state(STATE))
    bad = bytearray(fish.state(codec.FishState(1240, 0.5, -0.25, 0.0, 0.1, 0.0, 0.0)))
    bad[-8] ^= 0x80  # the top byte of the 48-bit timestamp: far in the future
    assert host.feed(bytes(bad)) == []
    assert host.counters.bad_signature == 1
    later = host.feed(fish.state(codec.FishState(1250, 0.5, -0.25, 0.0, 0.1, 0.0, 0.0)))
    assert len(later) == 1


def test_unsigned_foreign_key_replayed_and_wrong_sender_frames_are_refused() -> None:
    fish, host = pair()
    genuine = fish.state(STATE)
    assert len(host.feed(genuine)) == 1
    assert host.feed(genuine) == [] and host.counters.replayed == 1  # replay / duplicate
    fish.mav.signing.sign_outgoing = False
    assert host.feed(fish.state(STATE)) == [] and host.counters.unsigned == 1
    fish.mav.signing.sign_outgoing = True
    stranger, _ = pair(key_fish=bytes(32))
    stranger.mav.signing.timestamp = TS + 10**6
    assert host.feed(stranger.state(STATE)) == [] and host.counters.bad_signature == 1
    impostor = link.LinkEndpoint(
        KEY, own=(7, 1), peer=link.HOST_ID, link_id=1, clock=lambda: TS + 10**7
    )
    assert host.feed(impostor.state(STATE)) == [] and host.counters.wrong_sender == 1
    assert host.counters.frames == 1


def test_a_new_stream_older_than_a_minute_is_a_replay() -> None:
    fish, host = pair()
    host.mav.signing.timestamp = TS + link.NEW_STREAM_WINDOW + 1
    assert host.feed(fish.state(STATE)) == [] and host.counters.replayed == 1


def test_sequence_gaps_count_dropped_frames() -> None:
    fish, host = pair()
    frames = [fish.state(codec.FishState(10 * k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)) for k in range(10)]
    host.feed(b"".join(frames[:3] + frames[6:]))
    assert host.counters.frames == 7 and host.counters.seq_gaps == 3


@settings(max_examples=300, deadline=None)
@given(junk=st.binary(max_size=300))
def test_random_bytes_never_make_a_message(junk: bytes) -> None:
    fish, host = pair()
    assert host.feed(junk) == []
    assert len(host.feed(fish.state(STATE))) == 1  # the link resynchronises


def test_ten_thousand_corrupted_frames_are_all_refused_and_counted() -> None:
    """The issue's 10^4 corrupted or random frames, at the codec: 0 accepted, each counted."""
    rng = random.Random(14)
    fish, host = pair()
    stranger = link.fish_endpoint(bytes(32), clock=lambda: TS + 10**8)
    sent, stream = [], bytearray()
    kinds: dict[str, int] = {}
    for k in range(10_000):
        genuine = codec.FishState(10 * k, 0.001 * k, 0.0, 0.0, 0.1, 0.0, 0.0)
        frame = fish.state(genuine)
        kind = rng.choice(("bitflip", "random", "truncated", "unsigned", "foreign", "replay"))
        kinds[kind] = kinds.get(kind, 0) + 1
        if kind == "bitflip":
            b = bytearray(frame)
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            bad = bytes(b)
        elif kind == "random":
            bad = bytes([0xFD]) + rng.randbytes(rng.randrange(9, 60))
        elif kind == "truncated":
            bad = frame[: rng.randrange(1, len(frame) - 1)]
        elif kind == "unsigned":
            fish.mav.signing.sign_outgoing = False
            bad = fish.state(genuine)
            fish.mav.signing.sign_outgoing = True
        elif kind == "foreign":
            bad = stranger.state(genuine)
        else:
            bad = frame
            stream += frame  # the original goes first, then its replay
            sent.append(genuine.time_boot_ms)
        stream += bad
        if k % 10 == 0:  # every tenth sample also arrives intact
            ok = fish.state(codec.FishState(10 * k + 5, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0))
            stream += ok
            sent.append(10 * k + 5)
    got = [codec.state_from_fields(m).time_boot_ms for m in host.feed(bytes(stream))]
    c = host.counters
    assert got == sent  # no corrupted frame accepted, no intact one lost (resynchronised)
    assert c.replayed >= kinds["replay"] and c.unsigned == kinds["unsigned"]
    assert c.bad_signature >= kinds["foreign"]
    refused = c.rejected + c.garbage_bytes
    assert refused >= 10_000 - kinds["truncated"]  # every whole bad frame counted
