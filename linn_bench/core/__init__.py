"""Helpers every layer may use: errors, atomic files, run paths and hashes, failures, assets, the dataset container."""
