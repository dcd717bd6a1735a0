"""``python -m firmware_host.capture``: ``vsynth-capture``."""

from firmware_host.capture import main

if __name__ == "__main__":
    raise SystemExit(main())
