"""fish_msgs_py.dds: the graph's Fast DDS profile, and the user's own file winning over it."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from fish_msgs_py.dds import PROFILE, PROFILE_VARIABLES, dds_env

pytestmark = pytest.mark.unit

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_profile_is_the_default_participant_with_a_quarter_second_announcement() -> None:
    root = ET.parse(PROFILE).getroot()
    part = root.find("p:participant", NS)
    assert part is not None and part.get("is_default_profile") == "true"
    lease = part.find("p:rtps/p:builtin/p:discovery_config/p:leaseAnnouncement", NS)
    assert lease is not None
    seconds = int(lease.findtext("p:sec", namespaces=NS) or 0) + 1e-9 * int(
        lease.findtext("p:nanosec", namespaces=NS) or 0
    )
    assert seconds == pytest.approx(0.25)


def test_env_names_the_profile_unless_the_user_named_one() -> None:
    assert dds_env({})[PROFILE_VARIABLES[0]] == str(PROFILE)
    for name in PROFILE_VARIABLES:
        mine = {name: "/etc/my_fastdds.xml"}
        assert dds_env(dict(mine)) == mine
