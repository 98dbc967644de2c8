#!/usr/bin/env bash
# Fuzz every parser that reads outside input (GDF, MAT/Kaya, EDF+, the artifact envelope) with
# cargo-fuzz (libFuzzer; needs a nightly toolchain and `cargo install cargo-fuzz`).
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]     # default 120 s, all four targets
#
# Seeds come from the project's own test writers (fuzz/examples/make_seeds.rs); findings land
# in fuzz/artifacts/<target>/ and make the script exit non-zero.
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-120}"
shift || true
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(gdf mat_kaya edf artifact)
cargo run --quiet --manifest-path fuzz/Cargo.toml --example make_seeds -- fuzz
# Build all targets once, then run the binaries: a `cargo fuzz run` per target would rebuild
# whenever the working tree changed in between.
nice -n 10 cargo +nightly fuzz build -O
bin=fuzz/target/x86_64-unknown-linux-gnu/release
for t in "${targets[@]}"; do
  echo "== fuzz $t for ${secs}s" >&2
  mkdir -p "fuzz/artifacts/$t"
  # 64 KiB inputs: a GDF header for the 25 channels of BCI IV 2a alone is 6.6 KiB.
  nice -n 10 "$bin/$t" "fuzz/corpus/$t" -artifact_prefix="fuzz/artifacts/$t/" \
    -max_total_time="$secs" -max_len=65536 -rss_limit_mb=2048 -timeout=10 -print_final_stats=1
done
