//! `imaginarium view DATASET`: a web page to look at a dataset with — the scenes (thumbnail,
//! prompt, counts, fidelity where the truth is kept), a scene's guide, result and before/after
//! pictures, and an orbitable 3D view of its `scene.glb` with object metadata and the support tree.
//! The page and three.js are built into the binary (`services/web`); nothing comes from a CDN.
//!
//! Only files of known scene folders, from a fixed list of names, are served: a path names a
//! scene by its folder as the dataset listing found it, never by joining what the client sent.
//! A `scene.glb` written with external meshes is served with its buffers pointed at
//! `buffers/<n>` beside it, and each is answered with the file the scene references — only where
//! that file lies inside the dataset or a catalog given with `--catalog`.

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::path::{Path as FsPath, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex, RwLock};
use std::time::SystemTime;

use anyhow::Context;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use imaginarium_indexer::export::{assemble_glb, read_glb};
use imaginarium_indexer::ingest::read_catalog;
use imaginarium_shared::asset::Symmetry;
use imaginarium_shared::layout::Layout;
use imaginarium_workers::dataset::compact::{SceneFolder, scene_folders};
use imaginarium_workers::evaluate::{score_layout, summarise};
use serde_json::{Value, json};

use super::api::serve::{ServerLimits, serve};
use super::cluster::terminated;

#[derive(clap::Args)]
pub struct Args {
    /// The dataset root (what `run` and the workers write).
    dataset: PathBuf,
    #[arg(long, default_value = "127.0.0.1:8090")]
    listen: SocketAddr,
    /// A catalog the scenes were made with (repeatable): the viewer serves the mesh files that
    /// scenes written with `--meshes external` reference in it (nothing else outside the
    /// dataset), and scores fidelity with its assets' symmetries.
    #[arg(long = "catalog")]
    catalogs: Vec<PathBuf>,
}

/// The files of a scene folder the page may ask for, with their media types.
const SCENE_FILES: [(&str, &str); 8] = [
    ("guide.png", "image/png"),
    ("result.png", "image/png"),
    ("result_unrefined.png", "image/png"),
    ("compare.png", "image/png"),
    ("refinement.png", "image/png"),
    ("scene.glb", "model/gltf-binary"),
    ("layout.json", "application/json"),
    ("truth_layout.json", "application/json"),
];

/// The page and what it loads, built in.
const STATIC: [(&str, &str, &[u8]); 6] = [
    ("viewer.js", "text/javascript", include_bytes!("../../web/viewer.js")),
    (
        "three/build/three.module.min.js",
        "text/javascript",
        include_bytes!("../../web/vendor/three/build/three.module.min.js"),
    ),
    (
        "three/build/three.core.min.js",
        "text/javascript",
        include_bytes!("../../web/vendor/three/build/three.core.min.js"),
    ),
    (
        "three/examples/jsm/loaders/GLTFLoader.js",
        "text/javascript",
        include_bytes!("../../web/vendor/three/examples/jsm/loaders/GLTFLoader.js"),
    ),
    (
        "three/examples/jsm/utils/BufferGeometryUtils.js",
        "text/javascript",
        include_bytes!("../../web/vendor/three/examples/jsm/utils/BufferGeometryUtils.js"),
    ),
    (
        "three/examples/jsm/controls/OrbitControls.js",
        "text/javascript",
        include_bytes!("../../web/vendor/three/examples/jsm/controls/OrbitControls.js"),
    ),
];

const INDEX: &str = include_str!("../../web/index.html");

struct Viewer {
    root: PathBuf,
    /// Folders (canonical) an external buffer of a scene may be read from: the dataset and the
    /// catalogs given.
    buffer_roots: Vec<PathBuf>,
    /// Each asset's rotational symmetry, from the catalogs given (fidelity scores a round table
    /// turned by any angle as right, as `eval` does).
    symmetry: HashMap<String, Symmetry>,
    /// Scene list entries by scene id, with the modification times they were made from: a
    /// listing re-reads and re-scores only scenes that changed.
    described: Mutex<HashMap<String, (FileTimes, Value)>>,
    /// The scene folders by id (their path in the dataset), as last listed.
    scenes: RwLock<BTreeMap<String, SceneFolder>>,
}

