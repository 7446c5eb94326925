#!/usr/bin/env bash
# The main job: builds the release binaries and runs the closed-loop demo on the simulator.
#
#  1. trocar-sim (lockstep at the robot's 1 kHz, each answer applied one period later as on
#     a real Franka, Panda with instrument at the paper's centre pose) and trocard
#     (config/trocard-1khz.toml: Prismatic Extension, the paper's Table 1 gains, the implicit
#     law, eight curve); DEMO_RATE=8000 runs the same at 8 kHz (config/trocard.toml) for
#     comparison;
#  2. live swaps with trocarctl while the loop runs: Virtual Instrument, then relaxed RCM;
#  3. trocard at 1 kHz (the Panda's rate, holding the joints) with the explicit law refuses
#     the paper's Table 1 gains: unstable there with a zero-order hold and one sample of
#     delay (the implicit law, the default, takes them: config/trocard-1khz.toml);
#  4. the same 1 kHz loop (with a 30 Hz low-pass on the measured velocity) for 10 s against
#     trocar-sim's `franka` plant (rotor inertia, friction, the torque interface, sensor
#     effects, hard stops, the body wall);
#  5. a report made from what the daemon published (telemetry, events, status), and an
#     MCAP recording of the run (inspected and plotted) in demo-out/;
#  6. the run's schedule (the plant times the daemon applied each mechanism at) replayed
#     in-process in continuous time and sampled at the daemon's rate, with per segment the
#     tip and RCM figures over the same plant-time windows in the daemon's run and both
#     replays (demo-out/replay.md, replay.json).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export OPENBLAS_NUM_THREADS=1
cargo build --release --workspace --bins
BIN="${CARGO_TARGET_DIR:-target}/release"
"$BIN/trocarctl" model info --urdf models/panda_instrument.urdf

WORK="$PWD/demo-out"
rm -rf "$WORK"
mkdir -p "$WORK"
PREFIX="demo/$$"
PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
}
trap cleanup EXIT

say() { printf '\n=== %s\n' "$*"; }
ctl() { "$BIN/trocarctl" "$@" --prefix "$PREFIX"; }
# Plant step the daemon last answered (from its status).
plant_seq() {
    ctl status --json 2>/dev/null | sed -n 's/.*"plant_seq": \([0-9]*\).*/\1/p'
}
wait_seq() {
    local target=$1 seq=0
    for _ in $(seq 1 6000); do
        seq="$(plant_seq)"
        if [ -n "$seq" ] && [ "$seq" -ge "$target" ]; then return 0; fi
        sleep 0.05
    done
    echo "demo: the plant never reached step $target" >&2
    return 1
}

RATE="${DEMO_RATE:-1000}"
DURATION=24
if [ "$RATE" = 1000 ]; then CONFIG=config/trocard-1khz.toml; else CONFIG=config/trocard.toml; fi
say "trocard ($CONFIG at $RATE Hz, prefix $PREFIX) and trocar-sim (lockstep, $RATE Hz, each answer applied one period later, $DURATION s of plant time)"
"$BIN/trocard" --config "$CONFIG" --prefix "$PREFIX" >"$WORK/trocard.log" 2>&1 &
DAEMON=$!
PIDS+=("$DAEMON")
"$BIN/trocarctl" watch --prefix "$PREFIX" --idle 3 --timeout 120 --urdf models/panda_instrument.urdf \
    >"$WORK/report.txt" 2>"$WORK/watch.err" &
WATCH=$!
PIDS+=("$WATCH")
# The JSON report also gives each segment's first running tick (the schedule the replay at
# the end replays) and --series every running tick's plant time and joint positions.
"$BIN/trocarctl" watch --prefix "$PREFIX" --idle 3 --timeout 120 --urdf models/panda_instrument.urdf --json \
    --series "$WORK/series.csv" >"$WORK/report.json" 2>/dev/null &
WATCH_JSON=$!
PIDS+=("$WATCH_JSON")
"$BIN/trocarctl" record "$WORK/demo.mcap" --prefix "$PREFIX" --model models/panda_instrument.urdf \
    --mechanism prismatic_extension >"$WORK/record.log" 2>&1 &
RECORD=$!
PIDS+=("$RECORD")
sleep 1
# Paced to the wall clock (`--pace 1`: lockstep, but never faster than real time), so the
# swaps below land at the plant times they name, in every run alike.
"$BIN/trocar-sim" --config deploy/sim.toml --prefix "$PREFIX" --rate "$RATE" --duration "$DURATION" \
    --pace 1 --summary "$WORK/sim.json" >"$WORK/sim.log" 2>&1 &
SIM=$!
PIDS+=("$SIM")

wait_seq $((RATE * 1))
ctl status

wait_seq $((RATE * 8))
say "t = 8 s: hot-swap to the Virtual Instrument (paper Table 2, W1 = 20 I)"
ctl mechanism swap virtual_instrument --gains paper_vi_w20

wait_seq $((RATE * 15))
say "t = 15 s: hot-swap to the relaxed RCM (mechanism and gain files)"
ctl mechanism swap config/mechanisms/relaxed_rcm.toml --gains config/gains/paper_relaxed_rcm.toml

wait_seq $((RATE * 20))
say "t = 20 s: a gain set that is not passive (negative damping) is refused; nothing changes"
sed 's/^tip_x .*/tip_x      = { k = 2500.0  , c = -40.0    }/' config/gains/paper_relaxed_rcm.toml >"$WORK/bad.toml"
ctl gains set "$WORK/bad.toml" || echo "(trocarctl exit status $?)"
ctl gains get

