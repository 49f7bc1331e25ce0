#!/usr/bin/env bash
# `make reproduce`: the paper's study on the virtual rig, from the protocol to the table.
#
# 1. setup   the Python environment and the clf_rig extension (`make venv python-ext`)
# 2. build   clf-rig in release
# 3. record  `clf-rig record --config examples/virtual-rig.toml --all`: the 16 test ids
#            (cv1..cv8, cc1..cc8) x 3 repetitions of the protocol on the in-process virtual rig,
#            in real time, one MCAP per test id in $REPRO_OUT/recordings/
# 4. dataset `python -m clf_rig dataset --recordings ...`: the 20 Hz samples of those recordings
#            (the Rust dataset builder; locations from the rig's /sim/truth) -> dataset.npz
# 5. cv      `python -m clf_rig cv`: 16-fold leave-one-test-id cross-validation of the cascade
#            with the paper bundle's settings (models/paper/report/command.txt), writing
#            table.md (ours beside the paper's Table IV), report.json, cv_predictions.npz and
#            the figures (PNG) into $REPRO_OUT
# It prints the elapsed time of each stage, then the table and where the report is.
#
# Environment (defaults in brackets):
#   REPRO_OUT      output folder [reports/reproduce]
#   REPRO_TESTS    test ids to record, space separated [all 16]
#   REPRO_REPS     repetitions per test id [3]
#   REPRO_CV_ARGS  options of `python -m clf_rig cv` [the options of
#                  models/paper/report/command.txt, read now, without its dataset, --out and --jobs]
#   JOBS           cross-validation folds trained at once [2]
#   REPRO_SETUP    0: use the Python environment as it is, skip `make venv python-ext` [1]
#   REPRO_RECORD   0: reuse the recordings already in $REPRO_OUT/recordings [1]
#   CLF_RIG        a clf-rig binary to use instead of building one in release
#   VENV [~/.cache/clf-rig/venv], CARGO [cargo], CARGO_TARGET_DIR [target], MAKE [make]
#
# Ctrl-C (or SIGTERM) stops whatever runs: the recorder first gets SIGINT, which stops the
# motor, returns it home and closes the file; every process started here is ended.
set -euo pipefail

cd "$(dirname "$0")/.."
CARGO=${CARGO:-cargo}
MAKE=${MAKE:-make}
VENV=${VENV:-$HOME/.cache/clf-rig/venv}
PY="$VENV/bin/python"
OUT=${REPRO_OUT:-reports/reproduce}
REPS=${REPRO_REPS:-3}
JOBS=${JOBS:-2}
BASE_CONFIG=examples/virtual-rig.toml
SHIPPED_COMMAND=models/paper/report/command.txt
TARGET_DIR=${CARGO_TARGET_DIR:-target}

die() { echo "reproduce: $*" >&2; exit 1; }
[[ "$REPS" =~ ^[1-9][0-9]*$ ]] || die "REPRO_REPS must be a positive integer, got '$REPS'"
[[ "$JOBS" =~ ^[1-9][0-9]*$ ]] || die "JOBS must be a positive integer, got '$JOBS'"
read -r -a TESTS <<<"${REPRO_TESTS:-}"
for t in "${TESTS[@]}"; do
    [[ "$t" =~ ^c[vc][1-8]$ ]] || die "REPRO_TESTS: '$t' is not one of cv1..cv8, cc1..cc8"
done

T_START=$(date +%s)
STAGES=()
stage_start() { STAGE_NAME=$1; STAGE_T0=$(date +%s); echo; echo "== [$1] $2"; }
stage_end() {
    local dt=$(($(date +%s) - STAGE_T0))
    STAGES+=("$(printf '%-8s %4d min %02d s' "$STAGE_NAME" $((dt / 60)) $((dt % 60)))")
    echo "   $STAGE_NAME: $((dt / 60)) min $((dt % 60)) s"
}

