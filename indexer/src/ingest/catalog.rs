//! Finding the assets of a library: per-asset `asset.json` sidecars, or one catalog CSV in either
//! the project's own column shape or the paper authors' (`id, name_en, bbx, caption_en, class_en,
//! retrieval_class_en, scaling_strategy, inner_placement, alignToWallNormal, license`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use imaginarium_shared::asset::{AssetMeta, Axis, Placement, Subspace};

use super::IngestFailure;

/// An asset's metadata and where its files are.
#[derive(Debug, Clone)]
pub struct CatalogEntry {
    pub meta: AssetMeta,
    pub model_path: PathBuf,
    /// The folder every file of the asset must lie in: the asset.json's folder, or the catalog
    /// CSV's folder.
    pub folder: PathBuf,
    /// The `asset.json`, or `catalog.csv:ROW`.
    pub meta_source: String,
}

/// Entries found and problems met while finding them.
#[derive(Debug, Default)]
pub struct Discovery {
    pub entries: Vec<CatalogEntry>,
    pub failures: Vec<IngestFailure>,
    /// Values that were not as expected but were made usable (a zero extent thickened): the asset
    /// is ingested and the report says what was changed.
    pub warnings: Vec<IngestFailure>,
}

/// The thickness a catalog size with a zero extent (a flat picture, a rug) is given, in metres.
pub const MIN_EXTENT_M: f32 = 0.005;

/// A size whose zero (or near-zero) extents are raised to [`MIN_EXTENT_M`], with what was done.
fn thicken(size: [f32; 3]) -> ([f32; 3], Option<String>) {
    if size.iter().all(|v| v.is_finite() && *v >= 0.0) && size.iter().any(|v| *v < MIN_EXTENT_M) {
        let thick = size.map(|v| v.max(MIN_EXTENT_M));
        let note = format!("size {size:?} has an extent under {MIN_EXTENT_M} m; taken as {thick:?}");
        (thick, Some(note))
    } else {
        (size, None)
    }
}

/// A catalog CSV is used when `library` is a `.csv` file or holds `catalog.csv`; otherwise every
/// `asset.json` below `library` is read, in path order.
pub fn discover(library: &Path) -> Discovery {
    let csv = if library.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")) {
        Some(library.to_path_buf())
    } else {
        Some(library.join("catalog.csv")).filter(|p| p.is_file())
    };
    match csv {
        Some(csv) => read_csv(&csv),
        None => read_sidecars(library),
    }
}

fn failure(asset: Option<&str>, file: &Path, reason: impl Into<String>) -> IngestFailure {
    IngestFailure {
        asset: asset.map(str::to_owned),
        file: file.to_path_buf(),
        reason: reason.into(),
    }
}

/// Every `asset.json` below `library`. Symlinked folders are followed only when they lead to a
/// folder inside the library not yet seen (a link out is reported, a loop is walked once).
fn read_sidecars(library: &Path) -> Discovery {
    let mut out = Discovery::default();
    let mut sidecars = Vec::new();
    let Ok(library_real) = library.canonicalize() else {
        out.failures.push(failure(
            None,
            library,
            "library folder does not exist or cannot be read",
        ));
        return out;
    };
    let mut seen = std::collections::HashSet::from([library_real.clone()]);
    let mut stack = vec![library.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) => {
                out.failures
                    .push(failure(None, &dir, format!("cannot list directory: {e}")));
                continue;
            }
        };
        for entry in entries.flatten() {
            let path = entry.path();
            let Ok(kind) = entry.file_type() else { continue };
            let is_link = kind.is_symlink();
            let real = if is_link {
                match path.canonicalize() {
                    Ok(r) => r,
                    Err(e) => {
                        out.failures.push(failure(None, &path, format!("broken symlink: {e}")));
                        continue;
                    }
                }
            } else {
                path.clone()
            };
            if real.is_dir() {
                if is_link && !real.starts_with(&library_real) {
                    out.failures.push(failure(
                        None,
                        &path,
                        format!(
                            "symlink leads outside the library (to {}); not followed",
                            real.display()
                        ),
                    ));
                } else if seen.insert(real.canonicalize().unwrap_or(real)) {
                    stack.push(path);
                }
            } else if path.file_name().is_some_and(|n| n == "asset.json") {
                sidecars.push(path);
            }
        }
    }
    sidecars.sort();
    for path in sidecars {
        if std::fs::metadata(&path).is_ok_and(|m| m.len() > MAX_SIDECAR_BYTES) {
            out.failures.push(failure(
                None,
                &path,
                format!("larger than {MAX_SIDECAR_BYTES} bytes; not read"),
            ));
            continue;
        }
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) => {
                out.failures.push(failure(None, &path, format!("cannot read: {e}")));
                continue;
            }
        };
        match serde_json::from_str::<AssetMeta>(&text) {
            Ok(meta) => {
                let folder = path.parent().unwrap_or(library).to_path_buf();
                out.entries.push(CatalogEntry {
                    model_path: folder.join(&meta.model),
                    meta,
                    folder,
                    meta_source: path.display().to_string(),
                });
            }
            Err(e) => out
                .failures
                .push(failure(None, &path, format!("invalid asset.json: {e}"))),
        }
    }
    out
}

