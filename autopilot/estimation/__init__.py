"""Estimation: the EKF on the vehicle model."""
