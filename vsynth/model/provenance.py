"""What a model learned from: the clips a benchmark scoring the model must leave out."""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["clips_seen", "held_out"]


def clips_seen(model) -> set[str]:
    """Every clip a model learned from: its labelled frames' clips (frame names
    ``CLIP_fNNN``), the clips its appearance was refined on and those refinement validated
    on (the names its settings record)."""
    s = model.settings
    seen = {str(f).rsplit("_f", 1)[0] for f in s.get("frames", [])}
    ref = s.get("refined", {})
    return seen | set(ref.get("clip_names", [])) | set(ref.get("validation_clip_names", []))


def held_out(model, names: Iterable[str]) -> list[str]:
    """``names`` without the clips the model learned from, in their order."""
    seen = clips_seen(model)
    return [n for n in names if n not in seen]
