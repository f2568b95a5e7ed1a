"""Identification and tracking metrics of a model on data or along a recorded episode."""
