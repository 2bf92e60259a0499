#!/usr/bin/env bash
# The third-party library benchmark (issue 16): Sweet Home 3D's furniture converted, ingested and
# indexed (timed, peak memory), then the fidelity table at instance level, exact perception, on
# three seed sets — beside the built-in library's on the same seeds.
#
#   tests/scripts/sweethome3d_bench.sh [--scenes 50] [--seeds "0 100 1000"] [--bin target/release/imaginarium]
#
# Work goes to out/sh3d-bench/ (the library, catalog, index, eval JSON); the table is printed at the end.
set -euo pipefail
cd "$(dirname "$0")/../.."

scenes=50
seeds="0 100 1000"
bin=target/release/imaginarium
while [ $# -gt 0 ]; do
  case "$1" in
    --scenes) scenes="$2"; shift 2 ;;
    --seeds) seeds="$2"; shift 2 ;;
    --bin) bin="$2"; shift 2 ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -x "$bin" ] || { echo "no $bin: cargo build --release -p imaginarium-services" >&2; exit 1; }
work=out/sh3d-bench
mkdir -p "$work"

python3 assets/sweethome3d/convert.py --fetch --cache out/cache/sweethome3d --out "$work/library" 2>"$work/convert-warnings.txt"
rm -rf "$work/catalog" "$work/index"
"$bin" ingest "$work/library" --out "$work/catalog"
/usr/bin/time -v "$bin" index "$work/catalog" --out "$work/index" 2>"$work/index-time.txt"
grep -E "Maximum resident|Elapsed" "$work/index-time.txt"

for library in sh3d builtin; do
  for seed in $seeds; do
    if [ "$library" = sh3d ]; then
      args=(--catalog "$work/catalog" --index "$work/index")
    else
      args=()
    fi
    "$bin" eval --scenes "$scenes" --seed "$seed" --min-pixels 300 "${args[@]}" \
      --json "$work/eval-$library-$seed.json" >"$work/eval-$library-$seed.txt"
  done
done

python3 - "$work" $seeds <<'EOF'
import json, sys
work, seeds = sys.argv[1], sys.argv[2:]
print("| library | seeds | scenes | objects/scene | recovery | rotation AUC@60 | translation AUC@0.5 m | scene graph |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
for library in ("sh3d", "builtin"):
    for seed in seeds:
        r = json.load(open(f"{work}/eval-{library}-{seed}.json"))
        s, scenes = r["rows"]["all"], r["scenes"]
        print(f"| {library} | {seed} | {scenes} | {s['objects'] / max(scenes, 1):.1f} | "
              f"{100 * s['recovery']:.2f} | {100 * s['rotation_auc_60']:.2f} | {100 * s['translation_auc_05']:.2f} | "
              f"{100 * s['scene_graph']:.2f} |")
EOF
