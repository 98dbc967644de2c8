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
# The workspace's default members: everything but the fuzz targets (scripts/fuzz.sh runs those).
# With the live LSL source, as the cross-process tests build the binaries (tests/tests/common).
cargo build --bins --features copilot-cli/lsl
cargo test -- --test-threads="${COPILOT_TEST_THREADS:-2}"
