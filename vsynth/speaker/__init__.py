"""Building a speaker: ``vsynth speaker build`` as a resumable pipeline of content-hashed
tasks (:mod:`vsynth.speaker.pipeline`, :mod:`vsynth.speaker.stages`) on
:mod:`vsynth.parallel`'s backends (:mod:`vsynth.speaker.build` runs it); each task calls a
:mod:`vsynth.pipelines` function (:mod:`vsynth.speaker.tasks`). Where a built speaker's
files are is :mod:`vsynth.paths`."""