# Every long step runs in a session of its own (setsid), so the terminal's Ctrl-C reaches this
# script only; the trap then stops the step: the recorder with SIGINT (motor home first; SIGTERM
# after 30 s, which turns the torque off), the Python stages with SIGTERM to their whole process
# group (the cross-validation's worker processes included).
CHILD=
CHILD_IS_RECORDER=
cleanup() {
    trap - EXIT INT TERM
    [ -n "$CHILD" ] || return 0
    if kill -0 "$CHILD" 2>/dev/null; then
        if [ -n "$CHILD_IS_RECORDER" ]; then
            echo "reproduce: stopping the recorder (it returns the motor home)" >&2
            kill -INT "$CHILD" 2>/dev/null || true
            for _ in $(seq 150); do kill -0 "$CHILD" 2>/dev/null || break; sleep 0.2; done
            kill -TERM "$CHILD" 2>/dev/null || true
        else
            # (SIGTERM: a background job of a script ignores SIGINT)
            kill -TERM -- "-$CHILD" 2>/dev/null || true
            for _ in $(seq 50); do kill -0 "$CHILD" 2>/dev/null || break; sleep 0.2; done
            kill -KILL -- "-$CHILD" 2>/dev/null || true
        fi
    fi
    wait "$CHILD" 2>/dev/null || true
    # worker processes of a stopped stage that outlived their parent
    kill -KILL -- "-$CHILD" 2>/dev/null || true
    [ -z "${TAIL_PID:-}" ] || kill "$TAIL_PID" 2>/dev/null || true
}
trap cleanup EXIT
trap 'echo; echo "reproduce: interrupted" >&2; exit 130' INT TERM

run() { # run a step in its own session and wait for it; returns its exit status
    setsid "$@" </dev/null &
    CHILD=$!
    local rc=0
    wait "$CHILD" || rc=$?
    CHILD=
    return "$rc"
}

mkdir -p "$OUT"
if [ "${REPRO_RECORD:-1}" != 0 ]; then RUN="repetitions: $REPS"; else RUN="the recordings in $OUT/recordings"; fi
echo "reproduce: output in $OUT (tests: ${TESTS[*]:-all 16}, $RUN, jobs: $JOBS)"

# --- 1. Python environment and extension ----------------------------------------------------
if [ "${REPRO_SETUP:-1}" != 0 ]; then
    stage_start setup "Python environment ($VENV) and the clf_rig extension (make venv python-ext)"
    run "$MAKE" --no-print-directory VENV="$VENV" CARGO="$CARGO" venv python-ext
    stage_end
fi
[ -x "$PY" ] || die "no Python environment at $VENV (run without REPRO_SETUP=0)"
"$PY" -c "import clf_rig._native" || die "the clf_rig extension does not import (run without REPRO_SETUP=0)"

