#!/usr/bin/env bash
# Contract fuzzing: Schemathesis (pinned in requirements.txt) against the server's own
# /openapi.json, on a loopback port, with real images swapped into the generated bodies
# (hooks.py).
#
#   tests/contract/schemathesis.sh          bounded run (CI): 5 examples per operation, fixed
#                                           seed, server errors / status codes / content types /
#                                           headers / response schemas; exits non-zero on any
#                                           failure
#   tests/contract/schemathesis.sh --long   every check Schemathesis has (positive data
#                                           accepted, negative data rejected, ...) for
#                                           FOVEA_CONTRACT_SECONDS (default 900); writes the
#                                           findings, grouped by operation and field, to
#                                           $OUT/findings.md; exits 1 when there are findings
#
# Any further arguments go to `schemathesis run` (e.g. --include-path /v1/filter/gaussian).
#
# Environment:
#   FOVEA_BIN               server binary (default ${CARGO_TARGET_DIR:-target}/debug/fovea, which
#                           `cargo test` builds)
#   FOVEA_CONTRACT_VENV     the virtualenv (default tests/contract/.venv, gitignored); made and
#                           refreshed from requirements.txt as needed
#   FOVEA_CONTRACT_OUT      reports and the server log (default ${CARGO_TARGET_DIR:-target}/contract)
#   FOVEA_CONTRACT_SEED     Hypothesis seed (default 20261216)
#   FOVEA_CONTRACT_SECONDS  the long run's time budget (default 900)
#   FOVEA_CONTRACT_TIMEOUT  hard bound of the bounded run in seconds (default 300)
set -euo pipefail

