"""Scenario texts shared by tests."""

FROM_REST = """
name = "rest"
duration_s = 25.0
[vehicle]
ballast_n = 0.0
[reference.u_m_s]
offset = 1.2
[reference.r_deg_s]
steps = [{ t_s = 15.0, amplitude = 3.0 }]
"""
"""25 s from rest at neutral ballast: speed 1.2 m/s, a 3 deg/s yaw-rate step at 15 s."""
