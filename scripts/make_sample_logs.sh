#!/usr/bin/env bash
# Regenerate sample_logs/ from scratch with the imucal CLI (deterministic seeds).
#
#   scripts/make_sample_logs.sh [OUTDIR]      (default: sample_logs/ of this checkout)
#
# Uses `imucal` from PATH, or the command in $IMUCAL (e.g. IMUCAL=.venv/bin/imucal).
# Every CSV is stored gzip-compressed with `gzip -n -9` (no name or time in the gzip
# header), so one imucal version writes byte-identical files. OUTDIR/README.md is kept;
# it documents these commands, the truth each file holds, and the sizes.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-$root/sample_logs}"
mkdir -p "$out"
out="$(cd "$out" && pwd)"
imucal="${IMUCAL:-imucal}"
case "$imucal" in
  */*) imucal="$(cd "$(dirname "$imucal")" && pwd)/$(basename "$imucal")" ;;
esac

# Recompress the .csv.gz files imucal writes (fast level, temporary name and time in the
# gzip header) reproducibly, and gzip plain .csv files.
pack() {
  local f
  for f in "$@"; do
    case "$f" in
      *.csv.gz)
        gzip -dc -- "$f" | gzip -n -9 > "$f.tmp"
        mv -- "$f.tmp" "$f"
        ;;
      *.csv)
        gzip -n -9 -f -- "$f"
        ;;
    esac
  done
}

rm -rf -- "$out/static" "$out/multipos" "$out/mechanism"

# 1. Static logs (input of `imucal allan`): four units at rest, 3 h at 4 Hz each.
"$imucal" simulate static --hours 3 --rate 4 --units imu0,imu1,imu2,imu3 \
  --preset adxl335 --format csv.gz --seed 101 -o "$out/static"
pack "$out"/static/*.csv.gz

# 2. Multi-position logs (input of `imucal align`): 24 poses per body at 100 Hz.
"$imucal" simulate multipos --body rod1 --units imu0,imu1 --poses 24 --seed 201 \
  -o "$out/multipos/rod1"
"$imucal" simulate multipos --body rod2 --units imu2,imu3 --poses 24 --seed 202 \
  -o "$out/multipos/rod2"
pack "$out"/multipos/rod1/*.csv "$out"/multipos/rod2/*.csv

# 3. The pendulum run (input of `imucal estimate`), 6 min at 100 Hz, with the sensors
#    and mountings of the multi-position units. Run inside mechanism/ so the truth files
#    record the --sensors-from paths relative to it.
mkdir -p "$out/mechanism"
(
  cd "$out/mechanism"
  "$imucal" simulate pendulum --sensors-from ../multipos/rod1/truth.yaml \
    --sensors-from ../multipos/rod2/truth.yaml --seed 301 --gzip -o .
)
pack "$out"/mechanism/run/*.csv.gz "$out"/mechanism/truth.csv.gz

du -sh "$out"
