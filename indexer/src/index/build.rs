//! Building an index: render every asset's 20 + 162 views, extract features, write the feature
//! store, the HNSW graph over retrieval vectors and the manifest. Unchanged assets are skipped, and
//! the assets a killed build had finished are resumed from its checkpoint ([`super::checkpoint`]).

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::Path;
use std::sync::mpsc;
use std::time::Instant;

use glam::{Mat4, Vec3};
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::geometry::ViewSet;
use imaginarium_shared::mesh::Mesh;
use imaginarium_shared::schema::{assets_schema, assets_to_batch};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::checkpoint::{self, Checkpoint};
use super::feature_store::{FeatureRow, features_file};
use super::feature_stream::{FeatureStoreWriter, SortedStoreReader, store_asset_ids};
use super::manifest::{MANIFEST_VERSION, Manifest, RENDERER_VERSION, file_hash};
use super::views::{VIEWS_FILE, View, all_views, views_batch, views_schema};
use super::voxels::{VOXELS_FILE, VoxelRow, read_voxels, voxel_rows, write_voxels};
use super::{HNSW_BASENAME, Shard};
use crate::ann::{AnnBackend, AnnParams, FlatVectors};
use crate::features::{ExtractorSpec, FeatureExtractor, ViewInput};
use crate::ingest::{ASSETS_FILE, load_canonical_mesh, read_catalog};
use crate::render::budget::within_budget;
use crate::render::{Framing, GpuContext, RenderedView, Renderer, SceneInstance, ViewCamera};
use crate::store::write_parquet;
use crate::{IndexerError, Result};

#[derive(Debug, Clone)]
pub struct IndexOptions {
    pub extractor: ExtractorSpec,
    pub framing: Framing,
    pub ann: AnnParams,
    pub shard: Option<Shard>,
    /// Re-render everything even when nothing changed.
    pub force: bool,
    /// Triangles an asset is rendered with at most (0: all); the catalog keeps the full mesh.
    pub triangle_budget: u32,
    /// Side of the rotation templates; `None`: what the extractor reads
    /// ([`FeatureExtractor::template_side`]). Never larger than the retrieval views.
    pub template_size: Option<u32>,
}

impl Default for IndexOptions {
    fn default() -> Self {
        IndexOptions {
            extractor: ExtractorSpec::Classical,
            framing: Framing::default(),
            ann: AnnParams::default(),
            shard: None,
            force: false,
            triangle_budget: crate::render::budget::DEFAULT_TRIANGLE_BUDGET,
            template_size: None,
        }
    }
}

impl IndexOptions {
    /// The options `manifest`'s index was built with, so that bringing it up to date (a newer
    /// renderer, changed assets) keeps its extractor, framing, graph and triangle budget.
    pub fn of_manifest(manifest: &Manifest) -> IndexOptions {
        IndexOptions {
            extractor: manifest.extractor_spec.clone(),
            framing: manifest.framing,
            ann: manifest.ann,
            shard: manifest.shard.map(|[index, count]| Shard { index, count }),
            force: false,
            triangle_budget: manifest.triangle_budget,
            template_size: Some(manifest.framing.size_of(ViewSet::Pose162)),
        }
    }
}

/// One asset that could not be indexed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IndexFailure {
    pub asset: String,
    pub reason: String,
}

/// What a build did, with its time split.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct IndexReport {
    pub indexed: usize,
    pub rendered: usize,
    pub reused: usize,
    /// Assets an interrupted build had finished, taken from its checkpoint instead of rendered.
    #[serde(default)]
    pub resumed: usize,
    pub failures: Vec<IndexFailure>,
    pub views_rendered: usize,
    /// Triangles of the rendered assets' meshes, and how many of them were drawn (the budget).
    #[serde(default)]
    pub triangles: u64,
    #[serde(default)]
    pub triangles_drawn: u64,
    pub render_s: f64,
    pub features_s: f64,
    pub write_s: f64,
    pub total_s: f64,
    /// True when nothing changed and no file was rewritten.
    pub up_to_date: bool,
}

