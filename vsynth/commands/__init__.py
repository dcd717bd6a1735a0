"""Subcommands of the ``vsynth`` CLI; each module exposes ``register(subparsers)`` and
run functions that call one :mod:`vsynth.pipelines` function each."""
