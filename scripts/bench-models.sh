#!/usr/bin/env bash
# Exports the TransDexNet models the speed benchmarks run (benches/transdexnet.rs reads every .onnx
# under models/bench/) into the git-ignored models/bench/:
#   transdexnet-full.onnx, transdexnet-full.int8.onnx    the paper's ViT-B/16 + 8-layer decoder
#   transdexnet-light.onnx, transdexnet-light.int8.onnx  the light configuration (docs/TRANSDEXNET.md)
# Each is the human branch with seeded random initial weights (`transdexnet.export --random-init`):
# the real graph, size and contract (input, output, joint names of hand-specs/shadow_right.toml, units
# rad; the metadata's transdexnet.weights says they are untrained) — the benchmarks measure speed, not
# accuracy. int8: the package's dynamic per-channel quantisation (`--int8`). Beside each model its
# export report (.export.json: ORT vs PyTorch, int8 error vs fp32) and a stamp of its inputs.
#
#   scripts/bench-models.sh [--measure] [--force]
# Idempotent: a model is skipped when its files exist and its stamp (config name, seed, the sources of
# the model (its named configs) and the exporter, the hand spec, the pinned packages, this script)
# matches. --force re-exports.
# --measure: also times every model in ONNX Runtime, batch 1, 1 and 2 intra-op threads
# (`transdexnet.bench`: 5 warm-up runs, 3 blocks of 50) into models/bench/bench.json.
# Needs scripts/model-env.sh (.venv-model). The full export takes about 1.5 min and 8.4 GB of memory.
set -euo pipefail
cd "$(dirname "$0")/.."

measure=0
force=0
while [ $# -gt 0 ]; do
  case "$1" in
    --measure) measure=1; shift ;;
    --force) force=1; shift ;;
    *) echo "usage: $0 [--measure] [--force]" >&2; exit 2 ;;
  esac
done

fail() { echo "bench-models.sh: $*" >&2; exit 1; }

py=$PWD/.venv-model/bin/python
[ -x "$py" ] || fail ".venv-model missing: run scripts/model-env.sh"
out=models/bench
SEED=0
CONFIGS=(full light)
mkdir -p "$out"
export OMP_NUM_THREADS=1 PYTHONHASHSEED=0

for cfg in "${CONFIGS[@]}"; do
  onnx=$out/transdexnet-$cfg.onnx
  int8=$out/transdexnet-$cfg.int8.onnx
  stamp=$out/transdexnet-$cfg.stamp
  # The named configs live in model.py, so its hash covers a changed config too.
  want=$( { echo "config $cfg seed $SEED"; sha256sum model/transdexnet/model.py model/transdexnet/export.py \
            model/transdexnet/spec.py hand-specs/shadow_right.toml model/requirements.txt "$0"; } | sha256sum | cut -d' ' -f1)
  if [ $force = 0 ] && [ -f "$onnx" ] && [ -f "$int8" ] && [ "$(cat "$stamp" 2>/dev/null)" = "$want" ]; then
    echo "== $cfg: up to date ($onnx, $int8)"
    continue
  fi
  echo "== $cfg: exporting $onnx and $int8 (random initial weights, seed $SEED)"
  rm -f "$stamp" "$onnx" "$int8"
  t0=$(date +%s)
  (cd model && "$py" -m transdexnet.export --random-init "$cfg" --seed $SEED --int8 --out "../$onnx" > /dev/null) \
    || fail "export of $cfg failed"
  echo "$want" > "$stamp"
  echo "   $(( $(date +%s) - t0 )) s"
done

echo "== models/bench:"
for f in "$out"/*.onnx; do
  printf '%14s B  %s\n' "$(stat -c %s "$f")" "$f"
done

if [ $measure = 1 ]; then
  echo "== ONNX Runtime, batch 1, threads 1 and 2 (load average: $(cut -d' ' -f1-3 /proc/loadavg))"
  models=()
  for cfg in "${CONFIGS[@]}"; do
    models+=("../$out/transdexnet-$cfg.onnx" "../$out/transdexnet-$cfg.int8.onnx")
  done
  (cd model && "$py" -m transdexnet.bench "${models[@]}" --threads 1 2 --json "../$out/bench.json")
fi
