#!/usr/bin/env bash
# Soak run: trocard and trocar-sim in realtime at 1 kHz for a fixed time, with random gain
# and mechanism swaps through trocarctl (some of them refused on purpose), scripted
# disturbances on the instrument tip, an optional CPU stress load, and the recorder
# running. Stops by itself and prints misses, latency distribution, swaps applied and
# refused, and recorder gaps. Not part of the default tests.
#
#   scripts/soak.sh [--duration S] [--swap-every S] [--stress] [--bin-dir DIR] [--keep]
#
#   --duration S     realtime run length, s (default 120)
#   --swap-every S   mean time between swap requests, s (default 4; uniform in [S/2, 3S/2])
#   --stress         one CPU-bound process for the whole run (stress-ng if installed,
#                    else a busy shell loop)
#   --bin-dir DIR    directory holding trocard, trocar-sim and trocarctl (default:
#                    $TROCAR_BIN_DIR, else ${CARGO_TARGET_DIR:-target}/release, built
#                    with `cargo build --release` of the three packages if missing)
#   --keep           keep the scratch directory (logs, recording)
set -euo pipefail
cd "$(dirname "$0")/.."

DURATION=120
SWAP_EVERY=4
STRESS=0
KEEP=0
RATE=1000
BIN="${TROCAR_BIN_DIR:-${CARGO_TARGET_DIR:-target}/release}"
while [ $# -gt 0 ]; do
    case "$1" in
        --duration) DURATION="$2"; shift 2 ;;
        --swap-every) SWAP_EVERY="$2"; shift 2 ;;
        --stress) STRESS=1; shift ;;
        --bin-dir) BIN="$2"; shift 2 ;;
        --keep) KEEP=1; shift ;;
        -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
        *) echo "soak: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
if [ ! -x "$BIN/trocard" ] || [ ! -x "$BIN/trocar-sim" ] || [ ! -x "$BIN/trocarctl" ]; then
    echo "soak: building the release binaries into ${CARGO_TARGET_DIR:-target}/release" >&2
    OPENBLAS_NUM_THREADS=1 cargo build --release -j 2 --bins \
        -p trocar-daemon -p trocar-sim-plant -p trocar-tools
    BIN="${CARGO_TARGET_DIR:-target}/release"
fi
export OPENBLAS_NUM_THREADS=1

WORK="$(mktemp -d /tmp/trocar-soak.XXXXXX)"
PREFIX="soak/$$"
PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
    if [ "$KEEP" = 0 ]; then rm -rf "$WORK"; else echo "soak: files kept in $WORK"; fi
}
trap cleanup EXIT
ctl() { "$BIN/trocarctl" "$@" --prefix "$PREFIX"; }
json_field() { sed -n "s/.*\"$1\": *\([0-9.eE+-]*\).*/\1/p" | head -n 1; }

# Daemon at 1 kHz, joint hold (its default gains are stable at 1 kHz).
cat >"$WORK/trocard.toml" <<EOF
prefix = "$PREFIX"
rate_hz = $RATE.0
model = "$PWD/models/panda_instrument.urdf"
[controller]
mechanism = "joint_hold"
[timing]
wait = "event"
EOF

# Gain variants for the joint hold (all passive, within the caps, stable at 1 kHz).
gains_file() { # name, k scale, c scale
    awk -v ks="$2" -v cs="$3" '
        /^j[0-9] = / {
            match($0, /k = [0-9.]+/); k = substr($0, RSTART + 4, RLENGTH - 4) * ks
            match($0, /c = [0-9.]+/); c = substr($0, RSTART + 4, RLENGTH - 4) * cs
            printf "%s = { k = %.3f, c = %.3f }\n", $1, k, c; next }
        /^description/ { print "description = \"soak variant\""; next }
        { print }' config/gains/joint_hold_default.toml >"$WORK/$1.toml"
}
gains_file joint_hold_soft 0.5 0.8
gains_file joint_hold_stiff 1.5 1.2
gains_file joint_hold_damped 1.0 1.5

# Disturbances: a 0.3 s half-sine push of 15 N on the instrument tip every 7 s, the
# direction cycling through x, y, z.
{
    t=3
    i=0
    while [ "$t" -lt "$DURATION" ]; do
        case $((i % 3)) in
            0) f="[15.0, 0.0, 0.0]" ;;
            1) f="[0.0, 15.0, 0.0]" ;;
            *) f="[0.0, 0.0, -15.0]" ;;
        esac
        printf '[[disturbance]]\nframe = "instrument_tip"\nstart = %d.0\nduration = 0.3\nforce = %s\nprofile = "half_sine"\n\n' "$t" "$f"
        t=$((t + 7))
        i=$((i + 1))
    done
} >"$WORK/disturbances.toml"
N_DIST=$(grep -c '^\[\[disturbance\]\]' "$WORK/disturbances.toml" || true)

echo "soak: ${DURATION} s realtime at ${RATE} Hz, prefix $PREFIX, binaries $BIN, files $WORK"
"$BIN/trocard" --config "$WORK/trocard.toml" >"$WORK/trocard.log" 2>&1 &
DAEMON=$!
PIDS+=("$DAEMON")
for _ in $(seq 1 400); do
    ctl status >/dev/null 2>&1 && break
    sleep 0.05
