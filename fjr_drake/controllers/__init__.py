"""Controllers: the proposed backstepping H-infinity law and the PID + feedforward baseline."""
