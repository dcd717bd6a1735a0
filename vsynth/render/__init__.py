"""Parameters or trajectories -> frames: face masks, feathering, background compositing."""

from vsynth.render.frames import Renderer, mode_sweep

__all__ = ["Renderer", "mode_sweep"]
