#!/usr/bin/env bash
# Carry a training run across GPU machines: the device tool returns at most 8 files of 16 MiB, and a fresh machine has
# no runs/ (it is returned 30 s after a call), so `pack` writes the run's config, its newest checkpoint with the
# optimizer state (a resume continues the same curves) and its TensorBoard events as one tar split into 15 MiB parts,
# and `unpack` rebuilds the run folder from those parts. On this machine, after a train call:
#   bash bench/gpu/run_parts.sh unpack FILES_AT/SKILL_TAG/run.tar .gpu/resume/NAME
# then carry [".gpu/resume"] with the next train call (not with p1/p2: the stages fill the 64 MiB), whose train.sh
# restores runs/NAME from .gpu/resume/NAME when runs/NAME is missing.
# Usage: bash bench/gpu/run_parts.sh pack RUN_DIR DEST_DIR      (writes DEST_DIR/run.tar.part00, part01, ...)
#        bash bench/gpu/run_parts.sh unpack PARTS_PREFIX RUN_DIR  (PARTS_PREFIX: DEST_DIR/run.tar)
set -eu
case "${1:-}" in
  pack)
    RUN=$2; DEST=$3
    CK=$(ls "$RUN"/model_*.pt 2>/dev/null | sed 's/.*model_\([0-9]*\)\.pt$/\1 &/' | sort -n | tail -1 | cut -d' ' -f2)
    [ -n "$CK" ] || { echo "run_parts: no checkpoint in $RUN" >&2; exit 1; }
    [ -f "$RUN/config.json" ] || { echo "run_parts: no config.json in $RUN" >&2; exit 1; }
    mkdir -p "$DEST"
    rm -f "$DEST"/run.tar.part*
    (cd "$RUN" && tar cf - config.json "$(basename "$CK")" $(ls events.* 2>/dev/null)) | split -b 15M -d - "$DEST/run.tar.part"
    echo "run_parts: $(basename "$CK") of $RUN in $(ls "$DEST"/run.tar.part* | wc -l) part(s) under $DEST"
    ;;
  unpack)
    PREFIX=$2; RUN=$3
    ls "$PREFIX".part* > /dev/null 2>&1 || { echo "run_parts: no parts $PREFIX.part*" >&2; exit 1; }
    mkdir -p "$RUN"
    cat "$PREFIX".part* | tar xf - -C "$RUN"
    [ -f "$RUN/config.json" ] || { echo "run_parts: the parts of $PREFIX hold no config.json" >&2; exit 1; }
    echo "run_parts: $RUN has $(ls "$RUN" | tr '\n' ' ')"
    ;;
  *)
    echo "usage: bash bench/gpu/run_parts.sh pack RUN_DIR DEST_DIR | unpack PARTS_PREFIX RUN_DIR" >&2; exit 2
    ;;
esac