impl Viewer {
    fn rescan(&self) -> BTreeMap<String, SceneFolder> {
        let found: BTreeMap<String, SceneFolder> = scene_folders(&self.root)
            .into_iter()
            .map(|f| (f.rel.clone(), f))
            .collect();
        if let Ok(mut scenes) = self.scenes.write() {
            scenes.clone_from(&found);
        }
        found
    }

    /// The folder of a scene id, rescanning once for a scene written since the last listing.
    fn folder(&self, id: &str) -> Option<SceneFolder> {
        let known = self.scenes.read().ok().and_then(|s| s.get(id).cloned());
        known.or_else(|| self.rescan().get(id).cloned())
    }
}

fn not_found(what: impl std::fmt::Display) -> Response {
    (StatusCode::NOT_FOUND, format!("{what}\n")).into_response()
}

async fn index() -> Response {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], INDEX).into_response()
}

async fn static_file(Path(path): Path<String>) -> Response {
    match STATIC.iter().find(|(name, _, _)| *name == path) {
        Some((_, mime, bytes)) => ([(header::CONTENT_TYPE, *mime)], *bytes).into_response(),
        None => not_found(format_args!("no file /static/{path}")),
    }
}

/// Modification times of the files a scene list entry is made from.
type FileTimes = Vec<Option<SystemTime>>;

impl Viewer {
    /// One entry of the scene list, from the cache while its files are unchanged.
    fn describe(&self, folder: &SceneFolder) -> Value {
        let stamp: FileTimes = ["layout.json", "truth_layout.json", "job.json"]
            .iter()
            .map(|f| std::fs::metadata(folder.dir.join(f)).and_then(|m| m.modified()).ok())
            .collect();
        if let Some((seen, entry)) = self.described.lock().ok().and_then(|c| c.get(&folder.rel).cloned())
            && seen == stamp
        {
            return entry;
        }
        let entry = describe(folder, &self.symmetry);
        if let Ok(mut cache) = self.described.lock() {
            cache.insert(folder.rel.clone(), (stamp, entry.clone()));
        }
        entry
    }
}

/// One entry of the scene list.
fn describe(folder: &SceneFolder, symmetry: &HashMap<String, Symmetry>) -> Value {
    let read = |name: &str| std::fs::read(folder.dir.join(name)).ok();
    let layout: Option<Layout> = read("layout.json").and_then(|b| serde_json::from_slice(&b).ok());
    let job: Option<Value> = read("job.json").and_then(|b| serde_json::from_slice(&b).ok());
    let files: Vec<&str> = SCENE_FILES
        .iter()
        .map(|(name, _)| *name)
        .filter(|name| folder.dir.join(name).is_file())
        .collect();
    let fidelity = layout.as_ref().and_then(|l| {
        let truth: Layout = serde_json::from_slice(&read("truth_layout.json")?).ok()?;
        let scores = score_layout(
            &truth,
            l,
            |_| true,
            |asset| symmetry.get(asset).copied().unwrap_or_default(),
        );
        Some(summarise(&scores.iter().collect::<Vec<_>>()))
    });
    json!({
        "id": folder.rel,
        "job_id": job.as_ref().and_then(|j| j.get("job_id")).cloned().or_else(|| layout.as_ref().map(|l| json!(l.provenance.job_id))),
        "prompt": job.as_ref().and_then(|j| j.get("prompt")).cloned(),
        "seed": layout.as_ref().map(|l| l.provenance.seed),
        "objects": layout.as_ref().map_or(0, |l| l.objects.len()),
        "violations": layout.as_ref().map_or(0, |l| l.provenance.violations.len()),
        "files": files,
        "fidelity": fidelity,
    })
}

async fn list(State(viewer): State<Arc<Viewer>>) -> Response {
    let scenes =
        tokio::task::spawn_blocking(move || viewer.rescan().values().map(|f| viewer.describe(f)).collect::<Vec<_>>())
            .await;
    match scenes {
        Ok(scenes) => axum::Json(scenes).into_response(),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, format!("listing the scenes: {e}\n")).into_response(),
    }
}

