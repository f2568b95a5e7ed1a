"""The one place that owns where results and caches live, and the keys that name them.

Layout under a results directory (``results/`` by default)::

    runs/<task>/<method>/<config hash or --name>/seed<k>/     one tracking run: result.json, episode.mcap
    runs/<task>/<method>/<config hash or --name>/seed<k>.partial/
                                                           the recording of the last run that failed
    models/<task>/<model method>/<hash of data+model+train>/seed<k>/
                                                           a trained model: model.safetensors, model.json, train.json
    datasets/<task>/<preset>-seed<k>-<data hash>.npz (+ .json, + a folder of collection MCAPs)

The configuration hash is the first 10 hex digits of the SHA-256 of the canonical JSON (sorted keys,
no spaces) of the resolved configuration, without the keys in :data:`COSMETIC` (they change which
files a run writes, not its numbers). The seed is not part of the configuration, so the seeds of one
configuration sit side by side under one hash.
"""

from __future__ import annotations

import copy
import hashlib
import json
import numbers
import re
from pathlib import Path
from typing import Any

from linn_bench.core.errors import UsageError

HASH_LENGTH = 10
#: Dotted keys that do not change a run's numbers and so are left out of its configuration hash.
COSMETIC = ("episode.record",)
#: Seeds are unsigned 32-bit integers (numpy's and MuJoCo's seeding take them).
SEED_LIMIT = 2 ** 32
PARTIAL_SUFFIX = ".partial"
DATASET_FORMAT = 1
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_HASH = re.compile(rf"^[0-9a-f]{{{HASH_LENGTH}}}$")
#: Where result files are found: this layout, and the one before run identity (runs/<task>/<method>/seed<k>/).
RESULT_GLOBS = ("runs/*/*/*/seed*/result.json", "runs/*/*/seed*/result.json")


def canonical_json(obj: Any) -> str:
    """``obj`` as canonical JSON: sorted keys, no whitespace, non-finite numbers refused."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _digest(obj: Any, length: int = HASH_LENGTH) -> str:
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:length]


def identity(cfg: dict) -> dict:
    """The part of a resolved configuration that determines a run's numbers (cosmetic keys removed)."""
    out = copy.deepcopy(cfg)
    for key in COSMETIC:
        section, _, leaf = key.partition(".")
        if isinstance(out.get(section), dict):
            out[section].pop(leaf, None)
    return out


def config_hash(cfg: dict) -> str:
    """10 hex digits of SHA-256 over the canonical JSON of the resolved configuration.

    Keys in :data:`COSMETIC` are left out; the seed is not in a configuration.
    """
    return _digest(identity(cfg))


def model_key(cfg: dict) -> str:
    """The hash of what a trained model depends on: the ``data``, ``model`` and ``train`` sections."""
    return _digest({k: cfg.get(k) for k in ("data", "model", "train")})


def check_seed(seed: Any) -> int:
    """``seed`` as an int in [0, 2**32).

    Raises:
        UsageError: for anything else.
    """
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed < SEED_LIMIT:
        raise UsageError(f"--seed takes a whole number in [0, 2^32) = [0, {SEED_LIMIT}), got {seed!r}")
    return int(seed)


def check_name(name: str) -> str:
    """A run name given by ``--name``: 1-64 letters, digits, ``.``, ``_``, ``-``; not a hash, not ``seed*``.

    Raises:
        UsageError: for a name that could be a path, a hash or a seed folder.
    """
    if not isinstance(name, str) or not _NAME.match(name) or _HASH.match(name) or name.startswith("seed"):
        raise UsageError(f"--name takes 1-64 letters, digits, '.', '_' or '-' (starting with a letter or digit, "
                         f"not 'seed…' and not {HASH_LENGTH} hex digits, which are configuration hashes), got {name!r}")
    return name


def run_group(results_dir: Path, task: str, method: str, cfg: dict, name: str | None = None) -> Path:
    """``<results_dir>/runs/<task>/<method>/<name or config_hash(cfg)>/``: the seeds of one configuration."""
    label = check_name(name) if name is not None else config_hash(cfg)
    return Path(results_dir) / "runs" / task / method / label


def run_dir(results_dir: Path, task: str, method: str, seed: int, cfg: dict, name: str | None = None) -> Path:
    """``<results_dir>/runs/<task>/<method>/<name or config_hash(cfg)>/seed<k>/``."""
    return run_group(results_dir, task, method, cfg, name) / f"seed{check_seed(seed)}"


def partial_dir(run_directory: Path) -> Path:
    """Where the recording of a failed or interrupted run goes: ``seed<k>.partial/`` beside ``seed<k>/``."""
    run_directory = Path(run_directory)
    return run_directory.with_name(run_directory.name + PARTIAL_SUFFIX)


def model_dir(results_dir: Path, task: str, model_method: str, seed: int, cfg: dict) -> Path:
    """``<results_dir>/models/<task>/<model_method>/<model_key(cfg)>/seed<k>/``: one entry per configuration."""
    return Path(results_dir) / "models" / task / model_method / model_key(cfg) / f"seed{check_seed(seed)}"


def refit_dir(results_dir: Path, task: str, method: str, seed: int, key: dict) -> Path:
    """``<results_dir>/models/<task>/<method>/refit-<hash of key>/seed<k>/``: one folder per refit configuration."""
    return Path(results_dir) / "models" / task / method / f"refit-{_digest(key)}" / f"seed{check_seed(seed)}"


def dataset_key(task: str, data_cfg: dict, seed: int) -> str:
    """12 hex digits naming a dataset: its task, resolved data configuration, seed and format."""
    blob = json.dumps({"task": task, "cfg": data_cfg, "seed": seed, "format": DATASET_FORMAT}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def dataset_path(results_dir: Path, task: str, data_cfg: dict, seed: int) -> Path:
    """``<results_dir>/datasets/<task>/<preset>-seed<k>-<dataset_key>.npz``."""
    return (Path(results_dir) / "datasets" / task
            / f"{data_cfg['preset']}-seed{seed}-{dataset_key(task, data_cfg, seed)}.npz")


def relative(path: Path, results_dir: Path) -> str:
    """``path`` relative to ``results_dir``, with forward slashes (as stored in result.json)."""
    return Path(path).relative_to(Path(results_dir)).as_posix()
