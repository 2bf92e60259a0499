#!/usr/bin/env bash
# What running jobs at once buys (`run --concurrency N`), on image jobs perceived by ONNX models
# that have memorised one procedural guide (tests/fixtures/onnx/make_perception_models.py; the depth
# model batched, max_batch 4) and on procedural prompt jobs. Prints the wall time of each run; every
# configuration runs REPEATS times (default 3), in turn, on the same jobs.
#   bash tests/scripts/jobs_at_once_bench.sh [BIN] [JOBS] [REPEATS]
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
bin="$(realpath "${1:-$repo/target/release/imaginarium}")"
jobs="${2:-8}"
repeats="${3:-3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(python3 -c 'import onnxruntime, pathlib; print(sorted((pathlib.Path(onnxruntime.__file__).parent / "capi").glob("libonnxruntime.so*"))[0])')}"
cd "$repo"
"$bin" generate --prompt "a bedroom with a bed and a nightstand" --seed 3 --size 256 \
  --out "$work/procedural" --catalog "$work/cat" --index "$work/idx" >/dev/null
cd "$work"
models="$repo/tests/fixtures/onnx/make_perception_models.py"
python3 "$models" depth-memorised procedural/guide_depth.png depth.onnx
python3 "$models" yolo-seg-memorised procedural/guide_instances.png procedural/guide_labels.json seg.onnx
python3 - "$jobs" <<'PY'
import json, math, sys
n = int(sys.argv[1])
fy = json.load(open("procedural/guide_labels.json"))["intrinsics"]["fy"]
fov = math.degrees(2 * math.atan(128 / fy))
open("imaginarium.toml", "w").write(f"""[perception.depth]
backend = "onnx"
model = "depth.onnx"
input_size = [256, 256]
max_batch = 4

[perception.segmentation]
backend = "onnx"
model = "seg.onnx"
input_size = 256

[perception]
min_mask_pixels = 1

[perception.camera]
fov_deg = {fov}
""")
with open("images.jsonl", "w") as f:
    for k in range(n):
        f.write(json.dumps({"version": 1, "job_id": f"image-{k}", "kind": "generate",
                            "guide_image": "procedural/guide.png", "seed": 3, "output": "scenes"}) + "\n")
PY
for r in $(seq 1 "$repeats"); do
  for n in 1 2 4; do
    rm -rf "ds-$n"
    echo "image jobs, --concurrency $n: $("$bin" run --jsonl images.jsonl --dataset "ds-$n" --input-root . \
      --concurrency "$n" --catalog cat --index idx 2>/dev/null | grep -o 'in [0-9.]* s')"
  done
  for n in 1 2; do
    rm -rf "dp-$n"
    echo "prompt jobs (procedural, 256²), --concurrency $n: $("$bin" run --count "$jobs" --prompt "a bedroom" \
      --dataset "dp-$n" --concurrency "$n" --catalog cat --index idx 2>/dev/null | grep -o 'in [0-9.]* s')"
  done
done
