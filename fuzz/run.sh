#!/bin/sh
# Runs one fuzz target for SECONDS (default 600) under nice, from the committed seeds:
#   fuzz/run.sh decode_png 600
# New inputs go to fuzz/corpus-work/TARGET (not committed), crashes to fuzz/artifacts/TARGET.
# Needs cargo-fuzz (`cargo install cargo-fuzz`) and a C++ compiler; RUSTC_BOOTSTRAP=1 lets
# cargo-fuzz's sanitizer flags through on the stable toolchain.
set -eu
t=${1:?target}
secs=${2:-600}
cd "$(dirname "$0")"
mkdir -p "corpus-work/$t"
RUSTC_BOOTSTRAP=1 exec nice -n "${NICE:-19}" cargo fuzz run "$t" "corpus-work/$t" "corpus/$t" -- \
  -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1
