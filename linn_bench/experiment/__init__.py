"""One run: its configuration, the method registry, the episode and its summary."""
