#!/usr/bin/env bash
# What reading a metadata field from the library instead of the sidecar costs or buys (issue 16):
# the Sweet Home 3D library as converted (every asset.json names the field, from the converter's
# category table) against the same library with the field removed from every asset.json, so
# ingestion infers it — `scaling_strategy` from the shape (ScalingStrategy::infer), or
# `retrieval_class` from the category (indexer/src/ingest/classes.rs; with every asset silent, each
# category is its own class), or `placement` from the geometry (indexer/src/ingest/placement.rs). Prints how often the inferred value equals the stated one, per
# category, then the fidelity table of both (instance level, exact perception) on the seed sets.
#
#   tests/scripts/silent_metadata_bench.sh [--field scaling_strategy|retrieval_class|placement] [--scenes 50] [--seeds "0 100 1000"] [--bin target/release/imaginarium]
#
# Work goes to out/silent-FIELD-bench/.
set -euo pipefail
cd "$(dirname "$0")/../.."

field=scaling_strategy
scenes=50
seeds="0 100 1000"
bin=target/release/imaginarium
while [ $# -gt 0 ]; do
  case "$1" in
    --field) field="$2"; shift 2 ;;
    --scenes) scenes="$2"; shift 2 ;;
    --seeds) seeds="$2"; shift 2 ;;
    --bin) bin="$2"; shift 2 ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
done
# The catalog column that holds what ingestion inferred where the sidecar was silent.
case "$field" in
  scaling_strategy) inferred_column=inferred_scaling ;;
  retrieval_class) inferred_column=retrieval_class ;;
  placement) inferred_column=inferred_placement ;;
  *) echo "--field is scaling_strategy, retrieval_class or placement, not $field" >&2; exit 2 ;;
esac
[ -x "$bin" ] || { echo "no $bin: cargo build --release -p imaginarium-services" >&2; exit 1; }
work="out/silent-$field-bench"
mkdir -p "$work"

python3 assets/sweethome3d/convert.py --fetch --cache out/cache/sweethome3d --out "$work/stated" 2>"$work/convert-warnings.txt"
rm -rf "$work/silent"
cp -r "$work/stated" "$work/silent"
python3 - "$work/silent" "$field" <<'EOF'
import json, pathlib, sys
for path in pathlib.Path(sys.argv[1]).glob("*/asset.json"):
    meta = json.loads(path.read_text())
    meta.pop(sys.argv[2], None)
    path.write_text(json.dumps(meta, indent=2) + "\n")
EOF
for variant in stated silent; do
  rm -rf "$work/$variant-catalog" "$work/$variant-index"
  "$bin" ingest "$work/$variant" --out "$work/$variant-catalog" >"$work/$variant-ingest.txt"
  "$bin" index "$work/$variant-catalog" --out "$work/$variant-index" >/dev/null
done

python3 - "$work" "$field" "$inferred_column" <<'EOF'
import collections, sys
import pyarrow.parquet as pq
work, field, inferred_column = sys.argv[1:]
stated = {r["id"]: r for r in pq.read_table(f"{work}/stated-catalog/assets.parquet").to_pylist()}
silent = {r["id"]: r for r in pq.read_table(f"{work}/silent-catalog/assets.parquet").to_pylist()}
# A list (placement) reads as its items joined by "|".
name = lambda v: "|".join(v) if isinstance(v, list) else v
per = collections.defaultdict(collections.Counter)
first_agree = 0
for id, r in stated.items():
    said, found = r[field], silent[id][inferred_column]
    per[r["category"]][(name(said), name(found))] += 1
    if isinstance(said, list) and said[:1] == (found or [])[:1]:
        first_agree += 1
agree = sum(n for c in per.values() for (a, b), n in c.items() if a == b)
total = sum(sum(c.values()) for c in per.values())
print(f"inferred {field} = stated: {agree} of {total} assets ({100 * agree / max(total, 1):.1f} %)")
if first_agree:
    print(f"first inferred {field} = first stated: {first_agree} of {total} assets ({100 * first_agree / max(total, 1):.1f} %)")
print("| category | stated | inferred (assets) |")
print("| --- | --- | --- |")
for category, c in sorted(per.items()):
    stated_as = sorted({a for a, _ in c})
    guesses = ", ".join(f"{b} {n}" for (_, b), n in sorted(c.items(), key=lambda kv: -kv[1]))
    print(f"| {category} | {', '.join(stated_as)} | {guesses} |")
EOF

for variant in stated silent; do
  for seed in $seeds; do
    "$bin" eval --scenes "$scenes" --seed "$seed" --min-pixels 300 \
      --catalog "$work/$variant-catalog" --index "$work/$variant-index" \
      --json "$work/eval-$variant-$seed.json" >"$work/eval-$variant-$seed.txt"
  done
done

python3 - "$work" "$field" $seeds <<'EOF'
import json, sys
work, field, seeds = sys.argv[1], sys.argv[2], sys.argv[3:]
print(f"| {field} | seeds | objects | recovery | rotation AUC@60 | translation AUC@0.5 m | scene graph |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for variant in ("stated", "silent"):
    for seed in seeds:
        s = json.load(open(f"{work}/eval-{variant}-{seed}.json"))["rows"]["all"]
        print(f"| {variant} | {seed} | {s['objects']} | {100 * s['recovery']:.2f} | {100 * s['rotation_auc_60']:.2f} | "
              f"{100 * s['translation_auc_05']:.2f} | {100 * s['scene_graph']:.2f} |")
EOF
