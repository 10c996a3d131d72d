"""PX4 knowledge as pure data transforms: parameters, codec, allocation, mixers, gain conversion."""
