#!/usr/bin/env bash
# Build the libFuzzer harness of the CAN frame decoder and fuzz it for a bounded time.
#
#   csrc/fuzz/run-fuzz.sh [--seconds N] [--out DIR] [SEED_DIR...]
#
# --seconds  fuzzing time (default 20); --out  build / corpus / crash folder
# (default .cache/fuzz). The corpus grows in OUT/corpus across runs; seeds (e.g. from
# csrc/fuzz/make_seeds.py) are read, never written. A crash or a violated property
# leaves OUT/crash-* and exits non-zero (libFuzzer's status).
# Exit status: 0 no finding; 3 the toolchain cannot be installed here; else a finding
# or a build failure.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
SECONDS_=20
OUT="$ROOT/.cache/fuzz"
while [[ $# -gt 0 ]]; do
    case "$1" in
        --seconds) SECONDS_="$2"; shift 2 ;;
        --out) OUT="$2"; shift 2 ;;
        -*) echo "run-fuzz: unknown option $1" >&2; exit 2 ;;
        *) break ;;
    esac
done
CC="$("$ROOT/csrc/fuzz/install-toolchain.sh")" || exit $?
mkdir -p "$OUT/corpus"
BIN="$OUT/fuzz_protocol_decode"
"$CC" -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
    -std=c11 -D_GNU_SOURCE -Wall -Wextra -Werror -I"$ROOT/csrc" \
    -o "$BIN" "$ROOT/csrc/fuzz/fuzz_protocol_decode.c" "$ROOT/csrc/gs_protocol.c" \
    "$ROOT/csrc/gs_orthosis.c" -lm
echo "run-fuzz: fuzzing $(basename "$BIN") for ${SECONDS_} s" >&2
exec "$BIN" -max_total_time="$SECONDS_" -timeout=5 -rss_limit_mb=2048 -max_len=1032 \
    -print_final_stats=1 -artifact_prefix="$OUT/" "$OUT/corpus" "$@"
