"""The PX4-compatible reference vehicle: the paper's controller flying the simulated tricopter behind
PX4's simulator protocol (toward ``sitl_bridge``) and PX4's ground-side MAVLink (toward tools)."""
