#!/usr/bin/env bash
# Short fuzz run for CI: the .rtb decoder for RTB_SECONDS (default 20), then every input
# reader for READER_SECONDS each (default 5). New inputs go to a scratch folder, never into
# fuzz/corpus/; a crash leaves its input in $ARTIFACT_DIR and makes this script fail.
#
#   fuzz/run_short.sh                      # about 50 s
#   READER_FORMATS="npz" fuzz/run_short.sh # one reader only
#   RTB_SECONDS=600 READER_SECONDS=0 fuzz/run_short.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-.venv/bin/python}"
RTB_SECONDS="${RTB_SECONDS:-20}"
READER_SECONDS="${READER_SECONDS:-5}"
READER_FORMATS="${READER_FORMATS:-pc2 mdd obj glb npz}"
SCRATCH="$(mktemp -d "${TMPDIR:-/tmp}/rtfuzz.XXXXXX")"
ARTIFACT_DIR="${ARTIFACT_DIR:-$SCRATCH/artifacts}"
mkdir -p "$ARTIFACT_DIR" "$SCRATCH/rtb"
FLAGS=(-rss_limit_mb=512 -timeout=2 -print_final_stats=1 "-artifact_prefix=$ARTIFACT_DIR/")

"$PYTHON" fuzz/fuzz_rtb.py "$SCRATCH/rtb" fuzz/corpus/rtb "-max_total_time=$RTB_SECONDS" "${FLAGS[@]}"
if [ "$READER_SECONDS" -gt 0 ]; then
  for format in $READER_FORMATS; do
    mkdir -p "$SCRATCH/$format"
    "$PYTHON" fuzz/fuzz_readers.py "$format" "$SCRATCH/$format" "fuzz/corpus/readers/$format" \
      "-max_total_time=$READER_SECONDS" "${FLAGS[@]}"
  done
fi
echo "fuzz/run_short.sh: no crash (scratch corpus in $SCRATCH)"
