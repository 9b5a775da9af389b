"""The data plane: key expressions, the strict msgpack codec, and the loopback and Zenoh transports."""
