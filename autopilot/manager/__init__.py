"""The vehicle manager: modes, setpoints, failsafes, arming and parameters around the pure control core."""
