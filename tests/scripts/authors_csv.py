#!/usr/bin/env python3
"""Ingests the paper authors' real catalog CSV with a placeholder model for every row.

The authors publish `asset_data/imaginarium_asset_info.csv` (2,043 rows) in their repository
HiHiAllen/Imaginarium but not the models in it; this measures how many of its rows the ingester
accepts, and why it refuses the others, with a 1 m box OBJ standing in for every `{name_en}` model
(the size comes from the row's `bbx`, as for the real models).

    python3 tests/scripts/authors_csv.py PATH/imaginarium_asset_info.csv [--bin target/release/imaginarium]

Prints the counts and the refusals grouped by reason; exit code 0 when it ran.
"""
import argparse
import collections
import csv
import json
import pathlib
import re
import shutil
import subprocess
import tempfile

BOX = """v -0.5 0 -0.5
v 0.5 0 -0.5
v 0.5 0 0.5
v -0.5 0 0.5
v -0.5 1 -0.5
v 0.5 1 -0.5
v 0.5 1 0.5
v -0.5 1 0.5
f 1 2 3 4
f 8 7 6 5
f 1 5 6 2
f 2 6 7 3
f 3 7 8 4
f 4 8 5 1
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("csv", type=pathlib.Path)
    ap.add_argument("--bin", default="target/release/imaginarium")
    args = ap.parse_args()
    with open(args.csv, newline="", encoding="utf-8-sig") as f:
        rows = list(csv.DictReader(f))
    with tempfile.TemporaryDirectory() as tmp:
        lib = pathlib.Path(tmp, "library")
        lib.mkdir()
        shutil.copy(args.csv, lib / "catalog.csv")
        names = set()
        for row in rows:
            name = row.get("name_en", "")
            if name and "/" not in name and name not in names:
                names.add(name)
                (lib / f"{name}.obj").write_text(BOX)
        out = pathlib.Path(tmp, "catalog")
        run = subprocess.run([args.bin, "ingest", str(lib), "--out", str(out)], capture_output=True, text=True)
        report = json.loads((out / "ingest-report.json").read_text())
    failures = report["failures"]
    reasons = collections.Counter(re.sub(r"^row \d+: ", "", f["reason"]).split(" (")[0] for f in failures)
    warnings = collections.Counter(
        re.sub(r"\[.*?\]", "[...]", re.sub(r"^row \d+: ", "", w["reason"])) for w in report.get("warnings", [])
    )
    print(f"rows {len(rows)}, distinct name_en {len(names)}, ingested {len(report['ingested'])}, "
          f"refused {len(failures)}, warnings {len(report.get('warnings', []))}, exit code {run.returncode}")
    for reason, n in reasons.most_common():
        print(f"  refused {n:5d}: {reason}")
    for reason, n in warnings.most_common():
        print(f"  warning {n:5d}: {reason}")


if __name__ == "__main__":
    main()
