#!/bin/sh
# Write the outputs of `dracon propose --json --write` for the built-in and
# tutorial designs into DIR (one .json and one .toml per design), with the
# CPU time of each call in DIR/times.txt, so two trees' outputs can be
# compared byte for byte: `diff -r DIR_BEFORE DIR_AFTER`.
# Usage: bench/propose_outputs.sh DRACON_EXECUTABLE DIR  (run from the worktree root)
# Each call runs in DIR and writes there by a relative name, so the JSON's
# "written" is the same in every DIR.
set -u
DRACON=$1
ROOT=$(pwd)
mkdir -p "$2"
OUT=$(cd "$2" && pwd)
cd "$OUT"
: > "$OUT/times.txt"
run() {
    name=$1; shift
    /usr/bin/time -f "$name %e s wall %U s user %S s sys" -a -o "$OUT/times.txt" \
        "$DRACON" propose "$@" --json --write "$name.toml" > "$OUT/$name.json"
    echo "exit $?" >> "$OUT/$name.json"
}
run yuan-book-1988 --case yuan-book-1988
run yuan-book-1988-robust --case yuan-book-1988-robust
run planar-3-link --case planar-3-link
for f in "$ROOT"/docs/tutorial/my-arm*.toml; do
    run "$(basename "$f" .toml)" "$f"
done
