#!/usr/bin/env python3
"""Turn Sweet Home 3D furniture libraries into an Imaginarium asset library.

The libraries come from Debian's `sweethome3d-furniture` package (section main, free licences:
CC0, CC-BY 3.0, CC-BY 3.0 US): five `.sh3f` zip files, each a Java properties catalog
(`PluginFurnitureCatalog.properties`: name, category, tags, real width / depth / height in cm,
elevation, creator, model path, optional model rotation) beside OBJ + MTL models and textures.
Nobody on this project made them: they are the "library we did not make" of issue 16.

For every piece whose name reads as one of the catalog categories below, the script writes
`OUT/<id>/asset.json` and copies the piece's OBJ, the MTL files it names and the textures those
name (nothing else, and nothing from outside the model's folder). Sizes come from the catalog
(Sweet Home 3D scales every model to them too); symmetry is left unset, as the catalog does not
say. Licences and authors are kept per asset, and `OUT/ATTRIBUTION.md` lists every asset with its
author and licence, as CC-BY asks.

    python3 assets/sweethome3d/convert.py --fetch --out out/libraries/sweethome3d
    python3 assets/sweethome3d/convert.py --furniture /usr/share/sweethome3d/furniture --out DIR
    python3 assets/sweethome3d/convert.py --fetch --out DIR --per-category 1 --max-model-kb 300

`--fetch` downloads the Debian package (`apt-get download`, ~120 MB) into `--cache` and unpacks it
with `dpkg-deb -x`; `--per-category N` keeps the N smallest models of each category (the CI subset).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

PACKAGE = "sweethome3d-furniture"
PACKAGE_DIR = "usr/share/sweethome3d/furniture"

# Each catalog file: its licence (SPDX where one exists; the Debian copyright file's words).
CATALOG_LICENSES = {
    "BlendSwap-CC-0": "CC0-1.0",
    "BlendSwap-CC-BY": "CC-BY-3.0",
    "KatorLegaz": "CC-BY-3.0-US",
    "Reallusion": "CC-BY-3.0-US",
    "Scopia": "CC-BY-3.0",
}

# Catalog sections that hold no indoor furniture.
SKIPPED_SECTIONS = {"Exterior", "Vehicles", "Characters", "Staircases", "Doors and windows"}


@dataclass(frozen=True)
class Category:
    name: str
    retrieval_class: str
    placement: tuple[str, ...]
    scaling: str
    align_to_wall: bool


def cat(name, retrieval_class, placement, scaling="ALIGNED_ANISOTROPIC", wall=False):
    return Category(name, retrieval_class, tuple(placement.split("|")), scaling, wall)


CATEGORIES = {
    c.name: c
    for c in [
        cat("bed", "bed", "floor", wall=True),
        cat("nightstand", "cabinet", "floor", wall=True),
        cat("wardrobe", "cabinet", "floor", wall=True),
        cat("dresser", "cabinet", "floor", wall=True),
        cat("kitchen_cabinet", "cabinet", "floor", wall=True),
        cat("tv_stand", "cabinet", "floor", wall=True),
        cat("bookshelf", "shelf", "floor", wall=True),
        cat("sofa", "sofa", "floor", wall=True),
        cat("armchair", "chair", "floor"),
        cat("office_chair", "chair", "floor"),
        cat("stool", "chair", "floor", scaling="RADIAL"),
        cat("dining_chair", "chair", "floor"),
        cat("coffee_table", "table", "floor"),
        cat("round_table", "table", "floor", scaling="RADIAL"),
        cat("desk", "table", "floor", wall=True),
        cat("dining_table", "table", "floor"),
        cat("floor_lamp", "lamp", "floor", scaling="RADIAL"),
        cat("table_lamp", "lamp", "on", scaling="RADIAL"),
        cat("pendant_lamp", "lamp", "ceiling", scaling="RADIAL"),
        cat("television", "electronics", "on", scaling="SORTED_ANISOTROPIC"),
        cat("laptop", "electronics", "on"),
        cat("refrigerator", "appliance", "floor", wall=True),
        cat("potted_plant", "decor", "floor|on", scaling="ISOTROPIC"),
        cat("vase", "decor", "on|inside", scaling="ISOTROPIC"),
        cat("mug", "tableware", "on|inside", scaling="ISOTROPIC"),
        cat("book", "book", "on|inside"),
        cat("picture", "wall_decor", "wall", scaling="SORTED_ANISOTROPIC", wall=True),
        cat("mirror", "wall_decor", "wall", scaling="SORTED_ANISOTROPIC", wall=True),
        cat("rug", "rug", "floor", scaling="SORTED_ANISOTROPIC"),
        cat("curtain", "curtain", "wall", scaling="SORTED_ANISOTROPIC", wall=True),
        # Categories no built-in word names, of classes the rooms' plans hold (a photo frame is
        # decor that stands on a foot, a bench a seat): the composer has to find them a place
        # from their class and placement, as it would a user's.
        cat("photo_frame", "decor", "on"),
        cat("bowl", "tableware", "on|inside", scaling="RADIAL"),
        cat("coffee_maker", "appliance", "on"),
        cat("microwave", "appliance", "on"),
        cat("desktop_computer", "electronics", "on"),
        cat("printer", "electronics", "on"),
        cat("stereo", "electronics", "on"),
        cat("bench", "chair", "floor"),
        cat("pouf", "chair", "floor", scaling="RADIAL"),
        # Of a class no plan holds: composed only where a prompt names it.
        cat("piano", "instrument", "floor"),
    ]
}

# (pattern over the lower-case name, category), first match wins. Names only: Sweet Home 3D's
# tags mix kinds ("Bed" on a sofa bed, "Chair" on a stool) and its sections are rooms.
RULES = [
    # Look like one of the categories by name, but are not furniture of that kind.
    (r"pool table|football table|technical table|changing table|table tennis|cup cake|remote control"
     r"|street lamp|outdoor lamp|camping lamp|wall lamp|upper (shelves )?cabinet|abdominal bench", None),
    (r"^frame\b|photo frame", "photo_frame"),
    (r"bedside|nightstand|night table", "nightstand"),
    (r"\b(tv|television) (cabinet|stand|unit)", "tv_stand"),
    (r"sofa bed|convertible sofa|\bsofa\b|couch", "sofa"),
    (r"\b(bed|crib|futon|day bed|cot)\b", "bed"),
    (r"wardrobe|cupboard|closet", "wardrobe"),
    (r"dresser|chest of drawers|drawers cabinet|dressing table|commode", "dresser"),
    (r"(lower|high|corner|glass door|kitchen|filing|sink) cabinet|island extension", "kitchen_cabinet"),
    (r"bookcase|bookshelf|shelves|\bshelf\b", "bookshelf"),
    (r"armchair", "armchair"),
    (r"office chair|desk chair", "office_chair"),
    (r"\bstool\b|bar chair", "stool"),
    (r"\bchair\b", "dining_chair"),
    (r"coffee table", "coffee_table"),
    (r"round table", "round_table"),
    (r"\bdesk\b(?! lamp)|workbench", "desk"),
    (r"(?<!bedside )\btable\b(?! lamp| fan| football| tennis)", "dining_table"),
    (r"pendant|ceiling lamp|chandelier|hanging light|ceiling light", "pendant_lamp"),
    (r"floor lamp|standard lamp", "floor_lamp"),
    (r"desk lamp|table lamp|little lamp|\blamp\b", "table_lamp"),
    (r"\b(tv|television)\b", "television"),
    (r"laptop|ibook|notebook computer", "laptop"),
    (r"refrigerator|fridge|(?<!chest )freezer", "refrigerator"),
    (r"\bplant\b|ficus|bonsai|cactus|orchid|flowers|spathiphyllum|yucca|tulips|lily", "potted_plant"),
    (r"^book$", "book"),
    (r"\bvase\b", "vase"),
    (r"\bmug\b|coffee cup|\bcup\b", "mug"),
    (r"^bowl\b", "bowl"),
    (r"coffee (maker|machine)", "coffee_maker"),
    (r"microwave", "microwave"),
    (r"\bimac\b|desktop computer", "desktop_computer"),
    (r"printer", "printer"),
    (r"^radio$|stereo", "stereo"),
    (r"\bpiano\b(?! bench)", "piano"),
    (r"\bbench\b", "bench"),
    (r"^puff$|\bpouf", "pouf"),
    (r"\bframe\b|picture|painting|poster", "picture"),
    (r"mirror", "mirror"),
    (r"\brug\b|carpet|bathmat|doormat", "rug"),
    (r"(?<!shower )curtain", "curtain"),
]


def category_of(name: str, height_m: float = 0.0, elevation_m: float = 0.0) -> Category | None:
    """The category a piece's name reads as; its size and elevation tell the kinds of lamp apart,
    and a floor-standing kind hung on a wall (an upper cabinet) is not that kind."""
    lower = name.lower()
    found = next((c for pattern, c in RULES if re.search(pattern, lower)), None)
    if found is None:
        return None
    if found in {"table_lamp", "floor_lamp", "pendant_lamp"}:
        if elevation_m >= 1.5:
            found = "pendant_lamp"
        elif found == "table_lamp" and height_m >= 1.2:
            found = "floor_lamp"
    category = CATEGORIES[found]
    if category.placement[0] == "floor" and elevation_m > 0.3:
        return None
    return category


def read_properties(text: str) -> dict[str, str]:
    """A Java .properties file: `key=value` / `key: value`, `\\` line continuations, `\\uXXXX`."""
    props: dict[str, str] = {}
    logical: list[str] = []
    pending = ""
    for raw in text.splitlines():
        line = pending + raw.lstrip() if pending else raw.strip()
        if not pending and (not line or line[0] in "#!"):
            continue
        trailing = len(line) - len(line.rstrip("\\"))
        if trailing % 2 == 1:
            pending = line[:-1]
            continue
        pending = ""
        logical.append(line)
    for line in logical:
        m = re.match(r"((?:\\.|[^=:\s\\])+)\s*[=:\s]\s*(.*)$", line)
        if not m:
            continue
        props[unescape(m.group(1))] = unescape(m.group(2))
    return props


def unescape(s: str) -> str:
    def one(m: re.Match) -> str:
        c = m.group(1)
        if c.startswith("u"):
            return chr(int(c[1:], 16))
        return {"t": "\t", "n": "\n", "r": "\r", "f": "\f"}.get(c, c)

    return re.sub(r"\\(u[0-9a-fA-F]{4}|.)", one, s)


def slug(s: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", s.lower()).strip("-")


# The axis of a model file that a Sweet Home 3D model rotation (row-major 3×3, applied to the
# model's points) turns onto +y (up) and onto +z (the front, towards the viewer), when the
# rotation turns file axes onto axes to within ~10°.
AXES = {(1, 0, 0): "+x", (-1, 0, 0): "-x", (0, 1, 0): "+y", (0, -1, 0): "-y", (0, 0, 1): "+z", (0, 0, -1): "-z"}


def axes_of(rotation: str | None) -> tuple[str, str] | None:
    if not rotation:
        return ("+y", "+z")
    try:
        m = [float(v) for v in rotation.split()]
    except ValueError:
        return None
    if len(m) != 9:
        return None
    rows = [m[0:3], m[3:6], m[6:9]]

    def axis(row):
        k = max(range(3), key=lambda i: abs(row[i]))
        if abs(row[k]) < 0.985:
            return None
        v = [0, 0, 0]
        v[k] = 1 if row[k] > 0 else -1
        return AXES[tuple(v)]

    # Model point p goes to R·p: the file axis that lands on +y is R's second row, on +z its third.
    up, front = axis(rows[1]), axis(rows[2])
    return (up, front) if up and front else None


def model_files(z: zipfile.ZipFile, obj_entry: str) -> tuple[dict[str, str], list[str]]:
    """The OBJ and what it needs, as {entry in the zip: path relative to the OBJ's folder}."""
    names = {n.lower(): n for n in z.namelist()}
    base = PurePosixPath(obj_entry).parent
    files = {obj_entry: PurePosixPath(obj_entry).name}
    warnings = []

    def add(relative: str) -> str | None:
        rel = PurePosixPath(relative.replace("\\", "/"))
        if rel.is_absolute() or ".." in rel.parts:
            warnings.append(f"{relative}: outside the model's folder, left out")
            return None
        entry = names.get(str(base / rel).lower())
        if entry is None:
            warnings.append(f"{relative}: not in the library, left out")
            return None
        files[entry] = str(rel)
        return entry

    obj = z.read(obj_entry).decode("latin-1")
    for line in obj.splitlines():
        if line.startswith("mtllib "):
            for mtl in line[7:].split():
                entry = add(mtl)
                if entry is None:
                    continue
                for mline in z.read(entry).decode("latin-1").splitlines():
                    parts = mline.strip().split()
                    if parts and parts[0].lower() in {"map_kd", "map_ka", "map_bump", "bump", "map_d", "map_ks"}:
                        add(parts[-1])
    return files, warnings


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--furniture", type=Path, help="folder holding the .sh3f files")
    ap.add_argument("--fetch", action="store_true", help=f"download Debian's {PACKAGE} into --cache")
    ap.add_argument("--cache", type=Path, default=Path("out/cache/sweethome3d"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--per-category", type=int, default=0, help="keep the N smallest models per category")
    ap.add_argument("--max-model-kb", type=int, default=0, help="skip models whose OBJ is larger")
    args = ap.parse_args()

    folder = args.furniture
    if args.fetch:
        folder = fetch(args.cache)
    if folder is None:
        folder = Path("/usr/share/sweethome3d/furniture")
    catalogs = sorted(folder.glob("*.sh3f"))
    if not catalogs:
        print(f"no .sh3f files in {folder} (install {PACKAGE}, or pass --fetch)", file=sys.stderr)
        return 1

    # Each catalog opened once: its pieces' models are read from it below.
    archives = {path: zipfile.ZipFile(path) for path in catalogs}
    pieces = []
    skipped: dict[str, int] = {}
    for path, z in archives.items():
        props = read_properties(z.read("PluginFurnitureCatalog.properties").decode("latin-1"))
        license = CATALOG_LICENSES.get(path.stem, props.get("license", "unknown"))
        indices = sorted({int(k.split("#", 1)[1]) for k in props if re.fullmatch(r"[A-Za-z]+#\d+", k)})
        for i in indices:
            get = lambda key: props.get(f"{key}#{i}", "")  # noqa: E731
            name = get("name")
            why = None
            if get("doorOrWindow") == "true" or get("category") in SKIPPED_SECTIONS:
                why = "not indoor furniture"
            try:
                size = [float(get(k)) / 100 for k in ("width", "depth", "height")]
                elevation = float(get("elevation") or 0) / 100
            except ValueError:
                size, elevation = None, 0.0
            category = category_of(name, size[2] if size else 0.0, elevation) if why is None else None
            if why is None and category is None:
                why = "no category for its name"
            axes = axes_of(get("modelRotation")) if why is None else None
            if why is None and axes is None:
                why = "model rotation not a quarter-turn"
            model = get("model").lstrip("/")
            if why is None and (not model.lower().endswith(".obj") or model not in z.namelist()):
                why = "model not an OBJ in the library"
            if why is None and (size is None or min(size) <= 0):
                why = "no size"
            if why:
                skipped[why] = skipped.get(why, 0) + 1
                continue
            kb = z.getinfo(model).file_size / 1024
            if args.max_model_kb and kb > args.max_model_kb:
                skipped["model over --max-model-kb"] = skipped.get("model over --max-model-kb", 0) + 1
                continue
            pieces.append(
                {
                    "zip": path,
                    "catalog": path.stem,
                    "piece_id": get("id"),
                    "name": name,
                    "tags": [t.strip() for t in get("tags").split(",") if t.strip()],
                    "category": category,
                    "axes": axes,
                    "model": model,
                    "size": size,
                    "license": license,
                    "creator": get("creator"),
                    "kb": kb,
                }
            )

    if args.per_category:
        by_category: dict[str, list] = {}
        for p in sorted(pieces, key=lambda p: (p["kb"], p["piece_id"])):
            by_category.setdefault(p["category"].name, []).append(p)
        pieces = [p for group in by_category.values() for p in group[: args.per_category]]

    args.out.mkdir(parents=True, exist_ok=True)
    ids: set[str] = set()
    attribution = [
        "# Attribution",
        "",
        f"Converted from Debian's `{PACKAGE}` package by `assets/sweethome3d/convert.py`.",
        "Each model keeps its author's licence: CC0-1.0 (BlendSwap-CC-0), CC-BY-3.0 (BlendSwap-CC-BY,",
        "Scopia), CC-BY-3.0-US (KatorLegaz, Reallusion). Models were copied unchanged; only the",
        "asset.json beside each is ours.",
        "",
        "| asset | name | author | licence | source |",
        "| --- | --- | --- | --- | --- |",
    ]
    written = 0
    for p in sorted(pieces, key=lambda p: (p["catalog"], p["piece_id"])):
        asset_id = slug(f"sh3d-{p['catalog']}-{p['piece_id'].split('#')[-1]}")[:120]
        while asset_id in ids:
            asset_id += "-b"
        ids.add(asset_id)
        z = archives[p["zip"]]
        files, warnings = model_files(z, p["model"])
        folder_out = args.out / asset_id
        if folder_out.exists():
            shutil.rmtree(folder_out)
        folder_out.mkdir(parents=True)
        for entry, relative in files.items():
            target = folder_out / relative
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(z.read(entry))
        c: Category = p["category"]
        meta = {
            "id": asset_id,
            "model": PurePosixPath(p["model"]).name,
            "category": c.name,
            "retrieval_class": c.retrieval_class,
            "caption": p["name"],
            "size_m": [round(v, 4) for v in p["size"]],
            "up_axis": p["axes"][0],
            "front_axis": p["axes"][1],
            "scaling_strategy": c.scaling,
            "placement": list(c.placement),
            "align_to_wall": c.align_to_wall,
            "license": p["license"],
            "source": f"Debian {PACKAGE} 1.8-1, {p['catalog']}.sh3f, {p['piece_id']}",
            "author": p["creator"],
        }
        # Tags that name the same category are synonyms a prompt may use ("Couch" on a sofa);
        # the rest ("Seat" on chairs and sofas alike, "Blend Swap") would only blur the words.
        aliases = sorted({t.lower() for t in p["tags"] if category_of(t) == c and t.lower() != c.name.replace("_", " ")})
        if aliases:
            meta["aliases"] = aliases
        (folder_out / "asset.json").write_text(json.dumps(meta, indent=2, ensure_ascii=False) + "\n")
        for w in warnings:
            print(f"{asset_id}: {w}", file=sys.stderr)
        attribution.append(
            f"| {asset_id} | {p['name']} | {p['creator']} | {p['license']} | {p['catalog']}.sh3f |"
        )
        written += 1
    for path, z in archives.items():
        for entry in z.namelist():
            if entry.upper() in {"LICENSE.TXT", "LICENSE"}:
                (args.out / f"LICENSE-{path.stem}.txt").write_bytes(z.read(entry))
    (args.out / "ATTRIBUTION.md").write_text("\n".join(attribution) + "\n")
    counts: dict[str, int] = {}
    for p in pieces:
        counts[p["category"].name] = counts.get(p["category"].name, 0) + 1
    print(f"wrote {written} assets to {args.out} ({len(counts)} categories)")
    print("  " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    print("skipped: " + ", ".join(f"{v} {k}" for k, v in sorted(skipped.items())))
    return 0


def fetch(cache: Path) -> Path:
    """Debian's package, downloaded and unpacked once into `cache`."""
    folder = cache / "root" / PACKAGE_DIR
    if any(folder.glob("*.sh3f")):
        return folder
    cache.mkdir(parents=True, exist_ok=True)
    subprocess.run(["apt-get", "download", PACKAGE], cwd=cache, check=True)
    deb = sorted(cache.glob(f"{PACKAGE}_*.deb"))[-1]
    subprocess.run(["dpkg-deb", "-x", deb.name, "root"], cwd=cache, check=True)
    deb.unlink()
    return folder


if __name__ == "__main__":
    sys.exit(main())
