"""The Python API (built in a later step)."""
