#!/usr/bin/env bash
# What the headless-browser test (tests/vsynth/evaluate/turing/test_turing_browser.py) needs:
# Debian's chromium (plays H.264 MP4 through its ffmpeg) and chromium-driver, and the
# playwright Python package, whose node driver ships inside the wheel. Nothing else is
# downloaded: never run `playwright install`; the test launches /usr/bin/chromium.
# Idempotent: installs only what is missing.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1
PYTHON=${PYTHON:-python}
SUDO=
[ "$(id -u)" -eq 0 ] || SUDO=sudo

need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
command -v chromedriver >/dev/null 2>&1 || need+=(chromium-driver)
if [ ${#need[@]} -gt 0 ]; then
    echo "+ apt-get install ${need[*]}"
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq "${need[@]}"
fi

if ! "$PYTHON" -c "import playwright.sync_api" >/dev/null 2>&1; then
    echo "+ pip install playwright"
    "$PYTHON" -m pip install -q "playwright>=1.40"
fi
chromium --version 2>/dev/null | head -n1 || true
