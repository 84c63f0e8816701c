"""Test doubles and rigs, so that no test imports from another test file and none of them lives in the product.

- `fakes`: the autopilot core on fake links (`FakeGcs`, `FakeLink`, `make_core`), a sensor step, `from_gcs`.
- `loopback`: an in-process `Transport` pair, with the SITL's link faults.
- `gcs`: `RawGcs`, a ground station on a plain UDP socket, and `arm`.
- `fuzz`: `Fuzzer`, seeded hostile MAVLink traffic.
- `relay`: `UdpRelay`, a vehicle-link relay that can inject frames.
- `procs`: starting real SITL + autopilot pairs on loopback, always stopped (`realtime_pair`).
- `free_port` (from `sitl.procrun`, where `sitl run` picks its ports) is re-exported here.
"""

from sitl.procrun import free_port

__all__ = ["free_port"]
