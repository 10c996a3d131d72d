"""The physical model: vehicle, frames, nonlinear dynamics, linearisation, allocation (pure)."""
