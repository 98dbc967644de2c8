#!/usr/bin/env bash
# The online human's figures for docs/BENCHMARKS.md, in one invocation: EEGMMIDB S001 from the
# tree (64 channels x 640 samples per window, 160 KiB per block) is calibrated, then Co-FB runs
# on the invisible grid with the EEG source and the online human:
#   1. lockstep, and the same run with the replayed human beside it (the cost of decoding in
#      the loop: end-to-end and step, p50/p99);
#   2. paced 100 Hz and 1 kHz: the recording streamed at its own 160 Hz, decode p50/p99 and the
#      deadline misses per agent;
#   3. the Python online human of the SDK (python/examples/lda_online_human.py, swapped in with
#      --human-cmd) against the Rust one, lockstep and paced 20/50/100 Hz: decode p50/p99,
#      end-to-end, misses;
#   4. the SDK's own cost per step: a trivial decoder (a constant posterior) in lockstep, whose
#      decode.human (block taken -> answer published) is the SDK's frame in -> method -> frame
#      out (goal: p50 <= 50 us).
#
#   scripts/bench_online.sh [OUT_DIR]      # default target/bench-online
#   COPILOT_BIN=path/to/copilot ...        # another copilot binary
#   BENCH_ONLINE_STEPS=N ...               # steps per run (default 5000)
#   COPILOT_VENV=DIR ...                   # the Python of 3. and 4. (default ~/.cache/copilot/venv)
#   BENCH_ONLINE_STAND_IN=1 ...            # oracle TD3 and wall blocker instead of the trained
#                                          # ones (no training on first use: a quick check)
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
agents=()
if [ "${BENCH_ONLINE_STAND_IN:-0}" = 1 ]; then
  agents=(--td3-cmd "$COPILOT_BIN role td3 --run {run} --seed {seed} --policy oracle"
          --blocker-cmd "$COPILOT_BIN role blocker --run {run} --seed {seed} --model wall")
fi
py="${COPILOT_VENV:-$HOME/.cache/copilot/venv}/bin/python"
pyhuman() { echo "env PYTHONPATH=$PWD/python/src $py -B $1 --run {run} --seed {seed}"; }
# The trivial decoder of 4.: the SDK and nothing else (S001's montage, a constant posterior).
cat > "$out/trivial_online_human.py" <<'TRIVIAL'
from copilot_agents import OnlineHuman
class Trivial(OnlineHuman):
    def setup(self):
        self.channels, self.fs, self.n_samples = [f"c{i}" for i in range(64)], 160.0, 640
    def decode(self, window, trial):
        return (0.4, 0.2, 0.2, 0.2)
Trivial.main()
TRIVIAL
run lockstep-online --human online "${agents[@]}"
run lockstep-replay --human replay "${agents[@]}"
run paced-100-online --human online --rate 100 "${agents[@]}"
run paced-1000-online --human online --rate 1000 "${agents[@]}"
run lockstep-python --human online --human-cmd "$(pyhuman python/examples/lda_online_human.py)" "${agents[@]}"
run lockstep-python-trivial --human online --human-cmd "$(pyhuman "$out/trivial_online_human.py")" "${agents[@]}"
for hz in 20 50 100; do
  run "paced-$hz-rust" --human online --rate "$hz" "${agents[@]}"
  run "paced-$hz-python" --human online --rate "$hz" \
    --human-cmd "$(pyhuman python/examples/lda_online_human.py)" "${agents[@]}"
done
uptime >> "$out/load.txt"
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
rows = {}
names = ["lockstep-online", "lockstep-replay", "paced-100-online", "paced-1000-online",
         "lockstep-python", "lockstep-python-trivial"]
names += [f"paced-{hz}-{who}" for hz in (20, 50, 100) for who in ("rust", "python")]
for name in names:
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