# The whole script is one function, read before it runs: editing the file during a run is safe.
main() {
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$root"

long=0
if [[ "${1:-}" == "--long" ]]; then
    long=1
    shift
fi

target="${CARGO_TARGET_DIR:-$root/target}"
bin="${FOVEA_BIN:-$target/debug/fovea}"
venv="${FOVEA_CONTRACT_VENV:-$here/.venv}"
out="${FOVEA_CONTRACT_OUT:-$target/contract}"
seed="${FOVEA_CONTRACT_SEED:-20261216}"
seconds="${FOVEA_CONTRACT_SECONDS:-900}"
bound="${FOVEA_CONTRACT_TIMEOUT:-300}"

log() { printf 'contract: %s\n' "$*" >&2; }

if [[ ! -x "$bin" ]]; then
    log "no server binary at $bin (build it with cargo build, or set FOVEA_BIN)"
    exit 2
fi

# --- the virtualenv --------------------------------------------------------------------------
# shellcheck source=../../.ci/venv.sh
source "$root/.ci/venv.sh"
ensure_venv "$venv" "$here/requirements.txt" schemathesis

# --- the server ------------------------------------------------------------------------------
mkdir -p "$out"
port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
base="http://127.0.0.1:$port"
server_log="$out/server.log"
"$bin" serve --addr "127.0.0.1:$port" --log-format json >"$server_log" 2>&1 &
server=$!
cleanup() {
    if kill -0 "$server" 2>/dev/null; then
        kill "$server" 2>/dev/null || true
        # SIGTERM drains (each job bounded by its deadline); do not wait past 40 s.
        for _ in $(seq 400); do
            kill -0 "$server" 2>/dev/null || break
            sleep 0.1
        done
        kill -9 "$server" 2>/dev/null || true
    fi
    wait "$server" 2>/dev/null || true
}
trap cleanup EXIT
trap 'exit 130' INT TERM

ready=0
for _ in $(seq 300); do
    if ! kill -0 "$server" 2>/dev/null; then
        log "the server exited at start; its log:"
        cat "$server_log" >&2
        exit 2
    fi
    if python3 -c "import sys, urllib.request; sys.exit(urllib.request.urlopen('$base/readyz', timeout=2).status != 200)" 2>/dev/null; then
        ready=1
        break
    fi
    sleep 0.1
done
if [[ "$ready" != 1 ]]; then
    log "the server did not become ready at $base/readyz in 30 s; its log:"
    cat "$server_log" >&2
    exit 2
fi
log "server $bin ready at $base (log: $server_log)"

# --- schemathesis ----------------------------------------------------------------------------
# Loopback only: no proxy may see these requests.
unset http_proxy https_proxy HTTP_PROXY HTTPS_PROXY all_proxy ALL_PROXY
export NO_PROXY=127.0.0.1,localhost no_proxy=127.0.0.1,localhost
export SCHEMATHESIS_HOOKS="$here/hooks.py"
cd "$out" # whatever Schemathesis writes beside its reports stays out of the tree

common=(
    "$base/openapi.json"
    --seed "$seed"
    --workers 1
    --phases examples,coverage,fuzzing
    --generation-database none
    --request-timeout 60
    --no-color
)

if [[ "$long" == 0 ]]; then
    report="$out/bounded"
    rm -rf "$report"
    # The bounded run checks the JSON form only: the document less the binary image bodies
    # (their media types and query parameters), which tests/service/binary.rs holds equal to
    # the JSON form and which the long run fuzzes (every query field multiplied the cases
    # past the CI budget).
    doc="$out/openapi-json-form.json"
    python3 - "$base/openapi.json" "$doc" <<'PY'
import json, sys, urllib.request
doc = json.load(urllib.request.urlopen(sys.argv[1], timeout=10))
for item in doc["paths"].values():
    for op in item.values():
        op["parameters"] = [p for p in op.get("parameters", []) if p.get("in") != "query"]
        if not op["parameters"]:
            del op["parameters"]
        content = op.get("requestBody", {}).get("content", {})
        for media in [m for m in content if m.startswith("image/")]:
            del content[media]
json.dump(doc, open(sys.argv[2], "w"))
PY
    start=$SECONDS
    set +e
    timeout --signal=INT --kill-after=30 "$bound" \
        "$venv/bin/schemathesis" --config-file "$here/schemathesis.toml" run "$doc" --url "$base" "${common[@]:1}" \
        --report ndjson,junit --report-dir "$report" \
        --checks not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,response_schema_conformance \
        --max-examples 5 \
        "$@"
    rc=$?
    set -e
    if [[ "$rc" == 124 || "$rc" == 130 ]]; then
        log "the bounded run exceeded ${bound} s"
        rc=1
    fi
    log "bounded run: exit $rc in $((SECONDS - start)) s (reports in $report)"
    # One line per operation in the JUnit report: the closing count.
    python3 - "$report" <<'PY' || true
import glob, sys, xml.etree.ElementTree as ET
cases = [c for f in glob.glob(sys.argv[1] + "/junit-*.xml") for c in ET.parse(f).iter("testcase")]
failed = sum(1 for c in cases if c.find("failure") is not None or c.find("error") is not None)
skipped = sum(1 for c in cases if c.find("skipped") is not None)
print(f"contract: {len(cases) - failed - skipped} passed, {failed} failed, {skipped} skipped")
PY
    exit "$rc"
fi

report="$out/long"
rm -rf "$report" "$report.txt"
mkdir -p "$report"
export FOVEA_CONTRACT_KEEP_ONE_IN=10 # leave one generated image in ten as generated
# One Schemathesis run per POST operation (and one for the GET routes), each with an equal
# share of the budget: in one run over all operations, Hypothesis spent minutes generating for
# one operation and the fuzzing phase never reached the ones after it.
mapfile -t posts < <(python3 -c "import json, sys, urllib.request
doc = json.load(urllib.request.urlopen(sys.argv[1], timeout=10))
print('\n'.join(p for p, item in doc['paths'].items() if 'post' in item))" "$base/openapi.json")
share=$((seconds / (${#posts[@]} + 1)))
((share >= 10)) || share=10
log "long run: ${#posts[@]} POST operations and the GET routes, ${share} s each"
start=$SECONDS
rc=0
run_one() { # name, filter flags...
    local name="$1" one
    shift
    set +e
    timeout --signal=INT --kill-after=30 "$((share + 120))" \
        "$venv/bin/schemathesis" --config-file "$here/schemathesis.toml" run "${common[@]}" \
        --report ndjson,junit --report-dir "$report/$name" \
        --checks all \
        --mode all \
        --max-time "$share" \
        --max-examples 1000 \
        --continue-on-failure \
        "$@" "${extra[@]}" >>"$report.txt" 2>&1
    one=$?
    set -e
    printf 'contract: %-40s exit %s\n' "$name" "$one" >&2
    ((one == 0)) || rc=1
}
extra=("$@")
run_one get --include-method GET
for path in "${posts[@]}"; do
    run_one "$(echo "${path#/v1/}" | tr '/' '_')" --include-method POST --include-path "$path"
done
log "long run: exit $rc in $((SECONDS - start)) s (full output: $report.txt)"
"$venv/bin/python" "$here/findings.py" "$report"/*/ndjson-*.ndjson --openapi "$base/openapi.json" \
    --server-log "$server_log" >"$out/findings.md"
log "findings: $out/findings.md"
exit "$rc"
}

main "$@"
