#!/usr/bin/env bash
# The online human's figures for docs/BENCHMARKS.md, in one invocation: EEGMMIDB S001 from the
# tree (64 channels x 640 samples per window, 160 KiB per block) is calibrated, then Co-FB runs
# on the invisible grid with the EEG source and the online human:
#   1. lockstep, and the same run with the replayed human beside it (the cost of decoding in
#      the loop: end-to-end and step, p50/p99);
#   2. paced 100 Hz and 1 kHz: the recording streamed at its own 160 Hz, decode p50/p99 and the
#      deadline misses per agent.
#
#   scripts/bench_online.sh [OUT_DIR]      # default target/bench-online
#   COPILOT_BIN=path/to/copilot ...        # another copilot binary
#   BENCH_ONLINE_STEPS=N ...               # steps per run (default 5000)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/bench-online}"
steps="${BENCH_ONLINE_STEPS:-5000}"
mkdir -p "$out"
if [ -z "${COPILOT_BIN:-}" ]; then
  cargo build --release -q --bin copilot
  COPILOT_BIN=target/release/copilot
fi
"$COPILOT_BIN" calibrate --dataset eegmmidb --path tests/data/eegmmidb/S001 --out "$out" \
  --permutations 0 > "$out/calibrate.txt"
cal="$out/eegmmidb-s01.calb"
uptime > "$out/load.txt"
run() {
  local name="$1"; shift
  echo "== $name: $*" >&2
  "$COPILOT_BIN" run --scheme co-fb --env invisible --steps "$steps" --seed 1 --quiet \
    --calibration "$cal" --cache "$out/cache" --record "$out/$name.run" \
    --json "$out/$name.json" "$@" > "$out/$name.txt" 2> "$out/$name.log"
}
run lockstep-online --human online
run lockstep-replay --human replay
run paced-100-online --human online --rate 100
run paced-1000-online --human online --rate 1000
uptime >> "$out/load.txt"
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
rows = {}
for name in ["lockstep-online", "lockstep-replay", "paced-100-online", "paced-1000-online"]:
    d = json.load(open(f"{out}/{name}.json"))
    lat = d["latency"]["stages"]
    def q(stage, k):
        s = lat.get(stage)
        return None if s is None else round(s[k], 1)
    rows[name] = {
        "end_to_end_p50_us": q("end-to-end", "p50_us"),
        "end_to_end_p99_us": q("end-to-end", "p99_us"),
        "decode_p50_us": q("decode.human", "p50_us"),
        "decode_p99_us": q("decode.human", "p99_us"),
        "state_to_block_p50_us": q("state->eeg-block", "p50_us"),
        "block_to_human_p50_us": q("eeg-block->human", "p50_us"),
        "block_to_human_p99_us": q("eeg-block->human", "p99_us"),
        "deadline_misses": d["latency"]["deadline_misses"],
    }
for name, r in rows.items():
    print(name, json.dumps(r))
json.dump(rows, open(f"{out}/summary.json", "w"), indent=1)
PY
echo "summary: $out/summary.json; load: $(tr '\n' ' ' < "$out/load.txt")" >&2
