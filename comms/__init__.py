"""Transports between robots; knows nothing of robots, only keys and bytes."""