/// Renders one asset (canonical frame, at the origin, instance id 1) from the given cameras.
pub fn render_asset(
    ctx: &GpuContext,
    renderer: &mut Renderer,
    mesh: &Mesh,
    cams: &[ViewCamera],
) -> Result<Vec<RenderedView>> {
    let gpu = renderer.upload(ctx, mesh);
    renderer
        .render(
            ctx,
            &[SceneInstance {
                mesh: &gpu,
                transform: Mat4::IDENTITY,
                instance_id: 1,
            }],
            cams,
        )
        .map_err(|e| IndexerError::Other(format!("render: {e}")))
}

/// The camera of each view, framed on the mesh's extent, at its view set's size.
fn asset_cameras(mesh: &Mesh, framing: &Framing, views: &[View]) -> Vec<ViewCamera> {
    let extent = mesh.bounds().map(|b| b.size()).unwrap_or(Vec3::ONE);
    views
        .iter()
        .map(|v| framing.camera_in(v.set, extent, v.direction))
        .collect()
}

/// Pixels an index build renders in one atlas pass (8 views of 224², 24 of 128²). An asset's views
/// travel to the features a pass at a time, so the atlas, its read-back and the views waiting for
/// their features stay small whatever the number of views; and llvmpipe bins the triangles of
/// every view of a pass at once, so a heavy mesh's pass costs memory by views × triangles: on
/// Sweet Home 3D's models, 32 views of 224² a pass peaked at 725–794 MB, 16 at 491, 8 at 420, at
/// the same speed (docs/benchmarks.md, "Session 32").
const PIXELS_PER_PASS: usize = 8 * 224 * 224;

/// `views` cut into passes: each run of one view set (one image size) into passes of at most
/// [`PIXELS_PER_PASS`], as even as they can be (so that a set's passes fit the atlas its first
/// one sized); always at least one pass, so that every asset sends its last.
fn passes(views: &[View], framing: &Framing) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    while start < views.len() {
        let set = views[start].set;
        let run = views[start..].iter().take_while(|v| v.set == set).count();
        let side = framing.size_of(set).max(1) as usize;
        let per_pass = (PIXELS_PER_PASS / (side * side)).max(1);
        let count = run.div_ceil(per_pass);
        let size = run.div_ceil(count);
        out.extend(
            (start..start + run)
                .step_by(size)
                .map(|s| s..(s + size).min(start + run)),
        );
        start += run;
    }
    if out.is_empty() {
        out.push(0..0);
    }
    out
}

/// One pass's views of an asset, on their way from the render thread to the features.
struct RenderedPass {
    asset: String,
    /// Which of the views these are.
    range: Range<usize>,
    views: std::result::Result<Vec<RenderedView>, String>,
    /// The asset's triangles and how many were drawn (the budget).
    triangles: [u64; 2],
    /// The asset's last pass (or the one that failed).
    last: bool,
    render_s: f64,
}