/// Three numbers separated by commas, spaces, `x` or `*`, optionally in brackets.
fn parse_vec3(s: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = s
        .trim()
        .trim_start_matches(['[', '('])
        .trim_end_matches([']', ')'])
        .split(|c: char| c == ',' || c == '*' || c == 'x' || c == ';' || c.is_whitespace())
        .filter(|p| !p.is_empty())
        .collect();
    let vals: Vec<f32> = parts
        .iter()
        .map(|p| p.parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}' is not three numbers"))?;
    <[f32; 3]>::try_from(vals).map_err(|_| format!("'{s}' is not three numbers"))
}

/// A flag as catalogs write it: empty, words (`true`, `no`, …) or numbers (`1`, `1.0`, `0.0`: the
/// authors' file writes its flags as floats), any non-zero number being true.
fn parse_bool(s: &str) -> Result<bool, String> {
    match s.trim().to_ascii_lowercase().as_str() {
        "" | "false" | "no" | "n" | "f" => Ok(false),
        "true" | "yes" | "y" | "t" => Ok(true),
        other => match other.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v != 0.0),
            _ => Err(format!("'{other}' is not a boolean")),
        },
    }
}

/// A cell the catalog may leave empty where it is silent (a symmetry, a scaling strategy:
/// ingestion then reads one from the shape).
fn optional_cell<T: std::str::FromStr<Err = imaginarium_shared::Error>>(cell: &str) -> Result<Option<T>, String> {
    if cell.is_empty() {
        return Ok(None);
    }
    cell.parse()
        .map(Some)
        .map_err(|e: imaginarium_shared::Error| e.to_string())
}

/// An empty cell says nothing: ingestion reads the placement from the geometry.
fn parse_placement(s: &str) -> Result<Vec<Placement>, String> {
    let s = s.trim();
    if s.is_empty() {
        return Ok(Vec::new());
    }
    if s.starts_with('[') {
        return serde_json::from_str(s).map_err(|e| format!("placement '{s}': {e}"));
    }
    s.split([';', '|', ','])
        .map(|p| p.parse::<Placement>().map_err(|e| e.to_string()))
        .collect()
}

/// The authors' `inner_placement`: empty or false for none; true for "the whole inside"; or a JSON
/// list of subspaces, either objects `{name, center, size}` or arrays `[cx, cy, cz, sx, sy, sz]`.
fn parse_subspaces(s: &str, size: Option<[f32; 3]>) -> Result<Vec<Subspace>, String> {
    let s = s.trim();
    if s.starts_with('[') {
        if let Ok(v) = serde_json::from_str::<Vec<Subspace>>(s) {
            return Ok(v);
        }
        let arrays: Vec<[f32; 6]> = serde_json::from_str(s).map_err(|e| format!("inner_placement '{s}': {e}"))?;
        return Ok(arrays
            .into_iter()
            .enumerate()
            .map(|(i, a)| Subspace {
                name: format!("space_{i}"),
                center: [a[0], a[1], a[2]],
                size: [a[3], a[4], a[5]],
            })
            .collect());
    }
    if parse_bool(s)? {
        let size = size.ok_or("inner_placement is true but the row has no bbx to place into")?;
        return Ok(vec![Subspace {
            name: "inside".into(),
            center: [0.0, 0.0, size[2] * 0.5],
            size: [size[0] * 0.9, size[1] * 0.9, size[2] * 0.9],
        }]);
    }
    Ok(Vec::new())
}

