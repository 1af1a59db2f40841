<?xml version="1.0"?>
<!--
  The fish dialect: the serial link between the robotic fish's firmware and its ROS 2 bridge
  (docs/serial_protocol.md). MAVLink 2 framing, CRC and signing; HEARTBEAT, COMMAND_LONG
  (MAV_CMD_COMPONENT_ARM_DISARM), COMMAND_ACK and STATUSTEXT come from common.xml. Message
  ids 42800-42803 lie outside every range the MAVLink project has allocated (private dialect).
  Generate a firmware's C headers with: mavgen.py -\-lang=C -\-wire-protocol=2.0 -o OUT fish.xml
  (common.xml beside it, from the pymavlink or mavlink sources).
-->
<mavlink>
  <include>common.xml</include>
  <dialect>1</dialect>
  <enums>
    <enum name="FISH_STATE_FLAG" bitmask="true">
      <description>Fin and safety state carried by every FISH_STATE.</description>
      <entry value="1" name="FISH_STATE_FLAG_ARMED">
        <description>Armed: the fin follows valid FISH_FIN_COMMANDs.</description>
      </entry>
      <entry value="2" name="FISH_STATE_FLAG_FAILSAFE">
        <description>Failsafe latched: fin at neutral (f = 0, bias 0) until re-armed.</description>
      </entry>
      <entry value="4" name="FISH_STATE_FLAG_CLIPPED">
        <description>The command in force was clipped to the servo limits.</description>
      </entry>
      <entry value="8" name="FISH_STATE_FLAG_SATURATED">
        <description>A state field hit the limit of its integer encoding (state not usable).</description>
      </entry>
    </enum>
    <enum name="FISH_FAULT" bitmask="true">
      <description>Faults reported by FISH_STATUS (latched until the next arm).</description>
      <entry value="1" name="FISH_FAULT_CMD_TIMEOUT">
        <description>No valid command for cmd_timeout: fin set to neutral, failsafe latched.</description>
      </entry>
      <entry value="2" name="FISH_FAULT_CMD_REJECTED">
        <description>A command was refused: outside its validity window, from the future, or while disarmed.</description>
      </entry>
      <entry value="4" name="FISH_FAULT_CMD_CLIPPED">
        <description>A command was clipped to the servo limits.</description>
      </entry>
      <entry value="8" name="FISH_FAULT_LINK_RX">
        <description>Frames with a bad CRC, bad or missing signature or a replayed timestamp were received.</description>
      </entry>
      <entry value="16" name="FISH_FAULT_BOOT">
        <description>The firmware booted (set in every FISH_STATUS until the first arm).</description>
      </entry>
      <entry value="32" name="FISH_FAULT_TX_OVERRUN">
        <description>The transmit queue was full: a frame was not sent.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="42800" name="FISH_STATE">
      <description>Compact state of the fish at one control tick (100 Hz). Pose in the world frame (ENU, REP 103: x east, y north, yaw about +z up, 0 = facing east); velocity through the water in base_link (x forward, y left). Scaled integers: a field at the limit of its type is saturated (FISH_STATE_FLAG_SATURATED).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time of the measurement since boot.</field>
      <field type="int32_t" name="x" units="mm">Position x (east).</field>
      <field type="int32_t" name="y" units="mm">Position y (north).</field>
      <field type="int16_t" name="psi">Yaw psi in (-pi, pi] [1e-4 rad].</field>
      <field type="int16_t" name="u">Surge velocity u through the water [1e-4 m/s].</field>
      <field type="int16_t" name="v">Sway velocity v through the water [1e-4 m/s].</field>
      <field type="int16_t" name="r">Yaw rate r [1e-4 rad/s].</field>
      <field type="uint8_t" name="flags" enum="FISH_STATE_FLAG" display="bitmask">Fin and safety state.</field>
    </message>
    <message id="42803" name="FISH_TAIL">
      <description>The tail as measured by the fin servo (10 Hz: the control loop does not read it, so it stays off the 100 Hz state).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time of the measurement since boot.</field>
      <field type="uint16_t" name="tail_phase">Tail-beat phase phi in [0, 2 pi) [2 pi / 65536 rad].</field>
      <field type="uint16_t" name="tail_freq">Tail-beat frequency [mHz].</field>
      <field type="int16_t" name="tail_bias">Tail bias delta0 the servo is at [1e-4 rad].</field>
    </message>
    <message id="42801" name="FISH_FIN_COMMAND">
      <description>Fin command answering one FISH_STATE (100 Hz). Applied at the next control tick if armed and 0 &lt;= now - state_time_boot_ms &lt;= min(valid_ms, cmd_timeout); otherwise refused.</description>
      <field type="uint32_t" name="state_time_boot_ms" units="ms">time_boot_ms of the FISH_STATE this command answers.</field>
      <field type="uint16_t" name="frequency">Tail-beat frequency f [mHz] (clipped to the servo's f_min .. f_max).</field>
      <field type="int16_t" name="bias">Tail bias delta0 [1e-4 rad] (clipped to +-bias_max).</field>
      <field type="uint16_t" name="amplitude">Tail-beat amplitude deltaA [1e-4 rad] (clipped to 0 .. the fin's amplitude).</field>
      <field type="uint16_t" name="valid_ms" units="ms">Validity window after the answered state's time.</field>
    </message>
    <message id="42802" name="FISH_STATUS">
      <description>Faults and link counters of the fish (2 Hz, and at once when a fault appears).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since boot.</field>
      <field type="uint32_t" name="faults" enum="FISH_FAULT" display="bitmask">Faults latched since boot or the last arm.</field>
      <field type="uint16_t" name="rx_crc_errors">Received frames with a bad CRC (wraps).</field>
      <field type="uint16_t" name="rx_sig_errors">Received frames unsigned, with a bad signature or a replayed timestamp (wraps).</field>
      <field type="uint16_t" name="cmd_rejected">Commands refused (wraps).</field>
      <field type="uint16_t" name="missed_ticks">Control ticks whose command did not answer the previous state (wraps).</field>
      <field type="uint16_t" name="cmd_latency_max" units="us">Longest state-to-command latency since the last FISH_STATUS, measured at the fish (saturates).</field>
      <field type="uint8_t" name="flags" enum="FISH_STATE_FLAG" display="bitmask">Fin and safety state.</field>
    </message>
  </messages>
</mavlink>
