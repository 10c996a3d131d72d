"""Closed-loop simulation of the paper scenario, fidelity claims, tuning and Monte Carlo (pure)."""
