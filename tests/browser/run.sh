#!/usr/bin/env bash
# Browser tests of the playground and the reference page (tests/browser/playground.test.mjs):
# headless Debian Chromium driven by playwright-core (pinned in package-lock.json), against the
# fovea binary that `cargo test` built (FOVEA_BIN to use another). Screenshots go to
# ${CARGO_TARGET_DIR:-target}/browser-artifacts.
#
# Installs what is missing: Debian's chromium (as root, with apt-get) and the npm packages
# (npm ci). Nothing else is downloaded: playwright-core never fetches a browser of its own.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
export CHROMIUM="${CHROMIUM:-/usr/bin/chromium}"
if [[ ! -x "$CHROMIUM" ]]; then
    if [[ "$(id -u)" != 0 ]]; then
        echo "browser tests: $CHROMIUM is missing; install Debian's chromium package" >&2
        exit 1
    fi
    echo "browser tests: installing Debian's chromium" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
fi
cd "$here"
npm ci --no-audit --no-fund --loglevel=error
exec node --test --test-concurrency=1 playground.test.mjs