# The cross-validation options: the shipped model's, read now so that reproduce follows it.
if [ -z "${REPRO_CV_ARGS+set}" ]; then
    [ -f "$SHIPPED_COMMAND" ] || die "no $SHIPPED_COMMAND (set REPRO_CV_ARGS)"
    REPRO_CV_ARGS=$("$PY" -c 'import shlex, sys
from clf_rig.cli import cv_options
print(shlex.join(cv_options(open(sys.argv[1], encoding="utf-8").read())))' "$SHIPPED_COMMAND")
fi
read -r -a CV_ARGS <<<"$REPRO_CV_ARGS"
echo "reproduce: cv options: ${REPRO_CV_ARGS:-(defaults)} --jobs $JOBS"

# --- 2. clf-rig ----------------------------------------------------------------------------------
if [ -n "${CLF_RIG:-}" ]; then
    BIN=$CLF_RIG
    [ -x "$BIN" ] || die "CLF_RIG=$BIN is not an executable"
else
    stage_start build "clf-rig in release (about 11 min from scratch on 2 cores, seconds when warm)"
    run "$CARGO" build --release --locked -p clf-rig
    BIN="$TARGET_DIR/release/clf-rig"
    stage_end
fi

read -r -d '' PROGRESS <<'EOF' || true
import json
import sys

n = int(sys.argv[1])
for i, line in enumerate(sys.stdin, 1):
    r = json.loads(line)
    peaks = " ".join(f"{p:.3f}" for p in r["peak_force_n"])
    print(
        f"   [{i}/{n}] {r['test_id']}: {r['outcome']}, {r['repetitions']} repetitions, "
        f"peak forces {peaks} N, {r['strain_frames']} strain frames, {r['dropped']} dropped",
        flush=True,
    )
EOF

# --- 3. record -----------------------------------------------------------------------------------
REC="$OUT/recordings"
CONFIG="$OUT/virtual-rig.toml"
if [ "${REPRO_RECORD:-1}" != 0 ]; then
    if [ ${#TESTS[@]} -eq 0 ]; then SELECT=(--all); N_TESTS=16; else
        SELECT=(); for t in "${TESTS[@]}"; do SELECT+=(--test "$t"); done; N_TESTS=${#TESTS[@]}
    fi
    # examples/virtual-rig.toml with the requested repetitions, kept beside the recordings
    sed -E "s/^repetitions = [0-9]+/repetitions = $REPS/" "$BASE_CONFIG" >"$CONFIG"
    grep -qE "^repetitions = $REPS\b" "$CONFIG" || die "could not set repetitions in $CONFIG"
    stage_start record "clf-rig record --config $BASE_CONFIG ${SELECT[*]}: $N_TESTS test ids x $REPS repetitions in real time (~$((N_TESTS * REPS * 20 / 60 + 1)) min)"
    rm -rf "$REC"
    mkdir -p "$REC"
    : >"$OUT/record.jsonl"
    CHILD_IS_RECORDER=1
    setsid "$BIN" record --config "$CONFIG" "${SELECT[@]}" --out "$REC" --quiet \
        </dev/null >"$OUT/record.jsonl" 2>"$OUT/record.log" &
    CHILD=$!
    # one line per finished test id (record prints one JSON summary per test id)
    tail -n +1 -f --pid="$CHILD" "$OUT/record.jsonl" | "$PY" -u -c "$PROGRESS" "$N_TESTS" &
    TAIL_PID=$!
    rc=0
    wait "$CHILD" || rc=$?
    CHILD=
    CHILD_IS_RECORDER=
    wait "$TAIL_PID" 2>/dev/null || true
    TAIL_PID=
    if [ "$rc" -ne 0 ]; then
        echo "reproduce: clf-rig record exited with status $rc; its log ($OUT/record.log):" >&2
        tail -n 20 "$OUT/record.log" >&2
        exit "$rc"
    fi
    stage_end
fi

# the recordings, in the paper's order
RECORDINGS=()
for t in cv1 cv2 cv3 cv4 cv5 cv6 cv7 cv8 cc1 cc2 cc3 cc4 cc5 cc6 cc7 cc8; do
    if [ ${#TESTS[@]} -eq 0 ] || [[ " ${TESTS[*]} " == *" $t "* ]]; then
        [ -f "$REC/$t.mcap" ] || die "missing recording $REC/$t.mcap"
        RECORDINGS+=("$REC/$t.mcap")
    fi
done

# --- 4. dataset ----------------------------------------------------------------------------------
stage_start dataset "python -m clf_rig dataset --recordings (${#RECORDINGS[@]} files) --out $OUT/dataset.npz"
run "$PY" -m clf_rig dataset --recordings "${RECORDINGS[@]}" --out "$OUT/dataset.npz"
stage_end

# --- 5. cross-validation and report --------------------------------------------------------------
stage_start cv "python -m clf_rig cv $OUT/dataset.npz --out $OUT ${REPRO_CV_ARGS} --jobs $JOBS"
run "$PY" -m clf_rig cv "$OUT/dataset.npz" --out "$OUT" "${CV_ARGS[@]}" --jobs "$JOBS" >"$OUT/cv.out"
stage_end

T_ALL=$(($(date +%s) - T_START))
{
    echo "make reproduce, $(date -u +%Y-%m-%dT%H:%M:%SZ): tests ${TESTS[*]:-all 16}, $RUN"
    echo "cv: python -m clf_rig cv $OUT/dataset.npz --out $OUT ${REPRO_CV_ARGS} --jobs $JOBS"
    printf '%s\n' "${STAGES[@]}"
    printf '%-8s %4d min %02d s\n' total $((T_ALL / 60)) $((T_ALL % 60))
} >"$OUT/timings.txt"

echo
echo "== report"
cat "$OUT/table.md"
echo
cat "$OUT/timings.txt"
echo
echo "report: $OUT/table.md, $OUT/report.json, figures $OUT/*.png; recordings $REC; dataset $OUT/dataset.npz"
