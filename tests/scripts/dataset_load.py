#!/usr/bin/env python3
"""Loads an `imaginarium dataset export` with the tools ML users load datasets with, and prints
what each saw as one JSON object (the Rust test compares it with the scene folders).

    python3 tests/scripts/dataset_load.py --hf HF_DIR --webdataset WDS_DIR

Needs `datasets`, `pillow`, `polars`, `duckdb` and `webdataset` (PyPI; .ci/setup installs them).
"""
import argparse
import glob
import json
import os
import struct

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")


def hf(folder):
    import datasets
    import duckdb
    import polars as pl
    import pyarrow.parquet as pq

    ds = datasets.load_dataset(folder, split="train")
    first = ds[0]
    files = sorted(glob.glob(os.path.join(folder, "data", "*.parquet")))
    meta = pq.read_schema(files[0]).metadata
    table = pl.read_parquet(os.path.join(folder, "data", "*.parquet"))
    con = duckdb.connect()
    glob_path = os.path.join(folder, "data", "*.parquet")
    duck_rows, duck_objects = con.execute(
        f"SELECT count(*), sum(len(objects)) FROM read_parquet('{glob_path}')"
    ).fetchone()
    duck_translation_len = con.execute(
        f"SELECT DISTINCT len(o.translation) FROM (SELECT unnest(objects) AS o FROM read_parquet('{glob_path}'))"
    ).fetchall()
    return {
        "rows": len(ds),
        "features": {k: type(v).__name__ for k, v in ds.features.items()},
        "job_ids": sorted(ds["job_id"]),
        "objects_per_scene": {r["job_id"]: len(r["objects"]) for r in ds},
        "guide_size": list(first["guide"].size),
        "guide_mode": first["guide"].mode,
        "depth_mode": first["guide_depth"].mode,
        "first_object": first["objects"][0] if first["objects"] else None,
        "schema_version": meta[b"imaginarium.schema_version"].decode(),
        "polars_rows": table.height,
        "polars_translation_dtype": str(table.schema["objects"]),
        "duckdb_rows": duck_rows,
        "duckdb_objects": int(duck_objects or 0),
        "duckdb_translation_lengths": [r[0] for r in duck_translation_len],
        "card_has_yaml": open(os.path.join(folder, "README.md")).read().startswith("---\n"),
    }


def glb_stands_alone(data):
    """Whether a GLB holds every buffer itself (no `uri`: nothing to fetch from elsewhere)."""
    magic, version, _ = struct.unpack_from("<4sII", data, 0)
    json_len, chunk = struct.unpack_from("<I4s", data, 12)
    if magic != b"glTF" or version != 2 or chunk != b"JSON":
        return False
    doc = json.loads(data[20 : 20 + json_len])
    return all("uri" not in b for b in doc.get("buffers", []))


def wds(folder):
    import webdataset

    shards = sorted(glob.glob(os.path.join(folder, "shards", "*.tar")))
    samples = []
    for s in webdataset.WebDataset(shards, shardshuffle=False).decode("pil"):
        samples.append(
            {
                "key": s["__key__"],
                "job_id": s["json"]["job_id"],
                "objects": len(s["layout.json"]["objects"]),
                "guide_size": list(s["guide.png"].size),
                "has_result": "result.png" in s,
                "has_glb": "scene.glb" in s,
                "glb_standalone": "scene.glb" in s and glb_stands_alone(s["scene.glb"]),
            }
        )
    return {"samples": samples}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--hf")
    p.add_argument("--webdataset")
    a = p.parse_args()
    out = {}
    if a.hf:
        out["hf"] = hf(a.hf)
    if a.webdataset:
        out["webdataset"] = wds(a.webdataset)
    print(json.dumps(out, default=str))


if __name__ == "__main__":
    main()
