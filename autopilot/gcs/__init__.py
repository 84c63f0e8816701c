"""The ground-station protocol: routing by target and owner, COMMAND_LONG, the parameter protocol, telemetry
streams (one small builder per stream), status text and rejection reporting, component metadata over a read-only
MAVLink FTP server."""
