#!/usr/bin/env bash
# Peak memory of `index` against the number of assets (issue 16): the library as it is and copied
# k times over (each copy a new asset id, the same model files), ingested and indexed from scratch,
# the peak resident set and the time of each index printed as a table.
#
#   tests/scripts/index_memory.sh [--library DIR] [--copies "1 4"] [--bin target/release/imaginarium]
#
# The default library is the Sweet Home 3D subset in the repository (32 models; 24 before session 32); the full library
# (`python3 assets/sweethome3d/convert.py --fetch --out out/libraries/sweethome3d`) is what
# docs/benchmarks.md reports. Work goes to out/index-memory/.
set -euo pipefail
cd "$(dirname "$0")/../.."

library=assets/sweethome3d/subset
copies="1 4"
bin=target/release/imaginarium
while [ $# -gt 0 ]; do
  case "$1" in
    --library) library="$2"; shift 2 ;;
    --copies) copies="$2"; shift 2 ;;
    --bin) bin="$2"; shift 2 ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -x "$bin" ] || { echo "no $bin: cargo build --release -p imaginarium-services" >&2; exit 1; }
work=out/index-memory
mkdir -p "$work"

rows=()
for k in $copies; do
  lib="$work/library-x$k"
  rm -rf "$lib" "$work/catalog-x$k" "$work/index-x$k"
  python3 - "$library" "$lib" "$k" <<'EOF'
import json, pathlib, shutil, sys
src, dst, k = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), int(sys.argv[3])
dst.mkdir(parents=True)
for sidecar in sorted(src.glob("*/asset.json")):
    for c in range(k):
        folder = dst / (sidecar.parent.name + ("" if c == 0 else f"-copy{c}"))
        shutil.copytree(sidecar.parent, folder)
        meta = json.loads(sidecar.read_text())
        if c:
            meta["id"] = f"{meta['id']}-copy{c}"
        (folder / "asset.json").write_text(json.dumps(meta, indent=2))
EOF
  "$bin" ingest "$lib" --out "$work/catalog-x$k" >/dev/null 2>&1
  /usr/bin/time -v "$bin" index "$work/catalog-x$k" --out "$work/index-x$k" >"$work/index-x$k.txt" 2>"$work/index-x$k-time.txt"
  assets=$(grep -o "^indexed [0-9]*" "$work/index-x$k.txt" | awk "{print \$2}")
  rss_kb=$(grep "Maximum resident" "$work/index-x$k-time.txt" | awk '{print $NF}')
  wall=$(grep "Elapsed (wall" "$work/index-x$k-time.txt" | awk '{print $NF}')
  store=$(du -m "$work/index-x$k"/features-*.parquet | awk '{print $1}')
  rows+=("| ×$k | $assets | $wall | $((rss_kb / 1024)) MB | $store MB |")
done
echo "| copies | assets | index wall | peak RSS | feature store |"
echo "| --- | --- | --- | --- | --- |"
printf '%s\n' "${rows[@]}"