/// `/scenes/<scene id>/<file>`: the scene id may hold `/` (a folder below the dataset root).
async fn scene_file(State(viewer): State<Arc<Viewer>>, Path(path): Path<String>) -> Response {
    if let Some((id, buffer)) = buffer_request(&path) {
        return buffer_file(&viewer, id, buffer).await;
    }
    let Some((id, file)) = path.rsplit_once('/') else {
        return not_found(format_args!("no scene file /scenes/{path}"));
    };
    let Some(&(name, mime)) = SCENE_FILES.iter().find(|(name, _)| *name == file) else {
        return not_found(format_args!("scenes have no file '{file}'"));
    };
    let Some(folder) = viewer.folder(id) else {
        return not_found(format_args!("no scene '{id}' in the dataset"));
    };
    let file = folder.dir.join(name);
    let is_glb = name == "scene.glb";
    match tokio::task::spawn_blocking(move || std::fs::read(file)).await {
        Ok(Ok(bytes)) if is_glb => ([(header::CONTENT_TYPE, mime)], with_served_buffers(bytes)).into_response(),
        Ok(Ok(bytes)) => ([(header::CONTENT_TYPE, mime)], bytes).into_response(),
        _ => not_found(format_args!("scene '{id}' has no {name}")),
    }
}

/// `<scene id>/buffers/<n>`: the scene and the buffer index asked for.
fn buffer_request(path: &str) -> Option<(&str, usize)> {
    let (rest, n) = path.rsplit_once('/')?;
    let id = rest.strip_suffix("/buffers")?;
    Some((id, n.parse().ok()?))
}

/// The buffers of a GLB that live in other files (external meshes), as URIs.
fn external_buffer_uris(doc: &Value) -> impl Iterator<Item = (usize, &str)> {
    doc["buffers"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
        .filter_map(|(i, b)| Some((i, b["uri"].as_str()?)))
        .filter(|(_, uri)| !uri.starts_with("data:"))
}

/// The GLB with every external buffer's URI turned into `buffers/<n>`, answered by
/// [`buffer_file`] (the browser resolves it beside the scene); unchanged without external buffers.
fn with_served_buffers(bytes: Vec<u8>) -> Vec<u8> {
    let Ok((mut doc, bin)) = read_glb(&bytes) else {
        return bytes;
    };
    let external: Vec<usize> = external_buffer_uris(&doc).map(|(i, _)| i).collect();
    if external.is_empty() {
        return bytes;
    }
    for i in external {
        doc["buffers"][i]["uri"] = json!(format!("buffers/{i}"));
    }
    let bin = bin.and_then(|r| bytes.get(r)).unwrap_or_default();
    assemble_glb(&doc, bin).unwrap_or(bytes)
}

/// The file a scene's external buffer `n` references, if it lies inside the dataset or a catalog
/// given to the viewer.
async fn buffer_file(viewer: &Viewer, id: &str, n: usize) -> Response {
    let Some(folder) = viewer.folder(id) else {
        return not_found(format_args!("no scene '{id}' in the dataset"));
    };
    let roots = viewer.buffer_roots.clone();
    let found = tokio::task::spawn_blocking(move || -> Result<Vec<u8>, String> {
        let glb = std::fs::read(folder.dir.join("scene.glb")).map_err(|e| format!("scene.glb: {e}"))?;
        let (doc, _) = read_glb(&glb)?;
        let uri = external_buffer_uris(&doc)
            .find(|&(i, _)| i == n)
            .map(|(_, uri)| uri.to_owned())
            .ok_or_else(|| format!("scene.glb has no external buffer {n}"))?;
        let file = resolve_buffer(&folder.dir, &uri, &roots)?;
        std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))
    })
    .await;
    match found {
        Ok(Ok(bytes)) => ([(header::CONTENT_TYPE, "application/octet-stream")], bytes).into_response(),
        Ok(Err(why)) => not_found(format_args!("scene '{id}', buffer {n}: {why}")),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, format!("{e}\n")).into_response(),
    }
}

/// A buffer URI of a scene in `dir`, as the file it names — refused unless that file lies inside
/// one of `roots` (canonical paths; symbolic links and `..` resolved first).
fn resolve_buffer(dir: &FsPath, uri: &str, roots: &[PathBuf]) -> Result<PathBuf, String> {
    let file = imaginarium_indexer::export::buffer_file(dir, uri)?
        .canonicalize()
        .map_err(|e| format!("'{uri}': {e}"))?;
    if !file.is_file() || !roots.iter().any(|root| file.starts_with(root)) {
        return Err(format!(
            "'{uri}' is outside the dataset and the catalogs given with --catalog"
        ));
    }
    Ok(file)
}

