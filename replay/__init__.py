"""Replay storage and samplers (slices, TISB, PER, SMiRL; the TD-MPC2 milestone; empty so far)."""
