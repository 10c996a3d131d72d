"""The paper's cascaded PID controller and its gain sets (pure, compiled kernels)."""
