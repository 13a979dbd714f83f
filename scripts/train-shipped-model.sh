#!/usr/bin/env bash
# Trains the shipped tiny TransDexNet model (model/shipped/transdexnet-tiny.onnx) with the project's
# own pipeline on the shipped video, and writes its evaluation report (model/shipped/eval/):
#   data/video/human_hand.mp4 -> transdexnet.dataset.build (seeded, 2 s clips, splits by clip)
#   -> transdexnet.train --config tiny (CPU, one thread, fixed seed) -> transdexnet.export
#   -> model/shipped/report.py (transdexnet.evaluate + the HandIK rows; docs/MODEL_CARD.md).
# A pipeline demonstration, not a usable model: docs/MODEL_CARD.md says what it is.
#
# Needs: scripts/python-env.sh, scripts/model-env.sh, scripts/hand-models.sh (models/mediapipe) and a
# built teleopd (target/release or target/debug; `cargo build --release -p teleopd`).
#   scripts/train-shipped-model.sh [--work DIR] [--out DIR] [--reuse-data] [--config NAME --epochs N]
# --work: scratch (dataset ≈ 270 MB, run, landmarks; default .cache/shipped-model, git-ignored);
# --out: where the model and eval/ go (default model/shipped); --reuse-data: keep WORK/data if built.
# --config: the same recipe for another configuration (light: docs/MODEL_CARD.md), written as
# OUT/transdexnet-NAME.onnx; it needs an --out other than model/shipped (the shipped model stays).
# --epochs: fewer or more than the recipe's 40 (also EPOCHS=N).
set -euo pipefail
cd "$(dirname "$0")/.."

work=.cache/shipped-model
out=model/shipped
reuse=0
config=tiny
epochs=
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --reuse-data) reuse=1; shift ;;
    --config) config=$2; shift 2 ;;
    --epochs) epochs=$2; shift 2 ;;
    *) echo "usage: $0 [--work DIR] [--out DIR] [--reuse-data] [--config NAME] [--epochs N]" >&2; exit 2 ;;
  esac
done

fail() { echo "train-shipped-model.sh: $*" >&2; exit 1; }
if [ "$config" != tiny ] && [ "$(realpath -m "$out")" = "$(realpath -m model/shipped)" ]; then
  fail "--config $config: give an --out other than model/shipped (that folder is the shipped tiny model's)"
fi

# The recipe. Seed 0 everywhere. 2 s clips: the 20.7 s video gives 11 sources; --test 0.2 / --val 0.1
# of them make 2 test clips and 1 validation clip, whole clips, never frames of one clip in two splits.
SEED=0
CLIP_SECONDS=2
VAL=0.1
TEST=0.2
# Epochs: ~5 CPU minutes on one thread of this 2-core machine (docs/MODEL_CARD.md has the measured time).
EPOCHS=${epochs:-${EPOCHS:-40}}
name=transdexnet-$config
video=data/video/human_hand.mp4

py=$PWD/.venv-model/bin/python
[ -x "$py" ] || fail ".venv-model missing: run scripts/model-env.sh"
teleopd=
for b in target/release/teleopd target/debug/teleopd; do
  [ -x "$b" ] && { teleopd=$PWD/$b; break; }
done
[ -n "$teleopd" ] || fail "no teleopd binary: cargo build --release -p teleopd"
[ -f models/mediapipe/hand_landmark_lite.onnx ] || fail "models/mediapipe missing: run scripts/hand-models.sh"

# One thread everywhere: determinism (the same reduction order on every run) and a busy machine.
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONHASHSEED=0
export TELEOPD_BIN=$teleopd
mkdir -p "$work" "$out/eval"
work=$(cd "$work" && pwd)
out=$(cd "$out" && pwd)

t0=$(date +%s)
if [ $reuse = 1 ] && [ -f "$work/data/meta.json" ]; then
  echo "== dataset: reusing $work/data"
else
  echo "== dataset: $video -> $work/data"
  rm -rf "$work/data"
  (cd model && "$py" -m transdexnet.dataset.build --input "../$video" --out "$work/data" --seed $SEED \
     --clip-seconds $CLIP_SECONDS --val $VAL --test $TEST --teleopd "$teleopd" --no-progress)
fi
t1=$(date +%s)

echo "== train: $config, $EPOCHS epochs, seed $SEED, CPU, 1 thread"
rm -rf "$work/run"
(cd model && "$py" -m transdexnet.train --config "$config" --data "$work/data" --out "$work/run" \
   --epochs "$EPOCHS" --seed $SEED --device cpu --threads 1 --no-progress)
t2=$(date +%s)

echo "== export: $out/$name.onnx"
(cd model && "$py" -m transdexnet.export "$work/run/ckpt.pt" --out "$out/$name.onnx" \
   --data "$work/data" > "$work/export.log")
# The export report names local paths; the committed copy names the file only.
"$py" - "$out" "$work" "$name" <<'EOF'
import json, sys
from pathlib import Path
out, work, name = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
r = json.loads((out / f"{name}.export.json").read_text())
r["model"] = f"{name}.onnx"
run = json.loads((work / "run" / "run.json").read_text())
run["data"] = "data/video/human_hand.mp4 via transdexnet.dataset.build"
r["training"] = run
r["dataset"] = {k: v for k, v in json.loads((work / "data" / "meta.json").read_text()).items()
                if k in ("builder_version", "seed", "labels", "splits", "counts", "clip_seconds", "versions")}
(out / f"{name}.json").write_text(json.dumps(r, indent=1) + "\n")
(out / f"{name}.export.json").unlink()
EOF
cp "$work/run/log.csv" "$out/train-log.csv"
cp "$work/run/loss.png" "$out/loss.png"
(cd "$out" && sha256sum "$name.onnx" > "$name.onnx.sha256")
t3=$(date +%s)

echo "== evaluate: test split, against HandIK"
"$py" model/shipped/report.py --model "$out/$name.onnx" --data "$work/data" --video "$video" \
  --work "$work/baselines" --out "$out/eval" --teleopd "$teleopd"
t4=$(date +%s)

echo "== seconds: dataset $((t1 - t0)), train $((t2 - t1)), export $((t3 - t2)), evaluate $((t4 - t3)), total $((t4 - t0))"
cat "$out/$name.onnx.sha256"
