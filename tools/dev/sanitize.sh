#!/usr/bin/env bash
# Build shmtf's C core with AddressSanitizer and UndefinedBehaviorSanitizer, apart from the
# normal build, and run the misuse tests, the segment and writer fuzzers and the torn-read
# stress on it. tests/test_sanitize.py runs this with short durations in the normal test command.
#
#   bash tools/dev/sanitize.sh                 # 30 s per fuzzer, 7.5 s of stress, and more tests
#   bash tools/dev/sanitize.sh --seconds 240   # longer fuzzing (the stress gets a quarter of it)
#   bash tools/dev/sanitize.sh --quick         # the memory-touching misuse cases, fuzzers, stress
#   bash tools/dev/sanitize.sh --build-only    # just build; prints the directory to put on PYTHONPATH
#   bash tools/dev/sanitize.sh -- -k reinit    # extra arguments after -- go to pytest
#
# The build goes to build/sanitize/ (SHMTF_SANITIZE_DIR overrides): the extension is compiled
# there with gcc (CC overrides) and the same flags as setup.py plus -fsanitize=address,undefined,
# next to a copy of the Python package, so the editable install in .venv is left alone. Python
# itself is not instrumented, so libasan is preloaded (LD_PRELOAD) and the tree put first on
# PYTHONPATH; child processes the tests start inherit both. Any sanitizer report ends that
# process with an error (halt_on_error), which fails its test. Leak checking is off: CPython
# keeps its allocations at exit by design.
#
# Exit status: 0 all passed, 77 the compiler cannot build with sanitizers, else a failure.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PY="${PYTHON:-$REPO/.venv/bin/python}"
OUT="${SHMTF_SANITIZE_DIR:-$REPO/build/sanitize}"
CC="${CC:-gcc}"
SECONDS_FUZZ=30
BUILD_ONLY=0
QUICK=0
PYTEST_ARGS=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --seconds) SECONDS_FUZZ="$2"; shift 2 ;;
        --build-only) BUILD_ONLY=1; shift ;;
        --quick) QUICK=1; shift ;;
        --) shift; PYTEST_ARGS=("$@"); break ;;
        *) echo "usage: $0 [--seconds N] [--quick] [--build-only] [-- pytest args]" >&2; exit 2 ;;
    esac
done
say() { echo "[sanitize] $*" >&2; }

SAN=(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g)
mkdir -p "$OUT"
if ! echo 'int main(void) { return 0; }' \
        | "$CC" "${SAN[@]}" -x c - -o "$OUT/probe" >/dev/null 2>&1; then
    say "$CC cannot build with -fsanitize=address,undefined; nothing checked"
    exit 77
fi
LIBASAN="$("$CC" -print-file-name=libasan.so)"
[[ -f "$LIBASAN" ]] || { say "no libasan.so next to $CC"; exit 77; }

