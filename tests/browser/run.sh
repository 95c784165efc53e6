#!/usr/bin/env bash
# Browser tests of the playground and the reference page, against the fovea binary that
# `cargo test` built (FOVEA_BIN to use another): playground.test.mjs in headless Chromium
# (Debian's chromium, driven by playwright-core), firefox.test.mjs in headless Firefox (Debian's
# firefox-esr, driven by puppeteer-core over WebDriver BiDi); both pinned in package-lock.json.
# Screenshots go to ${CARGO_TARGET_DIR:-target}/browser-artifacts.
#
# Installs what is missing: Debian's chromium and firefox-esr (as root, with apt-get) and the
# npm packages (npm ci). Nothing else is downloaded: neither driver fetches a browser of its own.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
export CHROMIUM="${CHROMIUM:-/usr/bin/chromium}"
export FIREFOX="${FIREFOX:-/usr/bin/firefox-esr}"
missing=()
[[ -x "$CHROMIUM" ]] || missing+=(chromium)
[[ -x "$FIREFOX" ]] || missing+=(firefox-esr)
if ((${#missing[@]})); then
    if [[ "$(id -u)" != 0 ]]; then
        echo "browser tests: missing ${missing[*]}; install these Debian packages" >&2
        exit 1
    fi
    echo "browser tests: installing Debian's ${missing[*]}" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi
cd "$here"
npm ci --no-audit --no-fund --loglevel=error
exec node --test --test-concurrency=1 playground.test.mjs firefox.test.mjs
