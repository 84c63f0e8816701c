"""The vehicle manager: modes, arming, live and timed setpoints, failsafes, parameters, the output guard, and the
pure core that turns one completed sensor step into one actuator command (no sockets, no clocks)."""
