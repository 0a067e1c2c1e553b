#!/usr/bin/env bash
# `./nfs test`: the linter, the type checker, then the whole pytest suite. Any failure fails it.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

status=0
echo "== ruff check"
ruff check nfs_ros test tools launch || status=1
echo "== mypy"
mypy || status=1
echo "== pytest"
# -p no:cacheprovider keeps a read-only checkout clean; exit 5 (no tests collected) is a failure.
python -m pytest -p no:cacheprovider "$@"
rc=$?
if [[ $rc -eq 5 ]]; then
    echo "nfs test: pytest collected no tests: failing" >&2
fi
[[ $rc -eq 0 ]] || status=1
exit $status
