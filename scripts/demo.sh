#!/usr/bin/env bash
# `make demo`: the whole system on the virtual rig in a few minutes.
#
# Builds clf-rig in release, starts the virtual rig (`clf-rig sim`), records test id cv3 with
# the protocol (`clf-rig record`, one repetition: scripts/demo-rig.toml) and, at the same time,
# runs `clf-rig infer` live with models/default on the same strain stream, printing its
# contact / location / force next to the rig's truth, then infer's summary (detection
# precision/recall, force and location MAE, latency percentiles).
#
# The rig's interrogator serves one client at a time, so record and infer share its stream
# through scripts/omsp_fanout.py. The servo's pty can be opened by one process only (record,
# which drives it), so infer takes the tendon position from the rig's truth stream
# (`--sim-control`, flagged `last_known`). Every process started here is stopped on exit,
# Ctrl-C included: they run in sessions of their own (setsid), so the terminal's SIGINT
# reaches this script only, which stops record first (it stops the motor and returns home),
# then infer (its summary), the relay and the rig.
# Environment: DEMO_TEST (cv3), DEMO_OUT (a temporary folder), CARGO, CARGO_TARGET_DIR, PYTHON.
set -euo pipefail

cd "$(dirname "$0")/.."
CARGO=${CARGO:-cargo}
PYTHON=${PYTHON:-python3}
TEST_ID=${DEMO_TEST:-cv3}
MODEL=models/default
CONFIG=scripts/demo-rig.toml
TARGET_DIR=${CARGO_TARGET_DIR:-target}
BIN="$TARGET_DIR/release/clf-rig"

command -v "$PYTHON" >/dev/null || { echo "demo: needs $PYTHON (the relay and the table are Python, stdlib only)" >&2; exit 1; }
[ -f "$MODEL/bundle.json" ] || { echo "demo: no model bundle in $MODEL" >&2; exit 1; }

echo "== building clf-rig (release; about 11 min from scratch on 2 cores, seconds when warm)"
"$CARGO" build --release --locked -p clf-rig

OUT=${DEMO_OUT:-$(mktemp -d -t clf-rig-demo.XXXXXX)}
mkdir -p "$OUT"
PIDS=()
cleanup() {
    trap - EXIT INT TERM
    # record first, with SIGINT: it stops the motor, returns home and finishes its file.
    if [ -n "${RECORD_PID:-}" ] && kill -0 "$RECORD_PID" 2>/dev/null; then
        kill -INT "$RECORD_PID" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$RECORD_PID" 2>/dev/null || break; sleep 0.2; done
        kill -TERM "$RECORD_PID" 2>/dev/null || true
    fi
    for ((i = ${#PIDS[@]} - 1; i >= 0; i--)); do
        kill -TERM "${PIDS[i]}" 2>/dev/null || true
    done
    for p in "${PIDS[@]}" ${RECORD_PID:-}; do wait "$p" 2>/dev/null || true; done
    rm -f "$OUT/estimates.fifo"
    if [ -n "${INTERRUPTED:-}" ] && [ -f "$OUT/infer.log" ]; then
        sed -n '/^clf-rig infer: ended/,$p' "$OUT/infer.log"
        echo "files: $OUT"
    fi
}
trap cleanup EXIT
trap 'INTERRUPTED=1; echo; echo "demo: interrupted, stopping everything" >&2; exit 130' INT TERM

wait_line() { # FILE PID WHAT: wait until FILE has a line (or the process died)
    for _ in $(seq 300); do
        [ -s "$1" ] && return 0
        kill -0 "$2" 2>/dev/null || { echo "demo: $3 exited; its log:" >&2; cat "$3.log" "$OUT/$3.log" 2>/dev/null >&2; exit 1; }
        sleep 0.1
    done
    echo "demo: $3 did not start within 30 s" >&2
    exit 1
}

echo "== starting the virtual rig (logs in $OUT)"
setsid "$BIN" sim --config "$CONFIG" --test "$TEST_ID" </dev/null >"$OUT/sim.json" 2>"$OUT/sim.log" &
PIDS+=($!)
wait_line "$OUT/sim.json" "${PIDS[-1]}" sim
EP=$(head -n1 "$OUT/sim.json")
field() { "$PYTHON" -c 'import json,sys; print(json.loads(sys.argv[1])[sys.argv[2]])' "$EP" "$1"; }
ODISI=$(field odisi); MOTOR=$(field motor); GAUGE=$(field gauge); CONTROL=$(field control)
echo "   odisi $ODISI, motor $MOTOR, gauge $GAUGE, control $CONTROL"

setsid "$PYTHON" scripts/omsp_fanout.py --upstream "$ODISI" --clients 2 >"$OUT/fanout.port" 2>"$OUT/fanout.log" &
PIDS+=($!)
wait_line "$OUT/fanout.port" "${PIDS[-1]}" fanout
SHARED="127.0.0.1:$(head -n1 "$OUT/fanout.port")"

echo "== clf-rig infer --model $MODEL, live, next to the rig's truth (estimates: $OUT/estimates.jsonl)"
mkfifo "$OUT/estimates.fifo"
"$PYTHON" scripts/demo_view.py 1.0 "$OUT/estimates.jsonl" <"$OUT/estimates.fifo" &
PIDS+=($!)
VIEW_PID=$!
setsid "$BIN" infer --model "$MODEL" --odisi "$SHARED" --sim-control "$CONTROL" --connect-timeout 60 \
    --mcap "$OUT/infer.mcap" >"$OUT/estimates.fifo" 2>"$OUT/infer.log" &
PIDS+=($!)
INFER_PID=$!

echo "== clf-rig record --test $TEST_ID (the protocol drives the motor; recording in $OUT)"
setsid "$BIN" record --config "$CONFIG" --test "$TEST_ID" --out "$OUT" --quiet \
    --odisi "$SHARED" --motor "$MOTOR" --gauge "$GAUGE" --sim-control "$CONTROL" \
    >"$OUT/record.out" 2>"$OUT/record.log" &
RECORD_PID=$!
set +e
wait "$RECORD_PID"
RECORD_RC=$?
set -e
RECORD_PID=
sleep 1
# infer ends on SIGINT (exit 130) with its summary; the table then reads to the end.
kill -INT "$INFER_PID" 2>/dev/null || true
wait "$INFER_PID" 2>/dev/null || true
wait "$VIEW_PID" 2>/dev/null || true

echo
echo "== summary"
echo "record ($TEST_ID, exit $RECORD_RC): $(cat "$OUT/record.out")"
sed -n '/^clf-rig infer: ended/,$p' "$OUT/infer.log"
echo "files: $OUT (recording, infer.mcap, estimates.jsonl, logs)"
[ "$RECORD_RC" -eq 0 ]
