"""Synthesis: unit selection, time warping, blending, smoothing, the three driving modes,
the learned mode (a sliding-window regression from phones) and the blend of the two.

The names below load on first use (PEP 562), so ``vsynth.synth.options`` can be imported
without pulling in the model and codebook layers.
"""

import importlib

_WHERE = {"concatenate_units": "concatenate", "n_frames_for": "concatenate",
          "smooth": "concatenate", "Selection": "select", "select_units": "select",
          "target_contexts": "select", "SynthesisOptions": "options",
          "SYNTH_MODES": "options", "LEARNED_MODES": "options", "FALLBACK_MODE": "options",
          "Synthesiser": "synthesiser"}

__all__ = ["concatenate_units", "n_frames_for", "smooth", "Selection", "select_units",
           "target_contexts", "SynthesisOptions", "Synthesiser", "SYNTH_MODES", "LEARNED_MODES",
           "FALLBACK_MODE"]


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'vsynth.synth' has no attribute {name!r}")
    return getattr(importlib.import_module(f"vsynth.synth.{_WHERE[name]}"), name)


def __dir__():
    return sorted(__all__)
