"""`fish-bag info|recover` and fish-analyze's offer on a bag left by a crash (issue 12)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fish_msgs_py import topics as tp
from fish_system.bag import BagRecorder, bag_status, read_bag, recover_in_place
from launch_scripts import bag_tool

pytestmark = pytest.mark.unit


def _crashed_bag(path: Path, n: int = 200) -> int:
    """A bag as SIGKILL leaves it: flushed as it went, then no close (no metadata.yaml)."""
    rec = BagRecorder(path, flush_interval_s=1e-9)
    for k in range(n):
        rec.write_pose(tp.POSE, k * 0.01, 0.001 * k, 0.0, 0.1)
        rec.write_vector3(tp.FIN, k * 0.01, 2.0, 0.1, 0.78)
    rec.flush()
    mcap = rec.mcap_path
    data = mcap.read_bytes()
    rec._abort()  # what a killed process does: nothing more is written
    mcap.write_bytes(data[: len(data) - 37])  # and the last record half written
    (path / "metadata.yaml").unlink(missing_ok=True)
    return 2 * n


def test_info_recover_and_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "bag"
    written = _crashed_bag(bag)
    st = bag_status(bag)
    assert st.crashed and not st.complete
    assert bag_tool.main(["info", str(bag)]) == 1
    assert "fish-bag recover" in capsys.readouterr().err
    assert bag_tool.main(["recover", str(bag)]) == 0
    assert bag_status(bag).complete
    data = read_bag(bag)  # rosbags opens it
    n = len(data[tp.POSE.name]["t"]) + len(data[tp.FIN.name]["t"])
    assert written - 2 <= n <= written  # the half-written tail only
    assert list(bag.glob("*.mcap.crashed"))  # the original is kept
    assert bag_tool.main(["info", str(bag)]) == 0
    assert bag_tool.main(["recover", str(bag)]) == 2  # complete: nothing to do
    assert bag_tool.main(["info", str(tmp_path / "nope")]) == 2


def test_recover_in_place_refuses_a_complete_bag(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "ok") as rec:
        rec.write_pose(tp.POSE, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(FileExistsError):
        recover_in_place(tmp_path / "ok")


def test_fish_analyze_offers_recovery(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from launch_scripts import analyze

    bag = tmp_path / "bag"
    _crashed_bag(bag)
    assert analyze.main([str(bag)]) == 2  # refused, with the way out
    err = capsys.readouterr().err
    assert "fish-bag recover" in err and "--recover" in err
    analyze.main(["--recover", str(bag)])
    assert "recovered" in capsys.readouterr().err
    assert bag_status(bag).complete
