#!/usr/bin/env bash
# The whole test suite: the Rust workspace (unit, property and cross-process tests) and the
# cross-checks against independent implementations (scikit-learn, SciPy, MNE, iceoryx2's Python
# binding), which the Rust tests run through a pinned virtual environment outside the tree.
#
#   scripts/test.sh            # everything
#   COPILOT_VENV=/path ...     # reuse another virtual environment
#   COPILOT_SKIP_PY=1 ...      # Rust only (the Python cross-checks then report themselves skipped)
set -euo pipefail
cd "$(dirname "$0")/.."

export COPILOT_VENV="${COPILOT_VENV:-$HOME/.cache/copilot/venv}"
if [ "${COPILOT_SKIP_PY:-0}" != "1" ]; then
  scripts/setup_venv.sh
fi

# Two cores: keep the build and the test runner from oversubscribing the machine.
export CARGO_BUILD_JOBS="${CARGO_BUILD_JOBS:-2}"
# The workspace's default members (everything but the fuzz targets and the payload benchmark),
# built once: the binaries the cross-process tests start, the tests and the examples in one
# feature resolution, the one `cargo test` uses (tests/tests/common/mod.rs, BUILD_ARGS), so that
# `cargo test` compiles nothing more. With the live LSL source.
phase() { printf '[test.sh] %s: %s s\n' "$1" "$(( $(date +%s) - $2 ))"; }
t0=$(date +%s)
cargo build --bins --tests --examples --features copilot-cli/lsl
phase build "$t0"
t1=$(date +%s)
cargo test --no-fail-fast --features copilot-cli/lsl -- --test-threads="${COPILOT_TEST_THREADS:-2}"
phase tests "$t1"
