"""Diagnostics of trained policies: what an actor's features and a student's encoder know of the object."""
