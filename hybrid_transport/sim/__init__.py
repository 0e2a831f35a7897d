"""Simulation: the MuJoCo scene, the object catalog and its grasp geometry, rendering, quaternion math."""