/// Finds the model file of an authors'-shape row, which names only the id and `name_en`: the
/// authors' pipeline looks models up as `{name_en}.{ext}`, ours by id; both are tried, next to the
/// catalog, in `models/` and in a folder of either name.
fn find_model(root: &Path, id: &str, name: &str) -> Option<PathBuf> {
    let exts: Vec<&str> = super::load::model_extensions().collect();
    let stems: Vec<&str> = [id, name]
        .into_iter()
        .filter(|s| !s.is_empty() && !s.contains(['/', '\\']) && *s != "." && *s != "..")
        .collect();
    for stem in &stems {
        for dir in [root.to_path_buf(), root.join("models"), root.join(id), root.join(stem)] {
            for ext in &exts {
                let p = dir.join(format!("{stem}.{ext}"));
                if p.is_file() {
                    return Some(p);
                }
            }
        }
    }
    let dir = root.join(id);
    let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| exts.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    found.sort();
    found.into_iter().next()
}

/// Largest `asset.json` read (a sidecar is a few hundred bytes).
pub const MAX_SIDECAR_BYTES: u64 = 1 << 20;

/// Largest catalog CSV read (the authors' 2,043 rows are 0.7 MB).
pub const MAX_CATALOG_BYTES: u64 = 256 << 20;

fn read_csv(path: &Path) -> Discovery {
    let too_big = std::fs::metadata(path).map(|m| m.len() > MAX_CATALOG_BYTES);
    match (too_big, std::fs::File::open(path)) {
        (Ok(false), Ok(file)) => read_csv_from(path, file),
        (Ok(true), _) => Discovery {
            failures: vec![failure(
                None,
                path,
                format!("catalog is larger than {MAX_CATALOG_BYTES} bytes"),
            )],
            ..Default::default()
        },
        (Err(e), _) | (_, Err(e)) => Discovery {
            failures: vec![failure(None, path, format!("cannot read catalog: {e}"))],
            ..Default::default()
        },
    }
}

