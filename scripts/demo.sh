#!/usr/bin/env bash
# `make demo`: the whole system on the virtual rig in a few minutes.
#
# Builds clf-rig in release, then runs `clf-rig record --infer`: one process records test id cv3
# with the protocol on the virtual rig (in-process; one repetition: scripts/demo-rig.toml) and,
# from the same interrogator client, estimates contact, location and force live with
# models/default. Every estimate goes into the recording as /clf/estimate and, as JSON lines,
# to a table printed while it runs (scripts/demo_view.py). At the end: record's summary line,
# its estimator line (estimates, cascade latency, drops per sink), and `clf-rig replay` of the
# recording against the rig's truth (detection precision/recall, force and location MAE).
#
# The recording is also served live (`--live`, Foxglove WebSocket on ws://127.0.0.1:8765 unless
# DEMO_LIVE names another address, `DEMO_LIVE=off` for none): the script prints the address and
# the layout to open while the protocol runs, and the shape's tip error in the summary.
#
# Ctrl-C reaches this script only (record runs in a session of its own, setsid); the script
# then stops record with SIGINT, which stops the motor, returns home and finishes the file.
# Environment: DEMO_TEST (cv3), DEMO_OUT (a temporary folder), DEMO_LIVE (127.0.0.1:8765 or off),
# DEMO_ARGS (more arguments for record, e.g. "--warm-up-us 0"), CARGO, CARGO_TARGET_DIR, PYTHON.
set -euo pipefail

cd "$(dirname "$0")/.."
CARGO=${CARGO:-cargo}
PYTHON=${PYTHON:-python3}
TEST_ID=${DEMO_TEST:-cv3}
MODEL=models/default
CONFIG=scripts/demo-rig.toml
LIVE=${DEMO_LIVE:-127.0.0.1:8765}
LAYOUT=docs/foxglove/clf-rig.json
TARGET_DIR=${CARGO_TARGET_DIR:-target}
BIN="$TARGET_DIR/release/clf-rig"

command -v "$PYTHON" >/dev/null || { echo "demo: needs $PYTHON (the table is Python, stdlib only)" >&2; exit 1; }
[ -f "$MODEL/bundle.json" ] || { echo "demo: no model bundle in $MODEL" >&2; exit 1; }

echo "== building clf-rig (release; about 11 min from scratch on 2 cores, seconds when warm)"
"$CARGO" build --release --locked -p clf-rig --features ros2

OUT=${DEMO_OUT:-$(mktemp -d -t clf-rig-demo.XXXXXX)}
mkdir -p "$OUT"
cleanup() {
    trap - EXIT INT TERM
    if [ -n "${RECORD_PID:-}" ] && kill -0 "$RECORD_PID" 2>/dev/null; then
        kill -INT "$RECORD_PID" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$RECORD_PID" 2>/dev/null || break; sleep 0.2; done
        kill -TERM "$RECORD_PID" 2>/dev/null || true
    fi
    [ -n "${VIEW_PID:-}" ] && wait "$VIEW_PID" 2>/dev/null || true
    rm -f "$OUT/estimates.fifo"
    if [ -n "${INTERRUPTED:-}" ]; then echo "files: $OUT"; fi
}
trap cleanup EXIT
trap 'INTERRUPTED=1; echo; echo "demo: interrupted, stopping the recorder" >&2; exit 130' INT TERM

echo "== clf-rig record --test $TEST_ID --infer $MODEL (virtual rig in-process; files in $OUT)"
mkfifo "$OUT/estimates.fifo"
"$PYTHON" scripts/demo_view.py 1.0 "$OUT/estimates.jsonl" <"$OUT/estimates.fifo" &
VIEW_PID=$!
LIVE_ARGS=()
[ "$LIVE" = off ] || LIVE_ARGS=(--live "$LIVE")
read -r -a EXTRA_ARGS <<<"${DEMO_ARGS:-}"
setsid "$BIN" record --config "$CONFIG" --test "$TEST_ID" --out "$OUT" --quiet --force \
    --infer "$MODEL" --estimates "$OUT/estimates.fifo" "${LIVE_ARGS[@]}" "${EXTRA_ARGS[@]}" \
    >"$OUT/record.out" 2>"$OUT/record.log" &
RECORD_PID=$!
if [ "$LIVE" != off ]; then
    # The address record actually listens on, from its log (it says so before the first test).
    for _ in $(seq 100); do
        # Not there yet is not an error (set -e and pipefail would end the demo on it).
        URL=$(grep -o 'live view: ws://[^ ]*' "$OUT/record.log" 2>/dev/null | head -n1 | cut -d' ' -f3 || true)
        [ -n "$URL" ] && break
        kill -0 "$RECORD_PID" 2>/dev/null || break
        sleep 0.2
    done
    if [ -n "${URL:-}" ]; then
        echo "== live view: $URL -- open it in Foxglove or Lichtblick (Open connection, Foxglove WebSocket, $URL) with the layout $LAYOUT"
    fi
fi
set +e
wait "$RECORD_PID"
RECORD_RC=$?
set -e
RECORD_PID=
wait "$VIEW_PID" 2>/dev/null || true
VIEW_PID=

echo
echo "== summary"
echo "record ($TEST_ID, exit $RECORD_RC): $(cat "$OUT/record.out")"
grep -o 'estimates: .*' "$OUT/record.log" | tail -n1 || true
grep -o 'shape from strain: .*' "$OUT/record.log" | tail -n1 || true
grep -o 'live view ws://.*' "$OUT/record.log" | tail -n1 || true
if [ -f "$OUT/$TEST_ID.mcap" ]; then
    echo "== clf-rig replay $TEST_ID.mcap --labels truth (the cascade over the recording, scored against the rig's truth)"
    "$BIN" replay "$OUT/$TEST_ID.mcap" --model "$MODEL" --labels truth
fi
echo "files: $OUT ($TEST_ID.mcap with /clf/estimate, estimates.jsonl, logs)"
[ "$RECORD_RC" -eq 0 ]
