"""``python -m firmware_host.receive``: ``vsynth-receive``."""

from firmware_host.receive import main

if __name__ == "__main__":
    raise SystemExit(main())
