<?xml version="1.0"?>
<!-- REMUS 100 autopilot dialect: common.xml plus four messages. Wire spec: messages/README.md.
     Regenerate the Python module with: python scripts/gen_messages.py -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <enums>
    <enum name="MAV_MODE_PROPERTY" bitmask="true">
      <description>Mode properties (copied from pymavlink's development.xml, for AVAILABLE_MODES).</description>
      <entry value="1" name="MAV_MODE_PROPERTY_ADVANCED">
        <description>If set, this mode is an advanced mode.</description>
      </entry>
      <entry value="2" name="MAV_MODE_PROPERTY_NOT_USER_SELECTABLE">
        <description>If set, this mode should not be added to the list of selectable modes.</description>
      </entry>
    </enum>
    <enum name="REMUS_SOLVER_STATUS">
      <description>Outcome of one MPC quadratic-program solve.</description>
      <entry value="0" name="REMUS_SOLVER_STATUS_OK">
        <description>Solved to the requested tolerance.</description>
      </entry>
      <entry value="1" name="REMUS_SOLVER_STATUS_INACCURATE">
        <description>Solver stopped early (iteration limit); the solution was used but is not optimal.</description>
      </entry>
      <entry value="2" name="REMUS_SOLVER_STATUS_FAILED">
        <description>No usable solution (infeasible or numerical failure); the fallback controller acted.</description>
      </entry>
      <entry value="3" name="REMUS_SOLVER_STATUS_DEADLINE_OVERRUN">
        <description>The solve exceeded its time budget; the fallback controller acted.</description>
      </entry>
      <entry value="4" name="REMUS_SOLVER_STATUS_NOT_RUN">
        <description>The MPC did not run this step (disarmed, start-up, or another controller active).</description>
      </entry>
    </enum>
    <enum name="REMUS_CONTROLLER">
      <description>Controller whose output is currently applied to the actuators.</description>
      <entry value="0" name="REMUS_CONTROLLER_NONE">
        <description>No controller: actuators held at neutral (disarmed).</description>
      </entry>
      <entry value="1" name="REMUS_CONTROLLER_LPV_MPC">
        <description>Quasi-LPV model predictive controller.</description>
      </entry>
      <entry value="2" name="REMUS_CONTROLLER_PID">
        <description>PID baseline.</description>
      </entry>
      <entry value="3" name="REMUS_CONTROLLER_STARTUP">
        <description>Start-up speed loop below the engage speed (fins neutral).</description>
      </entry>
      <entry value="4" name="REMUS_CONTROLLER_NMPC">
        <description>Nonlinear MPC (CasADi + IPOPT), the comparison peer of the benchmarks.</description>
      </entry>
    </enum>
    <enum name="REMUS_SIM_COMMAND">
      <description>Commands of the autopilot/vehicle link control channel (REMUS_SIM_CONTROL).</description>
      <entry value="0" name="REMUS_SIM_COMMAND_HELLO">
        <description>Autopilot to vehicle: autopilot is up; start (or keep) sending sensor frames.</description>
      </entry>
      <entry value="1" name="REMUS_SIM_COMMAND_HELLO_ACK">
        <description>Vehicle to autopilot: HELLO received; sensor frames of the current step follow.</description>
      </entry>
      <entry value="2" name="REMUS_SIM_COMMAND_RESET">
        <description>Sender has restarted (or reset its scenario); receiver discards its lockstep state.</description>
      </entry>
      <entry value="3" name="REMUS_SIM_COMMAND_STOP">
        <description>Sender is shutting down cleanly; receiver stops waiting for it.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <!-- Copied unchanged from pymavlink's development.xml (same ids, fields and CRC): the standard-modes
         protocol, so ground stations can list the modes by name. Drop these when common.xml has them. -->
    <message id="435" name="AVAILABLE_MODES">
      <description>Get information about a particular flight mode (MAV_CMD_REQUEST_MESSAGE, param2: 0 for all, else the index).</description>
      <field type="uint8_t" name="number_modes">The total number of available modes for the current vehicle type.</field>
      <field type="uint8_t" name="mode_index">The current mode index within number_modes, indexed from 1.</field>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">Standard mode.</field>
      <field type="uint32_t" name="custom_mode">A bitfield for use for autopilot-specific flags</field>
      <field type="uint32_t" name="properties" enum="MAV_MODE_PROPERTY">Mode properties.</field>
      <field type="char[35]" name="mode_name">Name of custom mode, with null termination character. Should be omitted for standard modes.</field>
    </message>
    <message id="436" name="CURRENT_MODE">
      <description>Get the current mode: on any mode change and at a low rate.</description>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">Standard mode.</field>
      <field type="uint32_t" name="custom_mode">A bitfield for use for autopilot-specific flags</field>
      <field type="uint32_t" name="intended_custom_mode" invalid="0">The custom_mode of the mode that was last commanded by the user. 0 indicates the intended custom mode is unknown/not supplied</field>
    </message>
    <!-- COMPONENT_METADATA as MAVLink's common.xml defines it (id 397, CRC extra 182, 108 bytes; the pymavlink
         pinned here ships a common.xml without it): the component metadata protocol QGroundControl reads.
         Drop it when the pinned common.xml has it. -->
    <message id="397" name="COMPONENT_METADATA">
      <description>Component metadata message, which may be requested using MAV_CMD_REQUEST_MESSAGE. This contains the MAVLink FTP URI and CRC for the component's general metadata file. The file must be hosted on the component, and may be xz compressed. The file CRC can be used for file caching. The general metadata file can be read to get the locations of other metadata files (COMP_METADATA_TYPE) and translations, which may be hosted either on the vehicle or the internet.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint32_t" name="file_crc">CRC32 of the general metadata file.</field>
      <field type="char[100]" name="uri">MAVLink FTP URI for the general metadata file (COMP_METADATA_TYPE_GENERAL), which may be compressed with xz. The file contains general component metadata, and may contain URI links for additional metadata (see COMP_METADATA_TYPE). The information is static from boot, and may be generated at compile time. The string needs to be zero terminated.</field>
    </message>
    <message id="42000" name="REMUS_MPC_STATUS">
      <description>Autopilot to GCS: health of the model predictive controller, one per control step (decimated to the stream rate). No standard message reports QP solve time, iterations, solver outcome or the active controller.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time of the control step (the lockstep clock in simulation).</field>
      <field type="uint32_t" name="solve_time_us" units="us">Wall-clock duration of the QP solve.</field>
      <field type="uint16_t" name="qp_iterations">Solver iterations used.</field>
      <field type="uint8_t" name="solver_status" enum="REMUS_SOLVER_STATUS">Outcome of the solve.</field>
      <field type="float" name="cost">Optimal cost of the QP (dimensionless; NaN if not solved).</field>
      <field type="uint16_t" name="active_constraints">Number of inequality constraints active at the solution.</field>
      <field type="uint32_t" name="fallback_count">Control steps since boot on which the fallback controller acted.</field>
      <field type="uint8_t" name="controller" enum="REMUS_CONTROLLER">Controller currently driving the actuators.</field>
    </message>
    <message id="42001" name="REMUS_DVL">
      <description>Vehicle to autopilot: Doppler velocity log measurement. No standard message carries a body-frame DVL velocity together with a validity flag and figure of merit.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle (simulation) time of the measurement.</field>
      <field type="float" name="vx" units="m/s">Velocity over ground (bottom lock), body FRD x (forward).</field>
      <field type="float" name="vy" units="m/s">Velocity over ground (bottom lock), body FRD y (starboard).</field>
      <field type="float" name="vz" units="m/s">Velocity over ground (bottom lock), body FRD z (down).</field>
      <field type="float" name="fom" units="m/s">Figure of merit: 1-sigma velocity uncertainty per axis.</field>
      <field type="uint8_t" name="valid">1 if the velocity is valid, 0 on dropout (velocity fields then undefined).</field>
    </message>
    <message id="42002" name="REMUS_ACTUATOR">
      <description>Autopilot to vehicle: actuator command in SI units answering one sensor frame. HIL_ACTUATOR_CONTROLS is normalised to -1..1 and has no step counter for lockstep correlation.</description>
      <field type="uint64_t" name="time_usec" units="us">time_usec of the sensor frame (HIL_SENSOR) this command answers: the lockstep correlation.</field>
      <field type="uint32_t" name="step">Simulation step index answered.</field>
      <field type="float" name="stern_rad" units="rad">Stern plane deflection; positive = trailing edge down (nose pitches down), Prestero convention.</field>
      <field type="float" name="rudder_rad" units="rad">Rudder deflection; positive = trailing edge to port (vehicle turns to port), Prestero convention.</field>
      <field type="float" name="thrust_n" units="N">Propeller thrust along body x.</field>
      <field type="uint8_t" name="armed">1 if armed; 0 means the vehicle must apply neutral actuators.</field>
      <extensions/>
      <field type="uint32_t" name="session">Sender's session id: a random non-zero number drawn at process start (0: sender does not say). The vehicle takes commands from one autopilot session only.</field>
    </message>
    <message id="42003" name="REMUS_SIM_CONTROL">
      <description>Both directions on the autopilot/vehicle link: start-up handshake and restart announcements. No standard message expresses a lockstep handshake.</description>
      <field type="uint64_t" name="time_usec" units="us">Sender's vehicle (simulation) time.</field>
      <field type="uint32_t" name="step">Sender's current step index.</field>
      <field type="uint8_t" name="command" enum="REMUS_SIM_COMMAND">Control command.</field>
      <field type="uint32_t" name="seq">Sender's sequence number of this control message, incremented per message.</field>
      <extensions/>
      <field type="uint32_t" name="session">Sender's session id: a random non-zero number drawn at process start (0: sender does not say). A HELLO from a second autopilot session while the first one answers is refused.</field>
    </message>
    <message id="42004" name="REMUS_TIMED_SETPOINT">
      <description>GCS to autopilot: forward speed, pitch rate and yaw rate that take effect at a given vehicle time. SET_ATTITUDE_TARGET and MAV_CMD_DO_CHANGE_SPEED take effect on arrival, so a ground station that is not in lockstep with a faster-than-real-time simulation cannot place a reference profile on the vehicle's clock; repeatable scripted runs need that. Its time_boot_ms fields are the sender's clock, not a schedule.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time at which the setpoint takes effect: the clock of the autopilot's telemetry (time_boot_ms x 1000; the lockstep clock in simulation).</field>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="float" name="speed_m_s" units="m/s">Forward speed u (body x).</field>
      <field type="float" name="pitch_rate_rad_s" units="rad/s">Body pitch rate q.</field>
      <field type="float" name="yaw_rate_rad_s" units="rad/s">Body yaw rate r.</field>
    </message>
  </messages>
</mavlink>
