"""The data plane: key expressions, the codec (binary frames and strict msgpack), and the loopback and Zenoh transports."""
