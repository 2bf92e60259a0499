//! `imaginarium view DATASET`: a web page to look at a dataset with — the scenes (thumbnail,
//! prompt, counts, fidelity where the truth is kept), a scene's guide, result and before/after
//! pictures, and an orbitable 3D view of its `scene.glb` with object metadata and the support tree.
//! The page and three.js are built into the binary (`services/web`); nothing comes from a CDN.
//!
//! Only files of known scene folders, from a fixed list of names, are served: a path names a
//! scene by its folder as the dataset listing found it, never by joining what the client sent.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, RwLock};

use anyhow::Context;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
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

/// One entry of the scene list.
fn describe(folder: &SceneFolder) -> Value {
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
        let scores = score_layout(&truth, l, |_| true, |_| Default::default());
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
    let scenes = tokio::task::spawn_blocking(move || viewer.rescan().values().map(describe).collect::<Vec<_>>()).await;
    match scenes {
        Ok(scenes) => axum::Json(scenes).into_response(),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, format!("listing the scenes: {e}\n")).into_response(),
    }
}

/// `/scenes/<scene id>/<file>`: the scene id may hold `/` (a folder below the dataset root).
async fn scene_file(State(viewer): State<Arc<Viewer>>, Path(path): Path<String>) -> Response {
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
    match tokio::task::spawn_blocking(move || std::fs::read(file)).await {
        Ok(Ok(bytes)) => ([(header::CONTENT_TYPE, mime)], bytes).into_response(),
        _ => not_found(format_args!("scene '{id}' has no {name}")),
    }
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
    let viewer = Arc::new(Viewer {
        root,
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
