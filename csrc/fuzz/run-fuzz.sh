#!/usr/bin/env bash
# Build one libFuzzer harness of the C core and fuzz it for a bounded time.
#
#   csrc/fuzz/run-fuzz.sh [--target T] [--seconds N] [--out DIR] [SEED_DIR...]
#
# --target   protocol_decode (the CAN frame decoder, default), hub_datagram (the
# hub's member input), mcap_scan (the log tools' MCAP record scanner);
# --seconds  fuzzing time (default 20); --out  build / corpus / crash folder
# (default .cache/fuzz). The corpus grows in OUT/corpus across runs; seeds (e.g. from
# csrc/fuzz/make_seeds.py) are read, never written. A crash or a violated property
# leaves OUT/crash-* and exits non-zero (libFuzzer's status).
# Exit status: 0 no finding; 3 the toolchain cannot be installed here; else a finding
# or a build failure.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
SECONDS_=20
TARGET=protocol_decode
OUT="$ROOT/.cache/fuzz"
while [[ $# -gt 0 ]]; do
    case "$1" in
        --target) TARGET="$2"; shift 2 ;;
        --seconds) SECONDS_="$2"; shift 2 ;;
        --out) OUT="$2"; shift 2 ;;
        -*) echo "run-fuzz: unknown option $1" >&2; exit 2 ;;
        *) break ;;
    esac
done
CC="$("$ROOT/csrc/fuzz/install-toolchain.sh")" || exit $?
case "$TARGET" in
    protocol_decode) SRC=(gs_protocol.c gs_orthosis.c); MAX_LEN=1032 ;;
    hub_datagram) SRC=(gs_hub.c gs_can.c gs_can_unix.c gs_can_socketcan.c); MAX_LEN=400 ;;
    mcap_scan) SRC=(gs_mcap.c); MAX_LEN=65536 ;;
    *) echo "run-fuzz: unknown target $TARGET (protocol_decode, hub_datagram, mcap_scan)" >&2
       exit 2 ;;
esac
mkdir -p "$OUT/corpus"
BIN="$OUT/fuzz_$TARGET"
"$CC" -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
    -std=c11 -D_GNU_SOURCE -Wall -Wextra -Werror -I"$ROOT/csrc" \
    -o "$BIN" "$ROOT/csrc/fuzz/fuzz_$TARGET.c" "${SRC[@]/#/$ROOT/csrc/}" -lm
echo "run-fuzz: fuzzing $(basename "$BIN") for ${SECONDS_} s" >&2
exec "$BIN" -max_total_time="$SECONDS_" -timeout=5 -rss_limit_mb=2048 -max_len="$MAX_LEN" \
    -print_final_stats=1 -artifact_prefix="$OUT/" "$OUT/corpus" "$@"