wait "$SIM" || true
say "plant finished"
tail -n 1 "$WORK/sim.log"
kill -INT "$RECORD" 2>/dev/null || true
wait "$RECORD" || echo "(recorder exit status $?)"
wait "$WATCH" || true
wait "$WATCH_JSON" || true
ctl status
kill -TERM "$DAEMON"
wait "$DAEMON" && echo "trocard exited cleanly (status 0)"

say "trocard at 1 kHz (joint hold) is asked for the paper's Table 1 gains"
cat >"$WORK/trocard-1k.toml" <<EOF
prefix = "$PREFIX/1k"
rate_hz = 1000.0
model = "$PWD/models/panda_instrument.urdf"
[controller]
mechanism = "joint_hold"
law = "explicit"
EOF
"$BIN/trocard" --config "$WORK/trocard-1k.toml" >"$WORK/trocard-1k.log" 2>&1 &
D1K=$!
PIDS+=("$D1K")
"$BIN/trocar-sim" --config deploy/sim.toml --prefix "$PREFIX/1k" --rate 1000 --duration 20 \
    >"$WORK/sim-1k.log" 2>&1 &
S1K=$!
PIDS+=("$S1K")
for _ in $(seq 1 600); do
    "$BIN/trocarctl" status --prefix "$PREFIX/1k" 2>/dev/null | grep -q '^trocard.*running' && break
    sleep 0.05
done
"$BIN/trocarctl" mechanism swap prismatic_extension --gains paper_pe_w20 --prefix "$PREFIX/1k" \
    || echo "(trocarctl exit status $?: refused, the 1 kHz loop keeps running)"
"$BIN/trocarctl" status --prefix "$PREFIX/1k"
kill -TERM "$D1K" "$S1K" 2>/dev/null || true
wait "$D1K" 2>/dev/null || true

say "trocard at 1 kHz against a plant like the robot (trocar-sim --plant franka: rotor inertia, friction, torque interface, sensor effects, hard stops, body wall), 10 s"
# The same configuration with a 30 Hz low-pass on the measured velocity, which the franka
# preset's velocity (a 10 µrad encoder differenced at 1 kHz) needs (docs/daemon.md); its
# relative paths made absolute, as the copy lives in demo-out/.
CDIR="$PWD/$(dirname "$CONFIG")"
sed -e "s|^velocity_filter_hz *= *[0-9.]*|velocity_filter_hz = 30.0|" \
    -e "s|^model *= *\"\([^/\"][^\"]*\)\"|model = \"$CDIR/\1\"|" \
    -e "s|^gains_file *= *\"\([^/\"][^\"]*\)\"|gains_file = \"$CDIR/\1\"|" \
    -e "s|^mechanism_file *= *\"\([^/\"][^\"]*\)\"|mechanism_file = \"$CDIR/\1\"|" \
    "$CONFIG" >"$WORK/trocard-franka.toml"
grep -q '^velocity_filter_hz = 30.0' "$WORK/trocard-franka.toml" \
    || { echo "demo: no velocity_filter_hz line in $CONFIG to set" >&2; exit 1; }
"$BIN/trocard" --config "$WORK/trocard-franka.toml" --prefix "$PREFIX/franka" >"$WORK/trocard-franka.log" 2>&1 &
DF=$!
PIDS+=("$DF")
"$BIN/trocarctl" watch --prefix "$PREFIX/franka" --idle 3 --timeout 120 --urdf models/panda_instrument.urdf \
    >"$WORK/report-franka.txt" 2>"$WORK/watch-franka.err" &
WF=$!
PIDS+=("$WF")
sleep 1
"$BIN/trocar-sim" --config deploy/sim.toml --plant franka --prefix "$PREFIX/franka" --rate "$RATE" \
    --duration 10 --summary "$WORK/sim-franka.json" >"$WORK/sim-franka.log" 2>&1 || true
tail -n 1 "$WORK/sim-franka.log"
wait "$WF" || true
kill -TERM "$DF" 2>/dev/null || true
wait "$DF" 2>/dev/null || true
cat "$WORK/report-franka.txt"

say "report (from the daemon's telemetry, events and status)"
cat "$WORK/report.txt"

say "the MCAP recording of the run (open it in Foxglove, or:)"
"$BIN/trocarctl" inspect "$WORK/demo.mcap"
"$BIN/trocarctl" plot "$WORK/demo.mcap" --out "$WORK/plots" --model models/panda_instrument.urdf

# The daemon's swap blend and reference transition, from its configuration.
RAMP_S="$(sed -n 's/^ramp_s *= *\([0-9.]*\).*/\1/p' "$CONFIG")"
TRANSITION_S="$(sed -n 's/^transition_s *= *\([0-9.]*\).*/\1/p' "$CONFIG")"
say "the same schedule in-process (deploy/sim.toml's plant, RK4 every 100 µs): continuous time, and sampled at $RATE Hz (one sample of delay) as a cross-check; figures from ${RAMP_S:-0.2} s after each swap to the next"
"$BIN/trocarctl" experiment --replay "$WORK/report.json" --daemon-series "$WORK/series.csv" \
    --control-rate "$RATE" --plant-config deploy/sim.toml --urdf models/panda_instrument.urdf \
    --ramp-s "${RAMP_S:-0.2}" --transition-s "${TRANSITION_S:-1.0}" --out "$WORK" 2>"$WORK/replay.log"
echo "(report JSON: $WORK/report.json; recording: $WORK/demo.mcap; plots: $WORK/plots; replay: $WORK/replay.md, $WORK/replay.json; logs: $WORK)"