/// Reads a catalog CSV's rows from `data`; `path` names it in reports and its folder is where the
/// models are looked for. Public for the fuzz targets.
pub fn read_csv_from(path: &Path, data: impl std::io::Read) -> Discovery {
    let mut out = Discovery::default();
    let root = path.parent().unwrap_or(Path::new("."));
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(data);
    let headers: Vec<String> = match reader.headers() {
        Ok(h) => h.iter().map(|s| s.trim().to_owned()).collect(),
        Err(e) => {
            out.failures
                .push(failure(None, path, format!("catalog has no header row: {e}")));
            return out;
        }
    };
    let authors_shape = headers.iter().any(|h| h == "class_en");
    let required: &[&str] = if authors_shape {
        &["id", "bbx", "class_en", "retrieval_class_en", "scaling_strategy"]
    } else {
        &["id", "model", "category"]
    };
    if let Some(missing) = required.iter().find(|r| !headers.iter().any(|h| h == *r)) {
        out.failures
            .push(failure(None, path, format!("catalog header lacks column '{missing}'")));
        return out;
    }
    for (row_index, record) in reader.records().enumerate() {
        let row = row_index + 2; // 1-based, after the header
        let source = format!("{}:{row}", path.display());
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                out.failures.push(failure(None, path, format!("row {row}: {e}")));
                continue;
            }
        };
        let row_fields = Row(headers.iter().cloned().zip(record.iter().map(str::to_owned)).collect());
        let get = |k: &str| row_fields.get(k);
        let parsed = if authors_shape {
            authors_row(&row_fields)
        } else {
            own_row(&row_fields)
        };
        match parsed {
            Ok(mut meta) => {
                if authors_shape && !get("state").is_empty() {
                    out.warnings.push(failure(
                        Some(&meta.id),
                        path,
                        format!(
                            "row {row}: state '{}' (a flag of the authors' own curation) is not used; the asset is ingested",
                            get("state")
                        ),
                    ));
                }
                if let Some(size) = meta.size_m {
                    let (thick, note) = thicken(size);
                    if let Some(note) = note {
                        meta.size_m = Some(thick);
                        out.warnings
                            .push(failure(Some(&meta.id), path, format!("row {row}: {note}")));
                    }
                }
                let model_path = if authors_shape {
                    match find_model(root, &meta.id, get("name_en")) {
                        Some(p) => {
                            meta.model = p.strip_prefix(root).unwrap_or(&p).display().to_string();
                            p
                        }
                        None => {
                            out.failures.push(failure(
                                Some(&meta.id),
                                path,
                                format!(
                                    "row {row}: no model file {0}.{2} or {1}.{2} next to the catalog, in models/ or in {0}/",
                                    meta.id,
                                    get("name_en"),
                                    super::load::model_extensions().collect::<Vec<_>>().join("|")
                                ),
                            ));
                            continue;
                        }
                    }
                } else {
                    root.join(&meta.model)
                };
                out.entries.push(CatalogEntry {
                    meta,
                    model_path,
                    folder: root.to_path_buf(),
                    meta_source: source,
                });
            }
            Err(reason) => {
                let id = get("id");
                out.failures.push(failure(
                    (!id.is_empty()).then_some(id),
                    path,
                    format!("row {row}: {reason}"),
                ));
            }
        }
    }
    out
}

/// A `;`- or `|`-separated list cell, empty items dropped, repeats kept once.
fn list(cell: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for item in cell.split([';', '|']).map(str::trim).filter(|s| !s.is_empty()) {
        if !out.iter().any(|o| o == item) {
            out.push(item.to_owned());
        }
    }
    out
}

/// One CSV row by column name; a missing column reads as empty.
struct Row(HashMap<String, String>);

impl Row {
    fn get(&self, k: &str) -> &str {
        self.0.get(k).map(String::as_str).unwrap_or("")
    }
}

fn own_row(row: &Row) -> Result<AssetMeta, String> {
    let get = |k: &str| row.get(k);
    let size = get("size_m");
    let size_m = if size.is_empty() {
        None
    } else {
        Some(parse_vec3(size).map_err(|e| format!("size_m: {e}"))?)
    };
    let axis = |k: &str, default: Axis| -> Result<Axis, String> {
        let v = get(k);
        if v.is_empty() {
            Ok(default)
        } else {
            v.parse().map_err(|e: imaginarium_shared::Error| format!("{k}: {e}"))
        }
    };
    Ok(AssetMeta {
        id: get("id").to_owned(),
        model: get("model").to_owned(),
        category: get("category").to_owned(),
        retrieval_class: get("retrieval_class").to_owned(),
        caption: get("caption").to_owned(),
        size_m,
        up_axis: axis("up_axis", Axis::PosY)?,
        front_axis: axis("front_axis", Axis::PosZ)?,
        scaling_strategy: optional_cell(get("scaling_strategy"))?,
        symmetry: optional_cell(get("symmetry"))?,
        placement: parse_placement(get("placement"))?,
        align_to_wall: parse_bool(get("align_to_wall")).map_err(|e| format!("align_to_wall: {e}"))?,
        subspaces: if get("subspaces").is_empty() {
            Vec::new()
        } else {
            parse_subspaces(get("subspaces"), size_m)?
        },
        license: get("license").to_owned(),
        source: get("source").to_owned(),
        author: get("author").to_owned(),
        alternate_captions: list(get("alternate_captions")),
        aliases: list(get("aliases")),
    })
}

