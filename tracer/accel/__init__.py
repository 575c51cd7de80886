"""Acceleration: BVH build (numpy, host) and traversal (Dr.Jit loops)."""
