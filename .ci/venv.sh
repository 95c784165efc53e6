# Sourced by the shell scripts that need a pinned Python tool (docker/check.sh,
# tests/contract/schemathesis.sh): one way to make and refresh a virtualenv.
#
#   ensure_venv VENV REQUIREMENTS PROBE
#
# Makes VENV from REQUIREMENTS (pip, pinned versions) unless VENV/bin/PROBE exists and the
# requirements' SHA-256 recorded in VENV/.requirements.sha256 is current. Installs Debian's
# python3-venv first when python3 lacks the venv module and this is root with apt-get.
# Messages go to stderr through the caller's `log` function.
ensure_venv() {
    local venv="$1" requirements="$2" probe="$3"
    local stamp="$venv/.requirements.sha256" want
    want="$(sha256sum "$requirements" | cut -d' ' -f1)"
    if [[ -x "$venv/bin/$probe" && "$(cat "$stamp" 2>/dev/null)" == "$want" ]]; then
        return 0
    fi
    if ! python3 -c 'import ensurepip, venv' 2>/dev/null; then
        if [[ "$(id -u)" == 0 ]] && command -v apt-get >/dev/null; then
            log "python3 has no venv/ensurepip: installing python3-venv"
            DEBIAN_FRONTEND=noninteractive apt-get install -y -q python3-venv >/dev/null ||
                { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q python3-venv >/dev/null; }
        else
            log "python3 has no venv module and it cannot be installed here (not root or no apt-get)"
            exit 2
        fi
    fi
    log "creating $venv from $requirements"
    rm -rf "$venv"
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$requirements"
    echo "$want" >"$stamp"
}
