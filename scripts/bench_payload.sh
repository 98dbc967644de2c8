#!/usr/bin/env bash
# Payload-size sweep (docs/BENCHMARKS.md, "Payload sizes"): one-way latency and throughput of an
# EEG block (80-byte header + payload) between two processes over iceoryx2 (the project's
# loaned-slice block service), a Unix domain socket, and Zenoh 1.x in peer mode over localhost
# TCP, without and with Zenoh's shared memory. Sizes: 256 B (1 sample x 64 ch), 1, 4, 16, 64 KiB,
# 160 KiB (4 s x 64 ch x 160 Hz) and 4 MiB; every size paced at RATE Hz (latency) and back to
# back (throughput). Prints the table, the p99 ratios against iceoryx2, the crossover size and
# the issue's goals; writes every figure to one JSON document (default: bench/payload.json).
#
# The benchmark is its own package (orchestrator/payload-bench) and not a default member of the
# workspace, so the README's build and `cargo test` never compile Zenoh.
#
# Usage: scripts/bench_payload.sh [OUT.json] [extra copilot-payload-bench arguments...]
# Environment:
#   MESSAGES=2000 LARGE_MESSAGES=200 (per size; sizes >= 1 MiB use LARGE_MESSAGES) RATE=1000
#   SIZES=256,1KiB,... (default: the sweep above) TRANSPORTS=iceoryx2,uds,zenoh,zenoh-shm
#   TOUCH=page|all (how much of a payload the subscriber reads) BIN_DIR=target/release
#   RECEIVE=event|spin (how the iceoryx2 and socket subscribers wait; default event)
set -euo pipefail

cd "$(dirname "$0")/.."
OUT=${1:-bench/payload.json}
shift || true
mkdir -p "$(dirname "$OUT")"
MESSAGES=${MESSAGES:-2000}
LARGE_MESSAGES=${LARGE_MESSAGES:-200}
RATE=${RATE:-1000}
TOUCH=${TOUCH:-page}
RECEIVE=${RECEIVE:-event}
BIN_DIR=${BIN_DIR:-${CARGO_TARGET_DIR:-target}/release}
BENCH="$BIN_DIR/copilot-payload-bench"
cargo build --release -p copilot-payload-bench
ARGS=(--messages "$MESSAGES" --large-messages "$LARGE_MESSAGES" --rate "$RATE" --touch "$TOUCH"
      --receive "$RECEIVE"
      --json "$OUT")
if [ -n "${SIZES:-}" ]; then ARGS+=(--sizes "$SIZES"); fi
if [ -n "${TRANSPORTS:-}" ]; then ARGS+=(--transports "$TRANSPORTS"); fi
echo "load before: $(uptime)"
"$BENCH" "${ARGS[@]}" "$@"
