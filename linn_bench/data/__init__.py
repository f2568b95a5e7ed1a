"""Datasets of logged arm motion: collection through the dm-control tasks, storage and caching."""

from linn_bench.core.dataset import Dataset  # noqa: F401
from linn_bench.data.collect import get_dataset, resolve_data_config  # noqa: F401
