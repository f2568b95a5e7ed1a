"""linn-bench: Lagrangian-informed neural networks and adaptive sliding-mode control of robot arms."""

__version__ = "0.1.0"
