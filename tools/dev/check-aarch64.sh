#!/usr/bin/env bash
# Cross-compile the C core's protocol code (no Python parts) for aarch64 with -Werror and show
# the acquire/release instructions the seqlock compiles to (ldar, stlr, dmb). Needs Debian's
# gcc-aarch64-linux-gnu (apt-get install gcc-aarch64-linux-gnu). NVIDIA Orin is aarch64.
set -euo pipefail
CORE="$(cd "$(dirname "${BASH_SOURCE[0]}")/../../shmtf/core" && pwd)"
CC="${CC_AARCH64:-aarch64-linux-gnu-gcc}"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
for f in segment lookup batch store cdr; do
    "$CC" -std=c11 -O3 -Wall -Wextra -Werror -Wno-missing-field-initializers \
        -fno-math-errno -fno-trapping-math -ffp-contract=off -I"$CORE" -c "$CORE/$f.c" -o "$out/$f.o"
done
objdump="${CC%gcc}objdump"
printf 'aarch64 build ok; ordering instructions per object:\n'
for f in lookup store; do
    printf '  %s.o: %s\n' "$f" "$("$objdump" -d "$out/$f.o" | grep -oE '\b(ldar|stlr|dmb)\b' | sort | uniq -c | tr -s ' \n' ' ')"
done
