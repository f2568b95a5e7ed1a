"""External datasets shipped with linn-bench, loaded as :class:`~linn_bench.core.dataset.Dataset`.

Only one for now: the DeLaN authors' character dataset (see ``README.md`` beside this file).
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from linn_bench.core.dataset import Dataset

#: Sampling period of the character dataset (s).
DELAN_CHARACTER_DT = 0.04
#: The characters the DeLaN authors test on; the other 17 are for training.
DELAN_TEST_CHARACTERS = ("e", "v", "q")

_SOURCE = "Lutter et al. (ICLR 2019), repository milutter/deep_lagrangian_networks, MIT License"


def dataset_names() -> tuple[str, ...]:
    """Names of the packaged datasets (what ``linn-bench identify`` accepts)."""
    return ("delan_character",)


def load_delan_character() -> Dataset:
    """The DeLaN character dataset, split as the authors do: 17 training, 3 test characters.

    Rows are reordered so that the 17 training characters come first (in file order) and ``e``,
    ``v``, ``q`` last, which makes ``split`` two contiguous ranges; each character is its own
    segment (``segment`` holds its index in the original file). All 2,913 samples are kept.

    Unlike a logged linn-bench dataset, the samples are exact states: ``q, qd, qdd`` are the stored
    ``qp, qv, qa`` at the sample instant, and ``tau`` is the torque there (``H qa + c + g``). The
    interval fields are the sample states shifted within the character: ``q0, qd0 = q, qd`` and
    ``q1[i], qd1[i] = q[i + 1], qd[i + 1]``; for the last sample of a character, which has no
    successor, ``q1, qd1`` are the second-order Taylor step ``q + qd dt + qdd dt^2 / 2``,
    ``qd + qdd dt`` (``meta["extrapolated_end"]`` says so).
    """
    raw = _read_raw()
    labels = [str(x) for x in raw["labels"]]
    lengths = raw["lengths"].astype(int)
    train_ids, order, rows = _order(labels, lengths)
    segment = np.concatenate([np.full(lengths[k], k) for k in order])

    dt = DELAN_CHARACTER_DT
    q, qd, qdd = raw["qp"][rows], raw["qv"][rows], raw["qa"][rows]
    q1 = np.empty_like(q)
    qd1 = np.empty_like(qd)
    q1[:-1], qd1[:-1] = q[1:], qd[1:]
    last = np.append(segment[1:] != segment[:-1], True)
    q1[last] = q[last] + qd[last] * dt + 0.5 * qdd[last] * dt**2
    qd1[last] = qd[last] + qdd[last] * dt

    n_train = int(lengths[train_ids].sum())
    meta = {
        "name": "delan_character",
        "task": "delan_character",
        "source": _SOURCE,
        "dt": dt,
        "labels": [labels[k] for k in order],
        "lengths": [int(lengths[k]) for k in order],
        "file_labels": labels,
        "train_characters": [labels[k] for k in train_ids],
        "test_characters": list(DELAN_TEST_CHARACTERS),
        "exact_states": True,
        "extrapolated_end": True,
        "qdd_source": "stored exact accelerations qa",
    }
    return Dataset(
        t=raw["t"][rows], q=q, qd=qd, qdd=qdd, tau=raw["tau"][rows],
        q0=q.copy(), qd0=qd.copy(), q1=q1, qd1=qd1, segment=segment,
        split={"train": [0, n_train], "test": [n_train, len(rows)]}, meta=meta,
    )


def load_delan_character_truth() -> dict[str, np.ndarray]:
    """The stored ground-truth terms (``mass_matrix``, ``c``, ``g``, ``m``), in the row order of
    :func:`load_delan_character`; for tests and diagnostics."""
    raw = _read_raw()
    _, _, rows = _order([str(x) for x in raw["labels"]], raw["lengths"].astype(int))
    return {k: raw[k][rows] for k in ("mass_matrix", "c", "g", "m", "tau", "qa")}


def _read_raw() -> dict[str, np.ndarray]:
    """Every array of the packaged ``.npz`` (works from a wheel or a zip via importlib.resources)."""
    with resources.files(__name__).joinpath("delan_character.npz").open("rb") as fh:
        with np.load(fh, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}


def _order(labels: list[str], lengths: np.ndarray) -> tuple[list[int], list[int], np.ndarray]:
    """Training character ids, all ids in output order (training first), and the file rows in it."""
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    train_ids = [k for k, c in enumerate(labels) if c not in DELAN_TEST_CHARACTERS]
    order = train_ids + [labels.index(c) for c in DELAN_TEST_CHARACTERS]
    rows = np.concatenate([np.arange(starts[k], starts[k] + lengths[k]) for k in order])
    return train_ids, order, rows
