"""The closed loop: the tracking episode, its probes and the MCAP recording."""
