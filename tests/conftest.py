"""Set for every test process: the graph's Fast DDS discovery profile.

The test process's own nodes (listeners, watches, in-process graphs) get the graph's
discovery profile, as a user's own tools should (docs/architecture.md, "Discovery and
start-up"); set here, before the process's first DDS participant, when Fast DDS reads it.
No ROS import: the ROS-free unit tier loads this file too.
"""

from __future__ import annotations

import os

from fish_msgs_py.dds import dds_env

dds_env(os.environ)
