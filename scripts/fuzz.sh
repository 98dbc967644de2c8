#!/usr/bin/env bash
# Fuzz every parser that reads outside input (GDF with BCI IV 2a, MAT/Kaya, EDF+, EEGMMIDB
# epoching, the artifact envelope, the run file) with cargo-fuzz (libFuzzer; needs a nightly
# toolchain and `cargo install cargo-fuzz`).
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]     # default 120 s, all six targets
#
# Seeds come from the project's own test writers (fuzz/examples/make_seeds.rs); findings land
# in fuzz/artifacts/<target>/ and make the script exit non-zero.
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-120}"
shift || true
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(gdf mat_kaya edf eegmmidb artifact runfile)
cargo run --quiet --manifest-path fuzz/Cargo.toml --example make_seeds -- fuzz
# Build all targets once, then run the binaries: a `cargo fuzz run` per target would rebuild
# whenever the working tree changed in between. The instrumented (ASan, nightly) build has its
# own target directory so that it never invalidates the normal one.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR_FUZZ:-fuzz/target}"
nice -n 10 cargo +nightly fuzz build -O
bin="$CARGO_TARGET_DIR/x86_64-unknown-linux-gnu/release"
# FUZZ_JOBS targets at a time (default 1; each libFuzzer process uses one core).
jobs="${FUZZ_JOBS:-1}"
status=0
running=0
for t in "${targets[@]}"; do
  echo "== fuzz $t for ${secs}s" >&2
  mkdir -p "fuzz/artifacts/$t" "fuzz/corpus/$t"
  # 64 KiB inputs: a GDF header for the 25 channels of BCI IV 2a alone is 6.6 KiB.
  nice -n 10 "$bin/$t" "fuzz/corpus/$t" -artifact_prefix="fuzz/artifacts/$t/" \
    -max_total_time="$secs" -max_len=65536 -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    > "fuzz/artifacts/$t.log" 2>&1 &
  running=$((running + 1))
  if [ "$running" -ge "$jobs" ]; then
    wait -n || status=1
    running=$((running - 1))
  fi
done
while [ "$running" -gt 0 ]; do
  wait -n || status=1
  running=$((running - 1))
done
for t in "${targets[@]}"; do
  echo "== $t: $(grep -E '^stat::number_of_executed_units|^Done' "fuzz/artifacts/$t.log" | tr '\n' ' ')" >&2
done
if [ "$status" -ne 0 ]; then
  echo "fuzz.sh: a target found a crash: see fuzz/artifacts/<target>/ and fuzz/artifacts/<target>.log" >&2
fi
exit "$status"
