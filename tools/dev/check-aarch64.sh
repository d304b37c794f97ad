#!/usr/bin/env bash
# The C core on aarch64 (NVIDIA Orin), from an x86 machine. Needs Debian's gcc-aarch64-linux-gnu
# and g++-aarch64-linux-gnu (tools/run-tests installs them when it runs as root).
#
#   check-aarch64.sh             cross-compile the core's protocol code with -Werror and show the
#                                acquire/release instructions the seqlock compiles to (ldar, stlr,
#                                dmb): what qemu cannot show (docs/platforms.md)
#   check-aarch64.sh build OUT   cross-build libshmtf with CMakeLists.txt, the probe programs of
#                                the C API tests (probe.c, probe.cpp, cloud.cpp) against it, and
#                                the threaded seqlock stress, into OUT/bin (run them with
#                                qemu-aarch64 -L /usr/aarch64-linux-gnu); extra C++ flags for the
#                                C++ programs in $PROBE_CXXFLAGS (cloud.cpp needs sensor_msgs')
#
# tests/core/test_core_aarch64.py runs both, and the programs under qemu-user.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
CORE="$REPO/shmtf/core"
CC="${CC_AARCH64:-aarch64-linux-gnu-gcc}"
CXX="${CXX_AARCH64:-aarch64-linux-gnu-g++}"
SYSROOT="${AARCH64_SYSROOT:-/usr/aarch64-linux-gnu}"
# The core's flags: CMakeLists.txt's SHMTF_CORE_FLAGS (test_core_aarch64.py holds them equal).
CORE_FLAGS=(-O3 -Wall -Wextra -Wno-missing-field-initializers -fno-math-errno -fno-trapping-math -ffp-contract=off)

disassemble() {
    scratch="$(mktemp -d)"
    trap 'rm -rf "$scratch"' EXIT
    local out="$scratch"
    for f in segment lookup batch store cdr; do
        "$CC" -std=c11 "${CORE_FLAGS[@]}" -Werror -I"$CORE" -c "$CORE/$f.c" -o "$out/$f.o"
    done
    local objdump="${CC%gcc}objdump"
    printf 'aarch64 build ok; ordering instructions per object:\n'
    for f in lookup store; do
        printf '  %s.o: %s\n' "$f" "$("$objdump" -d "$out/$f.o" | grep -oE '\b(ldar|stlr|dmb)\b' | sort | uniq -c | tr -s ' \n' ' ')"
    done
}

build() {
    local out="$1"
    mkdir -p "$out/bin"
    out="$(cd "$out" && pwd)"
    cmake -S "$REPO" -B "$out/build" -DSHMTF_BUILD_PYTHON=OFF -DCMAKE_INSTALL_PREFIX="$out/install" \
        -DCMAKE_SYSTEM_NAME=Linux -DCMAKE_SYSTEM_PROCESSOR=aarch64 \
        -DCMAKE_C_COMPILER="$CC" -DCMAKE_CXX_COMPILER="$CXX" -DCMAKE_FIND_ROOT_PATH="$SYSROOT" \
        -DCMAKE_FIND_ROOT_PATH_MODE_PROGRAM=NEVER -DCMAKE_FIND_ROOT_PATH_MODE_LIBRARY=ONLY \
        -DCMAKE_FIND_ROOT_PATH_MODE_INCLUDE=ONLY -DCMAKE_FIND_ROOT_PATH_MODE_PACKAGE=ONLY >"$out/cmake.log"
    cmake --build "$out/build" -j2 >>"$out/cmake.log"
    cmake --install "$out/build" >>"$out/cmake.log"
    local inc="$out/install/include/shmtf" lib="$out/install/lib" c="$REPO/tests/capi/c"
    local link=(-L"$lib" -lshmtf -Wl,-rpath,"$lib")
    # shellcheck disable=SC2086  # PROBE_CXXFLAGS is a list of flags
    "$CC" -std=c11 -O2 -Wall -Werror "$c/probe.c" -I"$inc" "${link[@]}" -o "$out/bin/probe_c" &
    local c_probe=$!
    "$CXX" -std=c++17 -O2 -Wall -Wextra -Werror "$c/probe.cpp" -I"$inc" ${PROBE_CXXFLAGS:-} \
        "${link[@]}" -o "$out/bin/probe_cpp" &
    local cpp_probe=$!
    # shellcheck disable=SC2086
    "$CXX" -std=c++17 -O2 -Wall -Wextra -Werror "$c/cloud.cpp" -I"$inc" ${PROBE_CXXFLAGS:-} \
        "${link[@]}" -o "$out/bin/cloud" &
    local cloud=$!
    # libshmtf's sources as CMakeLists.txt lists them (the reading core and api.c), and the store
    local stress_sources=("$CORE/api.c" "$CORE/store.c")
    local f
    for f in $(sed -n '/^set(SHMTF_READER_SOURCES/,/)/p' "$REPO/CMakeLists.txt" | grep -o '[a-z_]*\.c'); do
        stress_sources+=("$CORE/$f")
    done
    "$CC" -std=c11 "${CORE_FLAGS[@]}" -Werror -pthread -I"$CORE" -I"$REPO/shmtf/include" \
        "$REPO/tests/core/c/seqlock_threads.c" "${stress_sources[@]}" \
        -lm -o "$out/bin/seqlock_threads"
    wait "$c_probe"
    wait "$cpp_probe"
    wait "$cloud"
    file "$out"/bin/* | sed 's/, BuildID.*//'
}

case "${1:-}" in
    "") disassemble ;;
    build) build "${2:?usage: check-aarch64.sh build OUT}" ;;
    *) echo "usage: check-aarch64.sh [build OUT]" >&2; exit 2 ;;
esac
