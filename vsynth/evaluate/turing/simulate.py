"""Simulated viewers of known accuracy, to check that the report recovers it."""

from __future__ import annotations

import random
from collections.abc import Mapping

from vsynth.errors import VsynthError

from .store import AnswerStore
from .study import Study

__all__ = ["simulate_viewers", "expected_accuracy"]


def simulate_viewers(study: Study, store: AnswerStore, n_viewers: int,
                     accuracy: Mapping[str, float], real_accuracy: float = 0.5,
                     seed: int = 0) -> list[str]:
    """Answer every clip of the study for ``n_viewers`` simulated viewers.

    Each viewer goes through its own clip order, as a browser would, and answers a
    synthetic clip of mode ``m`` correctly with probability ``accuracy[m]`` and a real
    clip correctly with probability ``real_accuracy``, independently.

    Returns
    -------
    viewers : list of str
        The viewer ids (made from ``seed``, so a rerun gives the same ids and answers).
    """
    missing = set(study.modes) - set(accuracy)
    if missing:
        raise VsynthError(f"no simulated accuracy for modes {sorted(missing)}")
    for name, p in [*accuracy.items(), ("real", real_accuracy)]:
        if not 0.0 <= p <= 1.0:
            raise VsynthError(f"accuracy {name}={p} is not within [0, 1]")
    rng = random.Random(seed)
    viewers = []
    for _ in range(n_viewers):
        v = store.new_viewer(f"{rng.getrandbits(128):032x}")
        viewers.append(v)
        while True:
            _, clip = store.next_clip(v)
            if clip is None:
                break
            k = study.key[clip]
            p = real_accuracy if k["real"] else accuracy[k["mode"]]
            correct = rng.random() < p
            said_real = k["real"] == correct
            store.record(v, clip, "real" if said_real else "synthetic",
                         elapsed_ms=rng.randint(1500, 6000), replays=rng.randint(0, 2),
                         watched=True)
    return viewers


def expected_accuracy(accuracy: Mapping[str, float], real_accuracy: float,
                      study: Study) -> dict[str, float]:
    """The % correct each mode's row should show for :func:`simulate_viewers` answers."""
    n_real = sum(1 for k in study.key.values() if k["real"])
    out = {}
    for m in study.modes:
        n_syn = sum(1 for k in study.key.values() if k["mode"] == m)
        out[m] = 100 * (n_real * real_accuracy + n_syn * accuracy[m]) / (n_real + n_syn)
    return out
