#!/usr/bin/env bash
# Run file benchmark: format 7 (this build's recorder: step rows as predicted, bit-packed
# columns, a writer thread) against the peer, format 4 (plain bincode chunks written on the caller's thread,
# kept in the benchmark), writing and reading the same 10 240 steps in one criterion invocation
# (orchestrator/runfile/benches/runfile.rs). Prints ns per step of each, the ratios
# (peer / ours: above 1 means ours is faster) and the bytes per step of both.
#
# usage: scripts/bench_runfile.sh [--json PATH]
set -euo pipefail
cd "$(dirname "$0")/.."
JSON=""
while [ $# -gt 0 ]; do
  case "$1" in
    --json) JSON="$2"; shift 2 ;;
    -h|--help) sed -n 2,9p "$0"; exit 0 ;;
    *) echo "bench_runfile.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
  esac
done
TARGET="${CARGO_TARGET_DIR:-target}"
OUT="$(mktemp)"
trap 'rm -f "$OUT"' EXIT
cargo bench -q -p copilot-runfile --bench runfile -- --noplot 2>&1 | tee "$OUT" >&2
python3 - "$TARGET/criterion/runfile" "$OUT" "$JSON" <<'PY'
import json, re, sys, pathlib
root, log, out = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3]
steps = 10 * 1024
ns = {}
for name in ["write_format4-peer", "write_format7", "read_format4-peer", "read_format7"]:
    est = json.loads((root / name / "new" / "estimates.json").read_text())
    ns[name] = est["median"]["point_estimate"] / steps
m = re.search(r"bytes per step: format 4 ([\d.]+), format 7 ([\d.]+)", open(log).read())
res = {
    "ns_per_step": ns,
    "write_ratio_peer_over_ours": ns["write_format4-peer"] / ns["write_format7"],
    "read_ratio_peer_over_ours": ns["read_format4-peer"] / ns["read_format7"],
    "bytes_per_step": {"format4": float(m.group(1)), "format7": float(m.group(2))} if m else None,
}
for k, v in ns.items():
    print(f"{k:<22} {v:8.1f} ns/step")
print(f"write: peer/ours {res['write_ratio_peer_over_ours']:.2f}; read: peer/ours {res['read_ratio_peer_over_ours']:.2f}")
if m:
    print(f"bytes per step: format 4 {m.group(1)}, format 7 {m.group(2)}")
if out:
    pathlib.Path(out).write_text(json.dumps(res, indent=1) + "\n")
PY
