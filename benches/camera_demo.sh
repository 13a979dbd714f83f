#!/usr/bin/env bash
# The camera demo's latency and CPU, reproducibly: config/camera-video.toml (the
# shipped hand video at 30 fps → camera → landmarks → retarget → Shadow and
# Inspire, recorded) run for SECONDS on its own bus and runtime dir, then
#   * per stage, latency from the frame's capture time (`teleopd status`): the
#     camera stage stamps capture_time_ns when it starts reading a frame; the
#     landmark stage copies it into each HandLandmarks header, retarget forwards
#     that header into the HandCommand (Header::forwarded keeps capture time),
#     and the hands measure now − capture_time_ns on receipt: the hands' column
#     is capture → hand command;
#   * CPU of every stage process from /proc/<pid>/stat over CPU_SECONDS in the
#     middle of the run, and of a stage with its children (the camera's FFmpeg
#     decoder, restarted on every loop: live children + reaped ones' cutime).
# The status latency window is each stage's last 4096 samples; the default
# 150 s run rolls it past start-up (model loading, the first detection) for the
# hands (30 commands/s) — the report says whether it did.
#
#   benches/camera_demo.sh [SECONDS=150] [CPU_SECONDS=20]     (≈ SECONDS + build)
#   MODEL=lite benches/camera_demo.sh                          the lite models
#   CONFIG=config/camera-transdexnet.toml INFER_MODEL=M.onnx benches/camera_demo.sh
#       another demo config; INFER_MODEL swaps its [[infer]] model (benches/infer_demo.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_RUN=${1:-150}
CPU_S=${2:-20}
MODEL=${MODEL:-full}
CONFIG=${CONFIG:-config/camera-video.toml}
INFER_MODEL=${INFER_MODEL:-}
SWAP=()
if [[ -n $INFER_MODEL ]]; then
    [[ -f $INFER_MODEL ]] || { echo "INFER_MODEL $INFER_MODEL: no such file" >&2; exit 1; }
    grep -q '^model = "[^"]*\.onnx"' "$CONFIG" || { echo "$CONFIG has no ONNX model line" >&2; exit 1; }
    SWAP=(-e "s|^model = \"[^\"]*\.onnx\"|model = \"$(realpath "$INFER_MODEL")\"|")
fi
cargo build --release -p teleopd --quiet
BIN=$PWD/target/release/teleopd
WORK=$(mktemp -d /tmp/teleopd-camera-demo.XXXXXX)
trap 'rm -rf "$WORK"' EXIT
mkdir -p "$WORK/run"
sed -e "s|^dir = \"sessions\"|dir = \"$WORK/sessions\"|" \
    -e "s|^model = \"full\"|model = \"$MODEL\"|" "${SWAP[@]}" "$CONFIG" > "$WORK/config.toml"
export TELEOPD_IPC_PREFIX="camdemo$$" TELEOPD_RUNTIME_DIR="$WORK/run"
echo "camera demo: $CONFIG, $SECONDS_RUN s, landmark model $MODEL${INFER_MODEL:+, infer model $INFER_MODEL}, nproc $(nproc), load $(cut -d' ' -f1-3 /proc/loadavg)" >&2
"$BIN" run --config "$WORK/config.toml" --duration "$SECONDS_RUN" --quiet > "$WORK/log" 2>&1 &
DAEMON=$!

