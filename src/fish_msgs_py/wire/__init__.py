"""The wire contract of the real fish's serial link (docs/serial_protocol.md).

- ``fish.xml``: the fish MAVLink dialect (includes common.xml); :mod:`.dialect` generates the
  pymavlink module from it on first use.
- :mod:`.codec`: SI values <-> the scaled integers of FISH_STATE and FISH_FIN_COMMAND.
- :mod:`.link`: one end of the link: signed frames out, validated messages in, counters.

Pure (no rclpy, no I/O): the firmware emulator and the bridge node share it.
"""
