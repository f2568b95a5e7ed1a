"""The one place that owns where results and caches live, and the keys that name them.

Layout under a results directory (``results/`` by default)::

    runs/<task>/<method>/<config hash or --name>/seed<k>/     one tracking run of yours: result.json, episode.mcap
    runs/<task>/<method>/<config hash or --name>/seed<k>.partial/
                                                           the recording of the last run that failed
    reference/runs/<task>/<method>/<config hash>/seed<k>/  the reference: the committed runs the
                                                           leaderboard compares yours with
    models/<task>/<model method>/<hash of data+model+train>/seed<k>/
                                                           a trained model: model.safetensors, model.json, train.json
    datasets/<task>/<preset>-seed<k>-<data hash>.npz (+ .json, + a folder of collection MCAPs)

The configuration hash is the first 10 hex digits of the SHA-256 of the canonical JSON (sorted keys,
no spaces) of the resolved configuration, without the keys in :data:`COSMETIC` (they change which
files a run writes, not its numbers). The seed is not part of the configuration, so the seeds of one
configuration sit side by side under one hash.

Two trees of runs, one layout: ``runs/`` holds the runs of whoever uses this checkout (git-ignored;
every ``linn-bench run``, sweep and reproduction writes there), ``reference/runs/`` the committed
reference, which no run rewrites unless it is asked to in so many words (``linn-bench run|sweep
--into reference``, the maintainer's step that rebuilds it: ``reference=True`` below). Each tree's
root (:func:`tree_root`) is what a run's ``result.json`` names its ``run_dir`` relative to. Models and
datasets are one cache for both.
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
#: Where result files are found under a tree's root: this layout, and the one before run identity
#: (runs/<task>/<method>/seed<k>/).
RESULT_GLOBS = ("runs/*/*/*/seed*/result.json", "runs/*/*/seed*/result.json")
#: The folder of the reference tree under a results directory.
REFERENCE = "reference"
#: The two origins of a run: the reference's and the user's (``yours``).
ORIGINS = ("reference", "yours")
#: The file in the reference tree that names the machine its runs without a ``machine`` record were made on.
REFERENCE_MACHINE_FILE = "machine.json"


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


def reference_dir(results_dir: Path) -> Path:
    """``<results_dir>/reference/``: the root of the reference tree."""
    return Path(results_dir) / REFERENCE


def tree_root(results_dir: Path, reference: bool = False) -> Path:
    """The root of the runs tree a run writes into: ``results_dir`` itself, or its reference tree."""
    return reference_dir(results_dir) if reference else Path(results_dir)


def run_group(results_dir: Path, task: str, method: str, cfg: dict, name: str | None = None,
              reference: bool = False) -> Path:
    """``<results_dir>[/reference]/runs/<task>/<method>/<name or config_hash(cfg)>/``: the seeds of one
    configuration, in the user's tree or (``reference``) the reference's."""
    label = check_name(name) if name is not None else config_hash(cfg)
    return tree_root(results_dir, reference) / "runs" / task / method / label


def run_dir(results_dir: Path, task: str, method: str, seed: int, cfg: dict, name: str | None = None,
            reference: bool = False) -> Path:
    """``<results_dir>[/reference]/runs/<task>/<method>/<name or config_hash(cfg)>/seed<k>/``."""
    return run_group(results_dir, task, method, cfg, name, reference) / f"seed{check_seed(seed)}"


def find_run_dir(results_dir: Path, task: str, method: str, seed: int, cfg: dict,
                 name: str | None = None) -> Path | None:
    """Where a finished run of this configuration and seed is to be read: the user's run directory if
    it holds a ``result.json``, else the reference's if that does, else None. For reading only: a run
    writes into :func:`run_dir` (the user's tree)."""
    for reference in (False, True):
        folder = run_dir(results_dir, task, method, seed, cfg, name, reference)
        if (folder / "result.json").is_file():
            return folder
    return None


def reference_machine_file(results_dir: Path) -> Path:
    """``<results_dir>/reference/machine.json``: the machine of the reference's runs that do not record one."""
    return reference_dir(results_dir) / REFERENCE_MACHINE_FILE


def result_files(results_dir: Path) -> list[tuple[Path, str]]:
    """Every ``result.json`` under ``results_dir``, with its origin (:data:`ORIGINS`): the reference's
    (``reference/runs/…``) first, then the user's (``runs/…``), each sorted by path."""
    out = []
    for origin, root in (("reference", reference_dir(results_dir)), ("yours", Path(results_dir))):
        found = sorted({p for pattern in RESULT_GLOBS for p in root.glob(pattern)})
        out += [(p, origin) for p in found]
    return out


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
