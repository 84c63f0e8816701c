"""Links: the vehicle link (MAVLink or Zenoh) and MAVLink 2 signing of both links.

The transports under them (UDP through pymavlink, Zenoh sessions) are `messages.mav` and `autopilot.transport`.
"""
