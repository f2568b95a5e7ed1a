"""Dynamics models: the interfaces every learned model implements, LINN, features and the true arms."""
