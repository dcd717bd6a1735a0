"""Subcommands of the ``vsynth`` CLI; each module exposes ``register(subparsers)``."""
