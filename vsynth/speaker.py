"""The bundled default speaker (built from GRID speaker s1 by the project's own pipeline)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from vsynth.errors import ModelError

__all__ = ["default_model_path", "default_codebook_path"]


def _data(name: str) -> Path:
    p = Path(str(resources.files("vsynth") / "data" / name))
    if not p.is_file():
        raise ModelError(f"the bundled default speaker is missing ({p}); reinstall vsynth or "
                         "give a model with -m")
    return p


def default_model_path() -> Path:
    """Path of the bundled face model."""
    return _data("default_model.npz")


def default_codebook_path() -> Path:
    """Path of the bundled synthesis codebook."""
    return _data("default_codebook.npz")
