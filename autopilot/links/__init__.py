"""Links: the vehicle link (MAVLink or Zenoh), its transports (the `Transport` interface and Zenoh sessions,
`transport`) and MAVLink 2 signing of both links. MAVLink over UDP, TCP and serial goes through `messages.mav`.
"""
