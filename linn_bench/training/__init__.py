"""Offline fitting of a dynamics model, its cache, warm starts and refits from episodes."""
