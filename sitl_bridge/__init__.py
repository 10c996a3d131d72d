"""SITL/HITL bridge: the tricopter plant behind PX4's simulator protocol, and the reference vehicle."""
