"""Simulations: they take head-joint velocities and give back the measured head joints."""
