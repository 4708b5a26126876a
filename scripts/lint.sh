#!/usr/bin/env bash
# Formatting and lint, as errors: clang-format (the repo's .clang-format) on every C++ file and
# pyflakes on every Python file. .ci/run calls it before the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"
mapfile -t cpp < <(git ls-files '*.cpp' '*.h')
mapfile -t py < <(git ls-files '*.py'; git grep -l -I '^#!/usr/bin/python3' -- scripts test cfg | grep -v '\.py$' || true)
status=0
clang-format --dry-run --Werror "${cpp[@]}" || status=1
pyflakes3 "${py[@]}" || status=1
if [ $status -ne 0 ]; then
  echo "lint.sh: FAILED (clang-format -i FILE fixes formatting)" >&2
else
  echo "lint.sh: ${#cpp[@]} C++ and ${#py[@]} Python files clean"
fi
exit $status