/// Renders every asset of `todo` from every view, a pass at a time, sending the passes in order;
/// an asset that fails sends its reason as its last pass. Stops when the receiver is gone.
fn render_passes(
    ctx: &GpuContext,
    renderer: &mut Renderer,
    catalog: &Path,
    todo: &[&AssetRecord],
    options: &IndexOptions,
    views: &[View],
    tx: &mpsc::SyncSender<RenderedPass>,
) {
    // Every asset shows the same views, so the same passes; drawn one ahead of the one being read
    // back (the renderer's two target sets).
    let ranges = passes(views, &options.framing);
    for rec in todo {
        let mut t = Instant::now();
        let mesh = match load_canonical_mesh(catalog, rec) {
            Ok(mesh) => mesh,
            Err(e) => {
                let failed = RenderedPass {
                    asset: rec.meta.id.clone(),
                    range: 0..0,
                    views: Err(e.to_string()),
                    triangles: [0; 2],
                    last: true,
                    render_s: t.elapsed().as_secs_f64(),
                };
                if tx.send(failed).is_err() {
                    return;
                }
                continue;
            }
        };
        let drawn = within_budget(&mesh, options.triangle_budget);
        let triangles = [mesh.triangle_count() as u64, drawn.triangle_count() as u64];
        let cams = asset_cameras(&drawn, &options.framing, views);
        let gpu = renderer.upload(ctx, &drawn);
        let instance = [SceneInstance {
            mesh: &gpu,
            transform: Mat4::IDENTITY,
            instance_id: 1,
        }];
        let (mut stopped, mut sent_last) = (false, false);
        let rendered = renderer.render_passes(ctx, &instance, ranges.iter().map(|r| &cams[r.clone()]), |k, views| {
            let range = ranges[k].clone();
            let last = range.end == cams.len();
            let pass = RenderedPass {
                asset: rec.meta.id.clone(),
                range,
                views: Ok(views),
                triangles,
                last,
                render_s: t.elapsed().as_secs_f64(),
            };
            stopped = tx.send(pass).is_err();
            sent_last = last;
            t = Instant::now();
            !stopped
        });
        if stopped {
            return;
        }
        // A failed pass, or an asset with no views, still ends with its last pass.
        let tail = match rendered {
            Err(e) => Some(Err(format!("render: {e}"))),
            Ok(()) if !sent_last => Some(Ok(Vec::new())),
            Ok(()) => None,
        };
        if let Some(views) = tail {
            let pass = RenderedPass {
                asset: rec.meta.id.clone(),
                range: 0..0,
                views,
                triangles,
                last: true,
                render_s: t.elapsed().as_secs_f64(),
            };
            if tx.send(pass).is_err() {
                return;
            }
        }
    }
}

/// The feature side of a build: each pass's views become feature rows as they arrive; an asset's
/// rows go to the checkpoint after its last pass, or its failure to the report.
fn extract_passes(
    extractor: &dyn FeatureExtractor,
    views: &[View],
    framing: &Framing,
    passes: mpsc::Receiver<RenderedPass>,
    mut finished: impl FnMut(&mut IndexReport, String, std::result::Result<Vec<FeatureRow>, String>) -> Result<()>,
    report: &mut IndexReport,
) -> Result<()> {
    let mut rows: std::result::Result<Vec<FeatureRow>, String> = Ok(Vec::new());
    for pass in passes {
        report.render_s += pass.render_s;
        let t = Instant::now();
        if let Ok(so_far) = &mut rows {
            let more = pass.views.and_then(|r| {
                report.views_rendered += r.len();
                rows_for_asset(extractor, &pass.asset, &views[pass.range.clone()], &r, framing)
            });
            match more {
                Ok(more) => so_far.extend(more),
                Err(reason) => rows = Err(reason),
            }
        }
        if pass.last {
            report.triangles += pass.triangles[0];
            report.triangles_drawn += pass.triangles[1];
            finished(report, pass.asset, std::mem::replace(&mut rows, Ok(Vec::new())))?;
        }
        report.features_s += t.elapsed().as_secs_f64();
    }
    Ok(())
}

/// Features of one rendered asset view.
pub fn view_features(
    extractor: &dyn FeatureExtractor,
    view: &RenderedView,
    focal_px: f32,
) -> Result<crate::features::ViewFeatures, crate::features::FeatureError> {
    let mask: Vec<bool> = view.instance.iter().map(|&i| i != 0).collect();
    let normals: Vec<Vec3> = (0..view.instance.len()).map(|i| view.normal_at(i)).collect();
    extractor.extract(&ViewInput {
        width: view.width,
        height: view.height,
        rgba: &view.rgba,
        depth: &view.depth,
        normals: &normals,
        mask: &mask,
        focal_px,
    })
}

