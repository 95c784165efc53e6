#!/usr/bin/env bash
# Browser tests of the playground and the reference page, against the fovea binary that
# `cargo test` built (FOVEA_BIN to use another): playground.test.mjs in headless Chromium
# (Debian's chromium, driven by playwright-core), firefox.test.mjs in headless Firefox (Debian's
# firefox-esr, driven by puppeteer-core over WebDriver BiDi); both pinned in package-lock.json.
# Screenshots go to ${CARGO_TARGET_DIR:-target}/browser-artifacts.
#
# Installs what is missing: Debian's chromium and firefox-esr (as root, with apt-get) and the
# npm packages (npm ci). Nothing else is downloaded: neither driver fetches a browser of its own.
# Then, as root, the tests run in a network namespace of their own with only loopback up (the
# server, the browsers and their drivers all on 127.0.0.1), so the pages are shown to work with
# no network beyond localhost.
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
tests=(node --test --test-concurrency=1 playground.test.mjs firefox.test.mjs)
# The tests run with no network but loopback where a network namespace can be made (as root):
# a page or browser that needed anything from outside would fail, not just be noticed.
if [[ "$(id -u)" == 0 ]] && unshare -n ip link set lo up 2>/dev/null; then
    echo "browser tests: in a network namespace with loopback only" >&2
    exec unshare -n bash -c 'ip link set lo up && exec "$@"' bash "${tests[@]}"
fi
echo "browser tests: no network namespace here; the tests still fail on any request to another host" >&2
exec "${tests[@]}"
