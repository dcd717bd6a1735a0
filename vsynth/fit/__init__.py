"""AAM search (fitting) and video tracking."""

from vsynth.fit.fitters import (
    DEFAULT_THRESHOLD,
    FITTERS,
    AAMFitter,
    CootesGradientDescent,
    FitResult,
    ProjectOutInverseCompositional,
)

__all__ = ["DEFAULT_THRESHOLD", "FITTERS", "AAMFitter", "CootesGradientDescent", "FitResult",
           "ProjectOutInverseCompositional"]