fn rows_for_asset(
    extractor: &dyn FeatureExtractor,
    id: &str,
    views: &[View],
    rendered: &[RenderedView],
    framing: &Framing,
) -> Result<Vec<FeatureRow>, String> {
    views
        .par_iter()
        .zip(rendered.par_iter())
        .map(|(v, r)| {
            // A thin asset seen exactly edge-on shows nothing: that view simply has no features.
            let f = match view_features(extractor, r, framing.intrinsics_of(v.set).fx) {
                Err(crate::features::FeatureError::EmptyMask) => crate::features::ViewFeatures {
                    global: Vec::new(),
                    grid: Vec::new(),
                },
                other => other.map_err(|e| format!("{} view {}: {e}", v.set, v.index))?,
            };
            Ok(FeatureRow {
                asset_id: id.to_owned(),
                view_set: v.set,
                view_index: v.index,
                global: if v.set == ViewSet::Dodeca20 {
                    f.global
                } else {
                    Vec::new()
                },
                grid: if v.set == ViewSet::Pose162 { f.grid } else { Vec::new() },
            })
        })
        .collect()
}

/// Builds (or brings up to date) the index of `catalog` in `out`.
pub fn build_index(
    catalog: &Path,
    out: &Path,
    options: &IndexOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<IndexReport> {
    let start = Instant::now();
    let extractor = options
        .extractor
        .build()
        .map_err(|e| IndexerError::Other(e.to_string()))?;
    std::fs::create_dir_all(out).map_err(|e| IndexerError::io(out, e))?;
    let probe = out.join(".write-test");
    std::fs::write(&probe, b"").map_err(|e| IndexerError::io(out, e))?;
    let _ = std::fs::remove_file(&probe);
    let options = &IndexOptions {
        framing: options
            .framing
            .with_templates(options.template_size.unwrap_or(extractor.template_side())),
        ..options.clone()
    };

    let mut records = read_catalog(catalog)?;
    if let Some(shard) = options.shard {
        records.retain(|r| shard.contains(&r.meta.id));
    }
    records.sort_by(|a, b| a.meta.id.cmp(&b.meta.id));
    let mut manifest = Manifest {
        version: MANIFEST_VERSION,
        indexer_version: env!("CARGO_PKG_VERSION").into(),
        renderer: RENDERER_VERSION.into(),
        extractor: extractor.name().into(),
        extractor_signature: extractor.signature(),
        extractor_spec: options.extractor.clone(),
        framing: options.framing,
        ann: options.ann,
        shard: options.shard.map(|s| [s.index, s.count]),
        assets: BTreeMap::new(),
        global_dim: extractor.global_dim(),
        grid_shape: extractor.grid_shape(),
        triangle_budget: options.triangle_budget,
        graph_files: BTreeMap::new(),
    };
    // An unreadable old manifest (another version) only means nothing can be reused.
    let previous = Manifest::read(out).unwrap_or_else(|e| {
        tracing::warn!(error = %e, "previous index manifest unreadable; rebuilding everything");
        None
    });
    let features_path = out.join(features_file(extractor.name()));
    let reusable = previous
        .as_ref()
        .filter(|p| !options.force && p.settings_key() == manifest.settings_key() && features_path.is_file());
    let wanted: BTreeMap<String, String> = records
        .iter()
        .map(|r| (r.meta.id.clone(), r.content_hash.clone()))
        .collect();
    if let Some(p) = reusable
        && p.assets == wanted
        && p.ann == options.ann
        && (wanted.is_empty()
            || ((options.ann.backend.files(HNSW_BASENAME).iter()).all(|f| out.join(f).is_file())
                && p.check_graph_files(out).is_ok()))
        && out.join(VOXELS_FILE).is_file()
    {
        checkpoint::discard(out)?;
        // What ingestion measured besides the content (the symmetry it inferred) may have changed
        // without the content: the index's copy of the records follows without a render.
        if read_catalog(out).ok().as_ref() != Some(&records) {
            write_assets(out, &records)?;
        }
        return Ok(IndexReport {
            indexed: wanted.len(),
            reused: wanted.len(),
            up_to_date: true,
            total_s: start.elapsed().as_secs_f64(),
            ..Default::default()
        });
    }
    let mut report = IndexReport::default();
    // Unchanged assets: their rows are copied from the previous store at the write.
    let kept = match reusable {
        Some(p) => unchanged_assets(p, &features_path, &wanted)?,
        None => BTreeSet::new(),
    };
    // Assets a killed build had finished (same settings, same content): their rows, not a render.
    // Rows rendered now wait in the checkpoint too, not in memory.
    let mut checkpoint = Checkpoint::open(out, &manifest.settings_key())?;
    let mut fresh: BTreeSet<String> = checkpoint.finished(&wanted);
    fresh.retain(|id| !kept.contains(id));
    report.resumed = fresh.len();
    let todo: Vec<&AssetRecord> = records
        .iter()
        .filter(|r| !kept.contains(&r.meta.id) && !fresh.contains(&r.meta.id))
        .collect();
    let views = all_views();
    if !todo.is_empty() {
        let ctx = GpuContext::new().map_err(|e| IndexerError::Other(e.to_string()))?;
        let mut renderer = Renderer::new(&ctx);
        renderer.settings.background = [0.0, 0.0, 0.0];
        // Render on one thread while the features of the previous pass are computed on the others.
        let (tx, rx) = mpsc::sync_channel::<RenderedPass>(1);
        let mut done = 0;
        std::thread::scope(|scope| -> Result<()> {
            let renderer = &mut renderer;
            let (ctx, views, todo) = (&ctx, &views, &todo);
            scope.spawn(move || render_passes(ctx, renderer, catalog, todo, options, views, &tx));
            extract_passes(
                extractor.as_ref(),
                views,
                &options.framing,
                rx,
                |report, id, rows| {
                    match rows {
                        Ok(rows) => {
                            checkpoint.add(&id, wanted.get(&id).map_or("", String::as_str), rows)?;
                            fresh.insert(id);
                        }
                        Err(reason) => report.failures.push(IndexFailure { asset: id, reason }),
                    }
                    done += 1;
                    progress(done, todo.len());
                    Ok(())
                },
                &mut report,
            )
        })?;
    }
    report.rendered = fresh.len() - report.resumed;
    report.reused = kept.len();

    let t = Instant::now();
    let (indexed_records, retrieval) =
        write_store(&features_path, &records, &kept, &fresh, &mut checkpoint, &mut manifest)?;
    let previous_voxels = read_voxels(out).unwrap_or_default();
    let voxels = voxel_rows(catalog, &indexed_records, &previous_voxels);
    write_index_files(out, &manifest, &indexed_records, &retrieval, &voxels, options)?;
    checkpoint.remove()?;
    report.write_s = t.elapsed().as_secs_f64();
    report.indexed = indexed_records.len();
    report.total_s = start.elapsed().as_secs_f64();
    Ok(report)
}

/// Writes the new feature store at `path`, asset by asset in id order: the `kept` assets' rows
/// from the old store there (read as the new one is written beside it), the `fresh` ones' from the
/// checkpoint's parts. Returns the records indexed (also entered in the manifest) and the
/// retrieval vectors.
fn write_store(
    path: &Path,
    records: &[AssetRecord],
    kept: &BTreeSet<String>,
    fresh: &BTreeSet<String>,
    checkpoint: &mut Checkpoint,
    manifest: &mut Manifest,
) -> Result<(Vec<AssetRecord>, Vec<Vec<f32>>)> {
    let mut previous_store = match kept.is_empty() {
        true => None,
        false => Some(SortedStoreReader::open(path)?),
    };
    let mut store = FeatureStoreWriter::create(path)?;
    let mut indexed_records = Vec::new();
    for rec in records {
        let id = rec.meta.id.as_str();
        let rows = match &mut previous_store {
            Some(previous) if kept.contains(id) => previous.take(id)?,
            _ if fresh.contains(id) => checkpoint.take(id)?,
            _ => continue,
        };
        manifest.assets.insert(rec.meta.id.clone(), rec.content_hash.clone());
        store.push_asset(rows)?;
        indexed_records.push(rec.clone());
    }
    Ok((indexed_records, store.finish()?))
}

/// The assets of the previous feature store (`previous` its manifest) that are unchanged in
/// `wanted` (asset id → content hash).
fn unchanged_assets(
    previous: &Manifest,
    features_path: &Path,
    wanted: &BTreeMap<String, String>,
) -> Result<BTreeSet<String>> {
    let mut ids = store_asset_ids(features_path)?;
    ids.retain(|id| previous.assets.get(id).is_some_and(|h| wanted.get(id) == Some(h)));
    Ok(ids)
}

/// The index's copy of the catalog's records.
fn write_assets(out: &Path, records: &[AssetRecord]) -> Result<()> {
    let assets = assets_to_batch(records).map_err(|source| IndexerError::Arrow {
        path: out.join(ASSETS_FILE),
        source,
    })?;
    write_parquet(&out.join(ASSETS_FILE), &[assets], assets_schema())
}

/// Writes what goes beside the feature store (written first, asset by asset): voxel proxies,
/// views, assets, the HNSW graph over `retrieval` (the store's retrieval vectors in store order)
/// and, last so that a crash leaves the old one, the manifest.
pub(super) fn write_index_files(
    out: &Path,
    manifest: &Manifest,
    records: &[AssetRecord],
    retrieval: &[Vec<f32>],
    voxels: &[VoxelRow],
    options: &IndexOptions,
) -> Result<()> {
    write_voxels(out, voxels)?;
    write_parquet(
        &out.join(VIEWS_FILE),
        &[views_batch(&all_views(), &manifest.framing)?],
        views_schema(),
    )?;
    write_assets(out, records)?;
    // A graph another backend left behind (the index was rebuilt with another one) goes.
    for other in AnnBackend::ALL.iter().filter(|&&b| b != options.ann.backend) {
        for file in other.files(HNSW_BASENAME) {
            let path = out.join(file);
            if path.is_file() {
                std::fs::remove_file(&path).map_err(|e| IndexerError::io(&path, e))?;
            }
        }
    }
    // An empty shard has no graph; readers of an empty index search nothing.
    let mut manifest = manifest.clone();
    manifest.graph_files.clear();
    if !retrieval.is_empty() {
        let vectors = FlatVectors::from_rows(retrieval);
        (options.ann.backend.build(&vectors, options.ann)?).save(out, HNSW_BASENAME)?;
        for file in options.ann.backend.files(HNSW_BASENAME) {
            let hash = file_hash(&out.join(&file))?;
            manifest.graph_files.insert(file, hash);
        }
    }
    manifest.write(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn framing(size: u32, templates: u32) -> Framing {
        Framing {
            size_px: size,
            ..Framing::default()
        }
        .with_templates(templates)
    }

    #[test]
    fn views_are_cut_into_even_passes_of_one_size_within_the_pass_pixels() {
        let views = all_views();
        let cut = |f: Framing, views: &[View]| passes(views, &f).iter().map(Range::len).collect::<Vec<_>>();
        // 224² everywhere: 8 views a pass, never mixing the 20 retrieval views with templates.
        let mut all_224 = vec![7, 7, 6];
        all_224.extend([8; 20].into_iter().chain([2]));
        assert_eq!(cut(framing(224, 224), &views), all_224);
        // 128² templates: 24 fit the pixels of a pass, so seven passes, as even as the count allows.
        assert_eq!(cut(framing(224, 128), &views), [7, 7, 6, 24, 24, 24, 24, 24, 24, 18]);
        assert_eq!(cut(framing(224, 128), &views[..5]), [5]);
        assert_eq!(cut(framing(224, 128), &[]), [0], "no views is still one (empty) pass");
        let ranges = passes(&views, &framing(224, 128));
        assert_eq!(ranges.first().map(|r| r.start), Some(0));
        assert_eq!(ranges.last().map(|r| r.end), Some(182));
        assert!(
            ranges.windows(2).all(|w| w[0].end == w[1].start),
            "the passes tile the views"
        );
        assert!(
            ranges
                .iter()
                .all(|r| views[r.clone()].iter().all(|v| v.set == views[r.start].set)),
            "one view set (one image size) a pass"
        );
    }
}
