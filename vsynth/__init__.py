"""vsynth: model-based talking faces.

Active appearance models of one speaker, AAM tracking of recordings into parameter
trajectories, and concatenative visual speech synthesis from those trajectories
(after "Towards videorealistic synthetic visual speech").

The package is layered (see docs/ARCHITECTURE.md): ``geometry`` <- ``model`` <- ``fit``,
``render`` <- ``codebook``, ``synth``; ``speech`` and ``codec`` stand alone; ``evaluate``
above them, then ``pipelines`` (file-level jobs), the ``speaker`` build and the CLI.
"""

from vsynth.errors import VsynthError

__all__ = ["VsynthError", "__version__"]
__version__ = "0.1.0"
