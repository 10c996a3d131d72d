"""SITL/HITL bridge: the tricopter plant behind PX4's simulator protocol, the reference vehicle, and a PX4
parameter vehicle for the parameter tools (``param_vehicle``)."""
