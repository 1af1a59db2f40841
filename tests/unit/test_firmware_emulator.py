"""The emulated firmware's rules (fish_system.firmware_emulator.Firmware), without a pty."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.wire import codec, link
from fish_plant.blocks import PlantBlock
from fish_plant.params import load_fish_params
from fish_system.firmware_emulator import Firmware, LinkFault
from fish_system.safety import LIMITS

pytestmark = pytest.mark.unit

KEY = bytes(range(32))
PARAMS = load_fish_params()


class Rig:
    """A firmware and a host endpoint; time advances by hand."""

    def __init__(self) -> None:
        self.fw = Firmware(PARAMS, PlantBlock(PARAMS, np.zeros(3), np.zeros(3)), None, KEY)
        self.now = 0.0
        self.host = link.host_endpoint(KEY, clock=lambda: 40_000_000_000_000 + int(self.now * 1e5))
        self.msgs: list[object] = []
        self.send(self.host.heartbeat(fish=False))  # the fish adopts the host's timestamp

    def send(self, data: bytes) -> None:
        for frame in self.fw.receive(data, self.now):
            self.msgs += self.host.feed(frame)

    def tick(self, dt: float = 0.01) -> codec.FishState:
        self.now += dt
        s = self.fw.tick(self.now, integrate=True)
        got = self.host.feed(self.fw.state_frame(s))
        assert len(got) == 1
        return codec.state_from_fields(got[0])

    def answer(
        self, s: codec.FishState, f: float = 2.0, bias: float = 0.1, delay: float = 0.008
    ) -> None:
        self.now += delay
        self.send(self.host.command(codec.FinCommand(s.time_boot_ms, f, bias, 0.785, 100)))
        self.now -= delay


def test_arm_then_commands_drive_the_fin_and_latency_is_measured() -> None:
    rig = Rig()
    s = rig.tick()
    assert not s.armed
    rig.answer(s)
    assert rig.fw.setpoint == (0.0, 0.0) and rig.fw.stats.cmd_rejected == 1  # disarmed
    rig.send(rig.host.arm(True))
    types = [m.get_type() for m in rig.msgs]  # type: ignore[attr-defined]
    assert "COMMAND_ACK" in types and rig.fw.armed
    s = rig.tick()
    assert s.armed
    rig.answer(s, delay=0.0075)
    assert rig.fw.setpoint == (2.0, 0.1)
    assert rig.fw.stats.latency_s[-1] == pytest.approx(0.0075, abs=1e-6)
    for _ in range(50):
        s = rig.tick()
        rig.answer(s)
    assert rig.fw.plant.state.freq == pytest.approx(2.0)  # the servo slewed to the command
    assert rig.fw.stats.missed_ticks == 0


def test_stale_future_and_clipped_commands() -> None:
    rig = Rig()
    rig.send(rig.host.arm(True))
    s = rig.tick()
    rig.now += 0.2
    rig.send(rig.host.command(codec.FinCommand(s.time_boot_ms, 2.0, 0.0, 0.785, 100)))
    assert rig.fw.stats.cmd_rejected == 1  # 200 ms old, valid for 100 ms
    rig.send(rig.host.command(codec.FinCommand(s.time_boot_ms + 10_000, 2.0, 0.0, 0.785, 100)))
    assert rig.fw.stats.cmd_rejected == 2  # from the future
    s = rig.tick()
    rig.answer(s, f=5.0, bias=-1.2)
    assert rig.fw.setpoint == (PARAMS.f_max, -PARAMS.bias_max)
    assert rig.fw.faults & codec.FAULT_CMD_CLIPPED and rig.fw.flags & codec.FLAG_CLIPPED


def test_failsafe_latches_at_cmd_timeout_until_re_armed() -> None:
    rig = Rig()
    rig.send(rig.host.arm(True))
    s = rig.tick()
    rig.answer(s, f=3.0)
    t_valid = rig.fw.last_valid
    assert rig.fw.failsafe_deadline == pytest.approx(t_valid + LIMITS.cmd_timeout)
    assert not rig.fw.check_failsafe(t_valid + LIMITS.cmd_timeout - 1e-3)
    assert rig.fw.check_failsafe(t_valid + LIMITS.cmd_timeout)
    assert rig.fw.setpoint == (0.0, 0.0) and rig.fw.failsafe
    event = rig.fw.stats.events[-1]
    assert event["kind"] == "failsafe" and event["since_last_valid_s"] == pytest.approx(0.5)
    rig.now = t_valid + 0.6
    s = rig.tick()
    assert s.failsafe
    rig.answer(s, f=3.0)
    assert rig.fw.setpoint == (0.0, 0.0)  # latched: a fresh command does not release it
    rig.send(rig.host.arm(True))
    s = rig.tick()
    assert not s.failsafe
    rig.answer(s, f=3.0)
    assert rig.fw.setpoint == (3.0, 0.1)


def test_disarm_is_neutral_but_not_latched() -> None:
    rig = Rig()
    rig.send(rig.host.arm(True))
    rig.answer(rig.tick(), f=3.0)
    rig.send(rig.host.arm(False))
    assert rig.fw.setpoint == (0.0, 0.0) and not rig.fw.failsafe
    assert rig.fw.failsafe_deadline is None  # disarmed: nothing to time out


def test_reboot_restarts_clock_and_is_heard_once_the_fish_hears_the_bridge() -> None:
    rig = Rig()
    rig.send(rig.host.arm(True))
    for _ in range(150):
        rig.answer(rig.tick())
    rig.fw.persist()
    for _ in range(50):
        rig.answer(rig.tick())
    before = rig.tick().time_boot_ms
    rig.fw.reboot(rig.now)
    assert not rig.fw.armed and rig.fw.faults == codec.FAULT_BOOT
    rig.now += 0.01
    s = rig.fw.tick(rig.now, integrate=True)
    assert s.time_boot_ms < before
    assert rig.host.feed(rig.fw.state_frame(s)) == []  # its signing clock restarted: a replay
    assert rig.host.counters.replayed == 1
    rig.send(rig.host.heartbeat(fish=False))  # adopts the bridge's newer timestamp
    rig.now += 0.01
    got = rig.host.feed(rig.fw.state_frame(rig.fw.tick(rig.now, integrate=True)))
    assert len(got) == 1 and codec.state_from_fields(got[0]).time_boot_ms == 20


def test_link_fault_specs() -> None:
    assert LinkFault.parse("stall@5:1") == LinkFault("stall", 5.0, 1.0, 0.0)
    assert LinkFault.parse("byte_errors@2:3=1e-3") == LinkFault("byte_errors", 2.0, 3.0, 1e-3)
    assert LinkFault.parse("reboot@8") == LinkFault("reboot", 8.0)
    for bad in ("stall", "melt@1", "drop@1:2=1.5", "stall@-1:1", "stall@x"):
        with pytest.raises(FishConfigError):
            LinkFault.parse(bad)


def test_bad_options_exit_2_before_anything_opens(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from launch_scripts import firmware_emulator, run

    key = tmp_path / "k"
    key.write_text("00" * 32)
    assert firmware_emulator.main(["--key-file", str(tmp_path / "missing")]) == 2
    assert "cannot read it" in capsys.readouterr().err
    (tmp_path / "short").write_text("abcd")
    assert firmware_emulator.main(["--key-file", str(tmp_path / "short")]) == 2
    assert "holds 2 bytes; a key has 32" in capsys.readouterr().err
    assert firmware_emulator.main(["--key-file", str(key), "--fault", "melt@1"]) == 2
    assert "must be one of" in capsys.readouterr().err
    assert firmware_emulator.main(["--key-file", str(key), "--baud", "10"]) == 2
    assert "baud rate 10 must be within" in capsys.readouterr().err
    assert run.main(["--bridge", "emulator", "--out", str(tmp_path / "bag")]) == 2
    assert "--bridge needs --realtime" in capsys.readouterr().err
    assert not (tmp_path / "bag").exists()
