"""File-level jobs: read the inputs, run the library, write the outputs.

Beneath the speaker build (:mod:`vsynth.speaker`) and the CLI (:mod:`vsynth.commands`),
above everything else: each ``vsynth`` subcommand is argument parsing plus one call of a
function here, and a speaker build's workers call the same functions.

``say``       :class:`~vsynth.pipelines.say.Talker`: text or a recording -> video
``model``     a face model from labelled frames; refined on its tracked frames
``track``     video clips -> track files (:class:`~vsynth.pipelines.track.ClipTracker`)
``align``     a corpus's clips -> phone alignments (TextGrid files)
``codebook``  tracks + alignments -> codebook; the learned synthesis model in it
``coding``    the link's stream coding fitted on tracks, and measured
``render``    parameters, a trajectory or a mode sweep -> PNG or video
``speech``    timed phones, pronunciations, aligned-corpus inventory and durations
``evaluate``  the objective evaluation on folders of tracks and alignments
``stream``    the refitted coding's run behind ``tools/bench/codec.py --refit``
"""
