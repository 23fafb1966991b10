#!/usr/bin/env bash
# Runs every fuzz target (or the ones named) for a bounded time each, on the stable
# toolchain, and prints one summary line per target. docs/fuzzing.md says more.
#
#   fuzz/run.sh                      # every target, 60 s each
#   SECONDS_EACH=300 fuzz/run.sh path_csv model_file
#
# Environment (defaults):
#   SECONDS_EACH=60     time per target, s (libFuzzer -max_total_time)
#   RSS_LIMIT_MB=2048   memory limit of the fuzzing process (-rss_limit_mb)
#   TIMEOUT_S=10        limit per input, s (-timeout): a slower input is a hang
#   SANITIZER=none      cargo fuzz --sanitizer (none: safe Rust, the fastest; address works too)
#   JOBS=1              parallel fuzzing processes per target (-fork); the machine has 2 cores
#   NATNET_PACKETS=../../shared/natnet  real Motive packets (*.bin) added to the NatNet
#                       corpus when that folder exists (they are not copied into the repo)
#
# Needs cargo-fuzz (`cargo install cargo-fuzz --locked`). RUSTC_BOOTSTRAP=1 lets the stable
# compiler take the -Z flags cargo-fuzz passes; no nightly toolchain is needed.
set -euo pipefail

cd "$(dirname "$0")"
SECONDS_EACH=${SECONDS_EACH:-60}
RSS_LIMIT_MB=${RSS_LIMIT_MB:-2048}
TIMEOUT_S=${TIMEOUT_S:-10}
SANITIZER=${SANITIZER:-none}
JOBS=${JOBS:-1}
NATNET_PACKETS=${NATNET_PACKETS:-../../shared/natnet}
export RUSTC_BOOTSTRAP=1

ALL=(dataset_csv model_file path_csv exec_protocol natnet_packet valvebox_datagram)
TARGETS=("$@")
[ ${#TARGETS[@]} -eq 0 ] && TARGETS=("${ALL[@]}")

# the longest input tried per target, bytes (the dataset seed that identifies is 29 KB)
max_len() {
    case "$1" in
        dataset_csv) echo 65536 ;;
        model_file) echo 16384 ;;
        *) echo 4096 ;;
    esac
}

command -v cargo-fuzz >/dev/null || {
    echo "cargo-fuzz is not installed: cargo install cargo-fuzz --locked" >&2
    exit 2
}

status=0
summary=()
for t in "${TARGETS[@]}"; do
    mkdir -p "corpus/$t" "artifacts/$t"
    cp -n seeds/"$t"/* "corpus/$t/" 2>/dev/null || true
    if [ "$t" = natnet_packet ] && [ -d "$NATNET_PACKETS" ]; then
        cp -n "$NATNET_PACKETS"/*.bin "corpus/$t/" 2>/dev/null || true
    fi
    log="artifacts/$t/run.log"
    fork=()
    [ "$JOBS" -gt 1 ] && fork=(-fork="$JOBS" -ignore_crashes=0)
    echo "== $t: ${SECONDS_EACH} s, rss ${RSS_LIMIT_MB} MB, ${TIMEOUT_S} s per input" >&2
    set +e
    cargo fuzz run --sanitizer "$SANITIZER" "$t" "corpus/$t" -- \
        -max_total_time="$SECONDS_EACH" -rss_limit_mb="$RSS_LIMIT_MB" \
        -timeout="$TIMEOUT_S" -max_len="$(max_len "$t")" -print_final_stats=1 \
        -artifact_prefix="artifacts/$t/" "${fork[@]}" >"$log" 2>&1
    rc=$?
    set -e
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*')
    found=$(find "artifacts/$t" -type f \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) | wc -l)
    line="$t: rc $rc, ${execs:-?} execs (${rate:-?}/s), cov ${cov:-?}, corpus $(ls "corpus/$t" | wc -l), findings $found"
    summary+=("$line")
    echo "$line" >&2
    [ "$rc" -ne 0 ] && status=1 && tail -30 "$log" >&2
done
printf '%s\n' "${summary[@]}"
exit $status
