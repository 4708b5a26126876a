#!/usr/bin/env bash
# Formatting and lint, as errors: clang-format (the repo's .clang-format) on every C++ file,
# pyflakes on every Python file, and catkin_lint's errors on the package (package.xml against
# CMakeLists.txt: a find_package component without its depend, and the like; its warnings are
# mostly about file(GLOB) lists it cannot evaluate). .ci/run calls it before the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"
mapfile -t cpp < <(git ls-files '*.cpp' '*.h')
mapfile -t py < <(git ls-files '*.py'; git grep -l -I '^#!/usr/bin/python3' -- scripts test cfg | grep -v '\.py$' || true)
status=0
clang-format --dry-run --Werror "${cpp[@]}" || status=1
pyflakes3 "${py[@]}" || status=1
catkin_lint -W0 -q --pkg transfusion_pose . || status=1
if [ $status -ne 0 ]; then
  echo "lint.sh: FAILED (clang-format -i FILE fixes formatting; catkin_lint -W2 . explains)" >&2
else
  echo "lint.sh: ${#cpp[@]} C++ and ${#py[@]} Python files clean, catkin_lint: no errors"
fi
exit $status
