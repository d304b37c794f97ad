#!/usr/bin/env bash
# Static checks: ruff (lint and format) over the package, the tests and the benchmarks, and
# mypy --strict over the package as it is installed (the tests and benches are not typed).
# The repo maps writer/ -> shmtf.writer, reader/ -> shmtf.reader and tools/ -> shmtf.tools
# (pyproject.toml, package-dir); mypy cannot follow that mapping, so it checks a view of the
# tree with the installed layout, made of symlinks in a temporary directory.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PY="${SHMTF_PYTHON:-$REPO/.venv/bin/python}"
view="$(mktemp -d)"
trap 'rm -rf "$view"' EXIT
mkdir -p "$view/shmtf"
for f in "$REPO"/shmtf/*; do ln -s "$f" "$view/shmtf/"; done
ln -s "$REPO/writer" "$view/shmtf/writer"
ln -s "$REPO/reader" "$view/shmtf/reader"
ln -s "$REPO/tools" "$view/shmtf/tools"
status=0
"$PY" -m ruff check "$REPO/shmtf" "$REPO/writer" "$REPO/reader" "$REPO/tools" || status=1
"$PY" -m ruff check "$REPO/tests" "$REPO/bench" || status=1
"$PY" -m ruff format --check "$REPO/tests" "$REPO/bench" || status=1
# every module of shmtf/ itself, and every package (a folder with an __init__.py)
modules=()
for f in "$REPO"/shmtf/*.py; do
    m="$(basename "$f" .py)"
    [[ "$m" == __init__ ]] || modules+=(-m "shmtf.$m")
done
cd "$view" && "$PY" -m mypy --strict --config-file "$REPO/pyproject.toml" --follow-imports=silent --ignore-missing-imports \
    -m shmtf "${modules[@]}" -p shmtf.reader -p shmtf.writer -p shmtf.ingest -p shmtf.bag \
    -p shmtf.tools.dump -p shmtf.tools.tf2check || status=1
exit $status