/// One row of the authors' file. Columns read: `id`, `name_en` (model lookup, caption fallback),
/// `bbx`, `caption_en`, `class_en`, `retrieval_class_en`, `scaling_strategy`, `inner_placement`,
/// `alignToWallNormal`, `license`, `source`, `author_name`, and the Chinese twins of the English
/// columns: `caption_cn` as an alternate caption, `class_cn` and `retrieval_class_cn` as aliases.
/// Ignored on purpose: `picture` (a preview image path, empty in the released file),
/// `portfolio_assets` and `state` (flags of the authors' own curation), `author_link`.
fn authors_row(row: &Row) -> Result<AssetMeta, String> {
    let get = |k: &str| row.get(k);
    let size_m = Some(parse_vec3(get("bbx")).map_err(|e| format!("bbx: {e}"))?);
    let class = get("class_en");
    let name = get("name_en");
    Ok(AssetMeta {
        id: get("id").to_owned(),
        model: String::new(),
        category: class.to_owned(),
        retrieval_class: get("retrieval_class_en").to_owned(),
        caption: if get("caption_en").is_empty() {
            name.to_owned()
        } else {
            get("caption_en").to_owned()
        },
        size_m,
        up_axis: Axis::PosY,
        front_axis: Axis::PosZ,
        scaling_strategy: optional_cell(get("scaling_strategy"))?,
        // The authors' file has no symmetry column: silent, so ingestion infers it.
        symmetry: None,
        // Nor a placement column: read from the geometry.
        placement: Vec::new(),
        align_to_wall: parse_bool(get("alignToWallNormal")).map_err(|e| format!("alignToWallNormal: {e}"))?,
        subspaces: parse_subspaces(get("inner_placement"), size_m)?,
        license: get("license").to_owned(),
        source: get("source").to_owned(),
        author: get("author_name").to_owned(),
        alternate_captions: [get("caption_cn")]
            .into_iter()
            .filter(|c| !c.is_empty())
            .map(str::to_owned)
            .collect(),
        aliases: list(&format!("{};{}", get("class_cn"), get("retrieval_class_cn"))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_in_many_spellings() {
        assert_eq!(parse_vec3("[0.5, 0.4, 1.2]").unwrap(), [0.5, 0.4, 1.2]);
        assert_eq!(parse_vec3("0.5 0.4 1.2").unwrap(), [0.5, 0.4, 1.2]);
        assert_eq!(parse_vec3("0.5x0.4x1.2").unwrap(), [0.5, 0.4, 1.2]);
        assert!(parse_vec3("0.5, 0.4").is_err());
        assert!(parse_vec3("a, b, c").is_err());
    }

    #[test]
    fn flags_and_sizes_in_the_authors_shapes() {
        for (text, flag) in [
            ("", false),
            ("0", false),
            ("0.0", false),
            ("1", true),
            ("1.0", true),
            ("True", true),
        ] {
            assert_eq!(parse_bool(text), Ok(flag), "{text:?}");
        }
        assert!(parse_bool("maybe").is_err());
        assert!(parse_bool("nan").is_err());
        let (thick, note) = thicken([1.2, 0.0, 0.8]);
        assert_eq!(thick, [1.2, MIN_EXTENT_M, 0.8]);
        assert!(note.unwrap().contains("under 0.005 m"));
        assert_eq!(thicken([1.0, 2.0, 3.0]), ([1.0, 2.0, 3.0], None));
        assert_eq!(
            thicken([1.0, -1.0, 3.0]).1,
            None,
            "negative sizes are left for validation to refuse"
        );
    }

    #[test]
    fn subspaces_from_the_authors_column() {
        assert!(parse_subspaces("", None).unwrap().is_empty());
        assert!(parse_subspaces("False", None).unwrap().is_empty());
        let whole = parse_subspaces("true", Some([1.0, 0.5, 2.0])).unwrap();
        assert_eq!(whole[0].center, [0.0, 0.0, 1.0]);
        let arrays = parse_subspaces("[[0,0,0.4,0.8,0.3,0.3],[0,0,1.2,0.8,0.3,0.3]]", None).unwrap();
        assert_eq!(arrays.len(), 2);
        assert_eq!(arrays[1].center[2], 1.2);
        assert!(parse_subspaces("maybe", None).is_err());
    }
}
