#!/usr/bin/env bash
# Does the code at HEAD behave exactly as the code at REF? Builds `copilot` at both commits and
# compares, byte for byte:
#   - runs.csv and summary.csv of `copilot reproduce` (the whole in-process study, seed 1);
#   - the steps of lockstep multi-process runs (`copilot run`, trained agents, replayed human, and
#     `--agents stand-in`; both grids): every step's state, answers, decision, layer, authority,
#     veto and flags, exported as CSV by `copilot export` with the wall-clock columns dropped
#     (timestamps and latencies differ between any two runs of the same code).
#
#   scripts/same_behaviour.sh REF [--json PATH]     # e.g. scripts/same_behaviour.sh e847b4e
#
# Exit 0 when every file is identical, 1 when one differs (the differing files are named), 2 on
# a usage or build error. Both builds are release builds in their own target folders under
# $WORK (default: a temporary folder), so nothing of the working tree's target/ is reused.
set -euo pipefail
cd "$(dirname "$0")/.."
REF="${1:?usage: scripts/same_behaviour.sh REF [--json PATH]}"
JSON=""
if [ "${2:-}" = "--json" ]; then JSON="${3:?--json needs a path}"; fi
WORK="${WORK:-$(mktemp -d)}"
HEAD_DIR="$PWD"
mkdir -p "$WORK"
echo "[same_behaviour] work folder $WORK"

if ! git rev-parse --verify --quiet "$REF^{commit}" >/dev/null; then
  echo "error: $REF is not a commit of this repository" >&2
  exit 2
fi
rm -rf "$WORK/ref"
git worktree add --detach "$WORK/ref" "$REF" >/dev/null
trap 'git worktree remove --force "$WORK/ref" >/dev/null 2>&1 || true' EXIT

build() { # DIR NAME: `copilot`, and `copilot-export` where the export is a binary of its own
  local pkgs=(-p copilot-cli)
  if [ -f "$1/orchestrator/export/src/main.rs" ]; then pkgs+=(-p copilot-export); fi
  (cd "$1" && CARGO_TARGET_DIR="$WORK/target-$2" cargo build --release --bins "${pkgs[@]}" -q) ||
    { echo "error: building $2 failed" >&2; exit 2; }
}
build "$WORK/ref" ref
build "$HEAD_DIR" head

drop_wall_clock() { # CSV -> CSV without the columns that hold times
  python3 - "$1" <<'EOF'
import csv, sys
rows = list(csv.reader(open(sys.argv[1], newline="")))
head = rows[0]
keep = [i for i, c in enumerate(head)
        if not (c.startswith("t_") or c.endswith("_ns") or c.endswith("_us") or "latency" in c)]
w = csv.writer(sys.stdout, lineterminator="\n")
for r in rows:
    w.writerow([r[i] for i in keep])
EOF
}

outcome() { # NAME (ref|head) -> its files in $WORK/out-NAME
  local bin="$WORK/target-$1/release" out="$WORK/out-$1" exporter
  if [ -x "$bin/copilot-export" ]; then exporter=("$bin/copilot-export"); else exporter=("$bin/copilot" export); fi
  rm -rf "$out"
  mkdir -p "$out"
  # Every artifact (TD3, blocker, calibration) is made afresh in this side's own cache.
  export XDG_CACHE_HOME="$WORK/cache-$1"
  "$bin/copilot" reproduce --out "$out/reproduce" --quiet >"$out/reproduce.log" 2>&1
  local n=0
  for args in "--env invisible" "--env visible" "--env invisible --agents stand-in" "--env visible --scheme eeg-nb"; do
    n=$((n + 1))
    # shellcheck disable=SC2086
    "$bin/copilot" run $args --steps 500 --seed 7 --quiet --run "sb$$-$1-$n" \
      --record "$out/run$n.run" >"$out/run$n.log" 2>&1
    "${exporter[@]}" "$out/run$n.run" --format csv --out "$out/run$n.csv" >/dev/null
    drop_wall_clock "$out/run$n.csv" >"$out/run$n.steps.csv"
  done
}
outcome ref
outcome head

differ=()
same=()
for f in reproduce/runs.csv reproduce/summary.csv run1.steps.csv run2.steps.csv run3.steps.csv run4.steps.csv; do
  if cmp -s "$WORK/out-ref/$f" "$WORK/out-head/$f"; then
    same+=("$f")
  else
    differ+=("$f")
  fi
done
echo "[same_behaviour] $REF vs HEAD ($(git rev-parse --short HEAD)): ${#same[@]} identical, ${#differ[@]} different"
for f in "${same[@]}"; do echo "  identical  $f ($(wc -l <"$WORK/out-head/$f") lines)"; done
for f in "${differ[@]}"; do echo "  DIFFERENT  $f"; done
if [ -n "$JSON" ]; then
  python3 - "$JSON" "$REF" "$(git rev-parse HEAD)" "${#differ[@]}" "${same[@]}" -- "${differ[@]}" <<'EOF'
import json, sys
path, ref, head, _n = sys.argv[1:5]
rest = sys.argv[5:]
cut = rest.index("--")
json.dump({"ref": ref, "head": head, "identical": rest[:cut], "different": rest[cut + 1:]},
          open(path, "w"), indent=2)
EOF
fi
[ "${#differ[@]}" -eq 0 ]