done

if [ "$STRESS" = 1 ]; then
    if command -v stress-ng >/dev/null 2>&1; then
        stress-ng --cpu 1 --timeout "$((DURATION + 10))s" >/dev/null 2>&1 &
        echo "soak: stress load: stress-ng --cpu 1"
    else
        (end=$((SECONDS + DURATION + 10)); while [ "$SECONDS" -lt "$end" ]; do :; done) &
        echo "soak: stress load: busy shell loop (stress-ng not installed)"
    fi
    PIDS+=("$!")
fi

"$BIN/trocarctl" record "$WORK/soak.mcap" --prefix "$PREFIX" --duration "$((DURATION + 2))" \
    --model models/panda_instrument.urdf --mechanism joint_hold >"$WORK/record.log" 2>&1 &
RECORD=$!
PIDS+=("$RECORD")
sleep 1
"$BIN/trocar-sim" --config deploy/sim.toml --prefix "$PREFIX" --mode realtime --rate "$RATE" \
    --duration "$DURATION" --disturbances "$WORK/disturbances.toml" \
    --summary "$WORK/sim.json" >"$WORK/sim.log" 2>&1 &
SIM=$!
PIDS+=("$SIM")
for _ in $(seq 1 600); do
    ctl status 2>/dev/null | grep -q '^trocard.*running' && break
    sleep 0.05
done

# Random swaps until the plant ends.
ACCEPTED=0
REFUSED=0
REFUSED_EXPECTED=0
FAILED=0
declare -A BY_ACTION
half=$(awk -v s="$SWAP_EVERY" 'BEGIN { printf "%d", s * 500 }')
while kill -0 "$SIM" 2>/dev/null; do
    sleep "$(awk -v h="$half" -v r="$RANDOM" 'BEGIN { printf "%.3f", (h + (r % (2 * h + 1))) / 1000 }')"
    kill -0 "$SIM" 2>/dev/null || break
    expect=0
    case $((RANDOM % 6)) in
        0) action="joint_hold default"; args=(mechanism swap joint_hold) ;;
        1) action="joint_hold soft"; args=(mechanism swap joint_hold --gains "$WORK/joint_hold_soft.toml") ;;
        2) action="joint_hold stiff"; args=(mechanism swap joint_hold --gains "$WORK/joint_hold_stiff.toml") ;;
        3) action="joint_hold damped"; args=(mechanism swap joint_hold --gains "$WORK/joint_hold_damped.toml") ;;
        4) action="cartesian_impedance"; args=(mechanism swap cartesian_impedance) ;;
        *) action="paper_pe_w20 (unstable at 1 kHz)"; expect=1; args=(mechanism swap prismatic_extension --gains paper_pe_w20) ;;
    esac
    set +e
    ctl "${args[@]}" --timeout 10 >>"$WORK/swaps.log" 2>&1
    rc=$?
    set -e
    case $rc in
        0) ACCEPTED=$((ACCEPTED + 1)); r=accepted ;;
        1) REFUSED=$((REFUSED + 1)); REFUSED_EXPECTED=$((REFUSED_EXPECTED + expect)); r=refused ;;
        *) FAILED=$((FAILED + 1)); r="failed($rc)" ;;
    esac
    BY_ACTION["$action $r"]=$((${BY_ACTION["$action $r"]:-0} + 1))
    ctl status --json >"$WORK/status.json" 2>/dev/null || true
done
wait "$SIM" && SIM_RC=0 || SIM_RC=$?
wait "$RECORD" && REC_RC=0 || REC_RC=$?
ctl status --json >"$WORK/status.json" 2>/dev/null || true
LOAD="$(uptime)"
kill -TERM "$DAEMON"
wait "$DAEMON" && D_RC=0 || D_RC=$?

echo
echo "=== plant (trocar-sim realtime, exit $SIM_RC)"
tail -n 1 "$WORK/sim.log"
echo
echo "=== daemon (trocarctl status --json at the end; exit after SIGTERM $D_RC)"
for k in tick misses faults compute_ns_last compute_ns_max; do
    printf '  %-16s %s\n' "$k" "$(json_field "$k" <"$WORK/status.json")"
done
echo
echo "=== swaps requested through trocarctl"
echo "  accepted $ACCEPTED, refused $REFUSED (of them $REFUSED_EXPECTED expected: unstable at 1 kHz), failed $FAILED"
for k in "${!BY_ACTION[@]}"; do printf '    %-45s %s\n' "$k" "${BY_ACTION[$k]}"; done | sort
echo "  disturbances scripted: $N_DIST"
echo
echo "=== recording (trocarctl inspect; recorder exit $REC_RC)"
"$BIN/trocarctl" inspect "$WORK/soak.mcap" || true
echo
echo "=== load"
echo "  $LOAD"
echo "  stress: $([ "$STRESS" = 1 ] && echo on || echo off), cores: $(nproc)"
