"""Control: the controller interface and supervisor, LPV-MPC and its QP backends, PID, NMPC, factory."""