ticks() { # utime + stime (+ cutime + cstime with "all") of a pid, in clock ticks
    awk -v all="${2:-}" '{ sub(/^.*\) /, ""); print $12 + $13 + (all ? $14 + $15 : 0) }' \
        "/proc/$1/stat" 2>/dev/null || echo 0
}
tree_ticks() { # a stage and its children: FFmpeg restarts on every loop of the video, and a
    # decoder that ended is in its parent's cutime/cstime once reaped
    local t
    t=$(ticks "$1" all)
    for c in $(pgrep -P "$1"); do t=$(( t + $(ticks "$c" all) )); done
    echo "$t"
}
pids() { # "pid name" of every stage process
    for p in $(pgrep -P "$DAEMON"); do
        echo "$p $(tr '\0' ' ' < "/proc/$p/cmdline" | sed -e 's|.*\.toml ||' -e 's| *$||' -e 's| |-|g')"
    done
    echo "$DAEMON supervisor"
}
START=$(( SECONDS_RUN / 2 - CPU_S / 2 ))
(( START < 10 )) && START=10
sleep "$START"
LOAD0=$(cut -d' ' -f1-3 /proc/loadavg)
mapfile -t PROCS < <(pids)
declare -A T0
declare -A C0
for line in "${PROCS[@]}"; do set -- $line; T0[$1]=$(ticks "$1"); C0[$1]=$(tree_ticks "$1"); done
T_START=$(date +%s.%N)
sleep "$CPU_S"
T_END=$(date +%s.%N)
HZ=$(getconf CLK_TCK)
CPU_LINES=()
for line in "${PROCS[@]}"; do
    set -- $line
    CPU_LINES+=("$2 $(ticks "$1") ${T0[$1]}")
    own=$(ticks "$1"); tree=$(tree_ticks "$1")
    if [[ $2 != supervisor ]] && (( tree - C0[$1] > own - T0[$1] + 1 )); then
        CPU_LINES+=("$2+children $tree ${C0[$1]}")
    fi
done
LOAD1=$(cut -d' ' -f1-3 /proc/loadavg)
# Status just before the end (the daemon removes it when it stops).
sleep $(( SECONDS_RUN - START - CPU_S - 3 > 0 ? SECONDS_RUN - START - CPU_S - 3 : 0 ))
"$BIN" status --json > "$WORK/status.json"
LOAD2=$(cut -d' ' -f1-3 /proc/loadavg)
wait "$DAEMON" || { echo "daemon failed:" >&2; tail -20 "$WORK/log" >&2; exit 1; }

python3 - "$WORK/status.json" "$HZ" "$T_START" "$T_END" "$LOAD0" "$LOAD1" "$LOAD2" "${CPU_LINES[@]}" <<'EOF'
import json, sys
status, hz, t0, t1, load0, load1, load2, *cpu = sys.argv[1:]
hz, dt = int(hz), float(t1) - float(t0)
d = json.load(open(status))
print(f"| stage | rate Hz | latency from capture p50 / p99 / max ms | window (samples / received) |")
print("|---|---|---|---|")
for s in d["stages"]:
    lat = s["latency_us"]
    if not lat["samples"]:
        continue
    print(f"| {s['name']} | {s['rate_hz']:.1f} | {lat['p50']/1e3:.2f} / {lat['p99']/1e3:.2f} / "
          f"{lat['max']/1e3:.1f} | {lat['samples']} / {s['received'] or s['published']} |")
    if s["name"] == "landmarks-video" or s["name"].startswith("landmarks-"):
        c = s["counters"]
        print(f"|   ({s['name']}: frames {c.get('frames')}, skipped {c.get('skipped_frames')}, "
              f"detector runs {c.get('detector_runs')}, tracking resets {c.get('tracking_resets')}) | | | |")
    if s["name"].startswith("infer-"):
        c = s["counters"]
        print(f"|   ({s['name']}: inferred {c.get('inferred')}, skipped {c.get('skipped_frames')}, "
              f"no hand {c.get('no_hand')}, model errors {c.get('model_errors')}, "
              f"non-finite {c.get('non_finite')}) | | | |")
print()
print(f"CPU over {dt:.1f} s (share of one core), load average {load0} → {load1}; at the status read {load2}:")
print("| process | CPU % |")
print("|---|---|")
for line in cpu:
    name, now, before = line.rsplit(" ", 2)
    print(f"| {name} | {100 * (int(now) - int(before)) / hz / dt:.1f} |")
EOF
