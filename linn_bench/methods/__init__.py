"""Methods: the protocol a method implements, the built-in methods and the registry that finds plugins.

A plugin needs only what this package exports::

    from linn_bench.methods import ControllerContext, Method
"""

from linn_bench.methods.protocol import Controller, ControllerContext, Method
from linn_bench.methods.registry import ENTRY_POINT_GROUP, all_methods, dynamics_methods, get_method

__all__ = ["ENTRY_POINT_GROUP", "Controller", "ControllerContext", "Method", "all_methods", "dynamics_methods",
           "get_method"]
