#!/usr/bin/env bash
# Behaviour check for refactors: runs `eval --json` with two builds of the binary and compares the
# per-object scores byte for byte (timings differ run to run and are not compared).
#
#   cp target/debug/imaginarium /tmp/imaginarium-before    # before the change
#   ... change, cargo build -p imaginarium-services ...
#   bash tests/scripts/eval_identical.sh /tmp/imaginarium-before target/debug/imaginarium [EVAL ARGS]
#
# EVAL ARGS default to `--scenes 50 --seed 0` (instance level, exact perception); pass e.g.
# `--scenes 6 --seed 100 --level category --perception realistic` for another set.
set -euo pipefail
before=$1 after=$2
shift 2
args=("$@")
[ ${#args[@]} -gt 0 ] || args=(--scenes 50 --seed 0)
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
out=$(mktemp -d)
"$before" eval "${args[@]}" --json "$out/before.json" > "$out/before.txt" 2>&1
"$after" eval "${args[@]}" --json "$out/after.json" > "$out/after.txt" 2>&1
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
a, b = (json.load(open(f"{out}/{n}.json")) for n in ("before", "after"))
same_objects = json.dumps(a["objects"]) == json.dumps(b["objects"])
same_rest = {k: a[k] == b[k] for k in a if k != "objects"}
print(f"{len(a['objects'])} objects; per-object scores identical: {same_objects}; other fields identical: {all(same_rest.values())}")
sys.exit(0 if same_objects and all(same_rest.values()) else 1)
PY
