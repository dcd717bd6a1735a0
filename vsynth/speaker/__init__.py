"""Building a speaker: ``vsynth speaker build`` as a resumable pipeline of content-hashed
tasks (:mod:`vsynth.speaker.pipeline`, :mod:`vsynth.speaker.stages`) on
:mod:`vsynth.parallel`'s backends. Where a built speaker's files are is
:mod:`vsynth.paths`."""
