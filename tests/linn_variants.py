"""LINN variants the model tests are parametrized over, with small networks so that they run fast."""

from __future__ import annotations

#: Sub-network sizes that keep a test's models small.
SMALL = {"hidden": [16, 16], "base_hidden": [16, 16, 16], "cg_hidden": [16, 16]}
#: (task, model config) of every LINN variant and feature set the tests cover.
VARIANTS = [
    ("two_joint", {"variant": "linear", "features": "eq21"}),
    ("two_joint", {"variant": "linear", "features": "augmented"}),
    ("two_joint", {"variant": "mlp", "features": "eq21"}),
    ("two_joint", {"variant": "convex", "features": "eq21"}),
    ("three_joint", {"variant": "linear", "features": "dictionary"}),
    ("three_joint", {"variant": "mlp", "features": "eq21"}),
    ("three_joint", {"variant": "convex", "features": "dictionary"}),
]


def ids(variants: list[tuple[str, dict]]) -> list[str]:
    """pytest ids ``<task>-<variant>-<features>``."""
    return [f"{t}-{c['variant']}-{c['features']}" for t, c in variants]
