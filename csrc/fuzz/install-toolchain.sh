#!/usr/bin/env bash
# Install the libFuzzer toolchain from Debian: clang and libclang-rt-dev (its
# libclang_rt.fuzzer archive). Idempotent. Prints the clang to use on stdout.
# Exit status: 0 ready; 3 it cannot be installed here (message says why).
set -euo pipefail

cannot() { echo "install-toolchain: cannot install the libFuzzer toolchain: $*" >&2; exit 3; }

have_fuzzer() {
    local cc="$1"
    command -v "$cc" >/dev/null || return 1
    local lib
    lib="$("$cc" -print-file-name=libclang_rt.fuzzer-x86_64.a 2>/dev/null || true)"
    [[ -f "$lib" ]] && return 0
    lib="$("$cc" --print-runtime-dir 2>/dev/null || true)/libclang_rt.fuzzer.a"
    [[ -f "$lib" ]]
}

find_cc() {
    for cc in clang clang-19 clang-16 clang-15 clang-14; do
        if have_fuzzer "$cc"; then echo "$cc"; return 0; fi
    done
    return 1
}

if cc="$(find_cc)"; then echo "$cc"; exit 0; fi
[[ $(id -u) -eq 0 ]] || cannot "clang with libFuzzer missing and not root"
command -v apt-get >/dev/null || cannot "clang with libFuzzer missing and no apt-get"
echo "install-toolchain: apt-get install clang libclang-rt-dev" >&2
if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -q -o DPkg::Lock::Timeout=600 \
        clang libclang-rt-dev >&2; then
    apt-get update -q >&2 || cannot "apt-get update failed"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q -o DPkg::Lock::Timeout=600 \
        clang libclang-rt-dev >&2 || cannot "apt-get install clang libclang-rt-dev failed"
fi
cc="$(find_cc)" || cannot "clang installed but no libclang_rt.fuzzer found"
echo "$cc"