# ---- the package tree: Python sources as setuptools maps them (pyproject.toml), the core built
TREE="$OUT/tree"
rm -rf "$TREE"
mkdir -p "$TREE/shmtf"
cp "$REPO"/shmtf/*.py "$REPO"/shmtf/*.pyi "$REPO/shmtf/py.typed" "$TREE/shmtf/"
for pair in shmtf/ingest:ingest writer:writer reader:reader tools:tools; do
    src="${pair%%:*}" dst="${pair##*:}"
    mkdir -p "$TREE/shmtf/$dst"
    (cd "$REPO/$src" && find . -name '*.py' -exec cp --parents {} "$TREE/shmtf/$dst" \;)
done
read -r INC NPINC SUFFIX < <("$PY" -c 'import sysconfig, numpy
print(sysconfig.get_paths()["include"], numpy.get_include(), sysconfig.get_config_var("EXT_SUFFIX"))')
OBJS=() PIDS=()
# The _core extension's sources, as setup.py lists them (one list; CMakeLists.txt is held equal).
CORE_SOURCES=$(sed -n '/"shmtf._core"/,/include_dirs/p' "$REPO/setup.py" | grep -o 'shmtf/core/[a-z_]*\.c')
VERSION_STRING=$(tr -d '[:space:]' < "$REPO/VERSION")
for path in $CORE_SOURCES; do  # -O1: quicker to build, still optimised
    src=$(basename "$path" .c)
    "$CC" -std=c11 -O1 -fPIC -Wall -Wextra -Wno-missing-field-initializers \
        -fno-math-errno -fno-trapping-math -ffp-contract=off "${SAN[@]}" \
        -DNPY_NO_DEPRECATED_API=NPY_1_7_API_VERSION -DSHMTF_VERSION_STRING="\"$VERSION_STRING\"" \
        -I"$REPO/shmtf/core" -I"$REPO/shmtf/include" -I"$INC" -I"$NPINC" \
        -c "$REPO/shmtf/core/$src.c" -o "$OUT/$src.o" &
    PIDS+=($!)
    OBJS+=("$OUT/$src.o")
done
for pid in "${PIDS[@]}"; do wait "$pid"; done
"$CC" -shared "${SAN[@]}" "${OBJS[@]}" -lm -o "$TREE/shmtf/_core$SUFFIX"
say "built $TREE/shmtf/_core$SUFFIX"

export LD_PRELOAD="$LIBASAN${LD_PRELOAD:+:$LD_PRELOAD}"
export ASAN_OPTIONS="detect_leaks=0:halt_on_error=1:abort_on_error=0:detect_stack_use_after_return=0${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"
export PYTHONPATH="$TREE${PYTHONPATH:+:$PYTHONPATH}"
# Run from $OUT: a `python -c` or `-m` puts the working directory first on sys.path, and from the
# repository that would import its shmtf/ (the normal build) ahead of the tree.
cd "$OUT"
where="$("$PY" -c 'import shmtf._core as c; print(c.__file__)')"
[[ "$where" == "$TREE"/* ]] || { say "imported $where, not the sanitized build"; exit 1; }
if [[ $BUILD_ONLY == 1 ]]; then
    echo "$TREE"
    exit 0
fi

export SHMTF_FUZZ_SECONDS="$SECONDS_FUZZ"
export SHMTF_FUZZ_MIN_CASES=2  # the sanitized build runs far fewer cases in the same time
export SHMTF_STRESS_SECONDS="$("$PY" -c "print(max(2.0, $SECONDS_FUZZ / 4))")"
say "fuzzers ${SHMTF_FUZZ_SECONDS} s each, stress ${SHMTF_STRESS_SECONDS} s"
T="$REPO/tests"
if [[ $QUICK == 1 ]]; then
    # the misuse cases that touch memory or stamp arithmetic; the argument checks (capacities,
    # authorities, out-of-range stamps refused up front) run in the normal build only
    PYTEST_ARGS=(-k "not capacities and not authority and not refuses_a_stamp and not \
refuses_out_of_range and not lookup_at_a_time and not to_message and not Hash and not \
counted_not_raised" ${PYTEST_ARGS[@]+"${PYTEST_ARGS[@]}"})
    TESTS=("$T/core/test_misuse.py" "$T/writer/test_writer_fuzz.py"
           "$T/core/test_segment_fuzz.py::test_readers_never_crash_on_randomly_damaged_segments"
           "$T/core/test_concurrency.py::test_readers_never_see_a_torn_or_mixed_transform_while_the_writer_rewrites")
else
    TESTS=("$T/core/test_misuse.py" "$T/writer/test_writer_fuzz.py" "$T/core/test_segment_fuzz.py"
           "$T/core/test_concurrency.py" "$T/reader/test_batch_lookup.py" "$T/tf2/test_tf2_rules.py"
           "$T/tf2/test_tf2_errors.py")
fi
"$PY" -m pytest -q -p no:cacheprovider --rootdir "$REPO" "${TESTS[@]}" \
    ${PYTEST_ARGS[@]+"${PYTEST_ARGS[@]}"}