fn router(viewer: Arc<Viewer>) -> axum::Router {
    axum::Router::new()
        .route("/", get(index))
        .route("/static/{*path}", get(static_file))
        .route("/api/scenes", get(list))
        .route("/scenes/{*path}", get(scene_file))
        .with_state(viewer)
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(a.dataset.is_dir(), "{} is not a dataset folder", a.dataset.display());
    let root = a
        .dataset
        .canonicalize()
        .with_context(|| a.dataset.display().to_string())?;
    let mut buffer_roots = vec![root.clone()];
    let mut symmetry = HashMap::new();
    for catalog in &a.catalogs {
        buffer_roots.push(
            catalog
                .canonicalize()
                .with_context(|| format!("catalog {}", catalog.display()))?,
        );
        for record in read_catalog(catalog).with_context(|| format!("catalog {}", catalog.display()))? {
            let of_record = record.symmetry();
            symmetry.insert(record.meta.id, of_record);
        }
    }
    let viewer = Arc::new(Viewer {
        root,
        buffer_roots,
        symmetry,
        described: Mutex::new(HashMap::new()),
        scenes: RwLock::new(BTreeMap::new()),
    });
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(a.listen)
            .await
            .with_context(|| format!("listen address {}", a.listen))?;
        let scenes = viewer.rescan().len();
        eprintln!(
            "viewing {} ({scenes} scenes) at http://{}/",
            a.dataset.display(),
            listener.local_addr()?
        );
        serve(listener, router(viewer), ServerLimits::default(), terminated()).await?;
        Ok(ExitCode::SUCCESS)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffer_paths_and_uris_are_read_strictly() {
        assert_eq!(buffer_request("scenes/a/buffers/2"), Some(("scenes/a", 2)));
        assert_eq!(buffer_request("scenes/a/scene.glb"), None);
        assert_eq!(buffer_request("scenes/a/buffers/x"), None);
    }

    #[test]
    fn external_buffers_resolve_only_inside_the_roots() {
        let tmp = tempfile::tempdir().unwrap();
        let (dataset, catalog, other) = (tmp.path().join("d"), tmp.path().join("c"), tmp.path().join("o"));
        for dir in [dataset.join("s"), catalog.join("meshes"), other.clone()] {
            std::fs::create_dir_all(dir).unwrap();
        }
        std::fs::write(catalog.join("meshes/a.glb"), b"glTF").unwrap();
        std::fs::write(other.join("secret"), b"no").unwrap();
        let roots = [dataset.canonicalize().unwrap(), catalog.canonicalize().unwrap()];
        let scene = dataset.join("s");
        assert!(resolve_buffer(&scene, "../../c/meshes/a.glb", &roots).is_ok());
        for uri in [
            "../../o/secret",
            "/etc/passwd",
            "../../c/meshes",
            "..%2F..%2Fo%2Fsecret",
            "file:///etc/passwd",
        ] {
            let err = resolve_buffer(&scene, uri, &roots).unwrap_err();
            assert!(err.contains("outside") || err.contains("URI"), "{uri}: {err}");
        }
        std::os::unix::fs::symlink(other.join("secret"), scene.join("link")).unwrap();
        assert!(
            resolve_buffer(&scene, "link", &roots).is_err(),
            "a link out is followed, then refused"
        );
    }

    #[test]
    fn served_scenes_point_external_buffers_beside_themselves() {
        let doc = json!({"asset": {"version": "2.0"}, "buffers": [{"byteLength": 4}, {"byteLength": 8, "uri": "../../c/meshes/a.glb"}]});
        let glb = assemble_glb(&doc, &[1, 2, 3, 4]).unwrap();
        let served = with_served_buffers(glb.clone());
        let (served_doc, bin) = read_glb(&served).unwrap();
        assert_eq!(served_doc["buffers"][1]["uri"], "buffers/1");
        assert_eq!(served_doc["buffers"][0].get("uri"), None);
        assert_eq!(&served[bin.unwrap()], &[1, 2, 3, 4]);
        let embedded = assemble_glb(&json!({"asset": {"version": "2.0"}}), &[]).unwrap();
        assert_eq!(with_served_buffers(embedded.clone()), embedded, "nothing to change");
    }
}
