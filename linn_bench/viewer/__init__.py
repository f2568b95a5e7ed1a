"""Replaying recorded episodes in Rerun, locally or in the browser."""
