//! Plain RGB guides through the binary, as a user runs it: `reconstruct --image` with perception
//! models from `imaginarium.toml`, and `generate --guide-source http-images` against an
//! OpenAI-compatible image server on 127.0.0.1 — both write the usual scene folder. The models are
//! small ONNX files in the real export layouts that have memorised one procedural guide, and the
//! server answers that guide's picture, so both must give back the layout the guide's own files give.

mod common;

use std::path::Path;
use std::process::Command;

use imaginarium_tests::http_server::{json, serve};

fn layout(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("layout.json")).unwrap()).unwrap()
}

/// (category, asset, translation in mm) of every object, sorted.
fn placed(layout: &serde_json::Value) -> Vec<(String, String, [i64; 3])> {
    let mut v: Vec<_> = layout["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let t = &o["translation"];
            let mm = |i: usize| (t[i].as_f64().unwrap() * 1000.0).round() as i64;
            (
                o["category"].as_str().unwrap().to_owned(),
                o["asset_id"].as_str().unwrap().to_owned(),
                [mm(0), mm(1), mm(2)],
            )
        })
        .collect();
    v.sort();
    v
}

/// The binary in `dir` on the test catalog and index.
fn imaginarium(dir: &Path, catalog: &Path, index: &Path, args: &[&str]) -> std::process::Output {
    Command::new(common::exe())
        .args(args)
        .arg("--catalog")
        .arg(catalog)
        .arg("--index")
        .arg(index)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn make_model(args: &[&Path]) {
    let script = common::repo().join("tests/fixtures/onnx/make_perception_models.py");
    let out = Command::new("python3").arg(script).args(args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Writes models that have memorised the guide in `guide` into `dir` (`depth.onnx`, its relative
/// twin `depth-relative.onnx`, `seg.onnx`)
/// and returns the guide camera's vertical field of view in degrees.
fn memorise(guide: &Path, dir: &Path) -> f64 {
    make_model(&[
        Path::new("depth-memorised"),
        &guide.join("guide_depth.png"),
        &dir.join("depth.onnx"),
    ]);
    make_model(&[
        Path::new("depth-memorised-relative"),
        &guide.join("guide_depth.png"),
        &dir.join("depth-relative.onnx"),
    ]);
    make_model(&[
        Path::new("yolo-seg-memorised"),
        &guide.join("guide_instances.png"),
        &guide.join("guide_labels.json"),
        &dir.join("seg.onnx"),
    ]);
    let labels: serde_json::Value =
        serde_json::from_slice(&std::fs::read(guide.join("guide_labels.json")).unwrap()).unwrap();
    let fy = labels["intrinsics"]["fy"].as_f64().unwrap();
    (2.0 * (128.0 / fy).atan()).to_degrees()
}

/// `imaginarium.toml` for the memorising models and the image server at `url`.
fn config(url: &str, fov: f64) -> String {
    format!(
        r#"[guide.http-images]
base_url = "{url}"
model = "test-painter"
sizes = [256]

[perception.depth]
backend = "onnx"
model = "depth.onnx"
input_size = [256, 256]
max_batch = 4
batch_wait_ms = 100

[perception.segmentation]
backend = "onnx"
model = "seg.onnx"
input_size = 256

[perception]
min_mask_pixels = 1

[perception.camera]
fov_deg = {fov}

[perception.profiles.relative.depth]
backend = "onnx"
model = "depth-relative.onnx"
input_size = [256, 256]
output_kind = "relative"
"#
    )
}

/// Every object of `reference` but at most one is in `got` (by id, same asset), and their median
/// offset is under 15 cm: what a relative answer made metric from the scene must give.
fn lies_near(got: &serde_json::Value, reference: &serde_json::Value, what: &str) {
    let objects = |l: &serde_json::Value| l["objects"].as_array().unwrap().clone();
    let reference = objects(reference);
    let mut offsets: Vec<f64> = objects(got)
        .iter()
        .filter_map(|o| {
            let e = reference.iter().find(|e| e["id"] == o["id"])?;
            assert_eq!(o["asset_id"], e["asset_id"], "{what}");
            let d = |i: usize| o["translation"][i].as_f64().unwrap() - e["translation"][i].as_f64().unwrap();
            Some((d(0).powi(2) + d(1).powi(2) + d(2).powi(2)).sqrt())
        })
        .collect();
    assert!(
        offsets.len() + 1 >= reference.len(),
        "{what}: objects lost: {offsets:?}"
    );
    offsets.sort_by(f64::total_cmp);
    assert!(offsets[offsets.len() / 2] < 0.15, "{what}: {offsets:?}");
    assert!(
        got["provenance"]["violations"]
            .as_array()
            .unwrap()
            .iter()
            .any(|v| v.as_str().unwrap().contains("relative depth made metric")),
        "{what}: {}",
        got["provenance"]["violations"]
    );
}

/// A relative depth model picked by a job's `options.perception`, and a relative answer written
/// by `perturb --relative-depth` and read by `reconstruct --relative-depth`, land near the layouts
/// of the default models (`from_picture`, same segmenter) and of the guide's own files
/// (`from_files`, same masks); a procedural job asking for a profile fails for good, saying why.
fn relative_depth_by_profile_and_by_file(
    dir: &Path,
    catalog: &Path,
    index: &Path,
    from_picture: &serde_json::Value,
    from_files: &serde_json::Value,
) {
    let mut by_profile = common::generate_job("relative-profile", "unused", 3);
    by_profile.spec = imaginarium_shared::job::JobSpec::Generate {
        prompt: None,
        guide_image: Some("room.png".into()),
    };
    by_profile.options.perception = Some("relative".into());
    std::fs::write(dir.join("profile.jsonl"), serde_json::to_string(&by_profile).unwrap()).unwrap();
    let args = [
        "run",
        "--jsonl",
        "profile.jsonl",
        "--dataset",
        "dataset-profile",
        "--input-root",
        ".",
    ];
    common::succeeded(args, imaginarium(dir, catalog, index, &args));
    let picked = layout(&dir.join("dataset-profile/scenes/relative-profile"));
    assert_eq!(picked["provenance"]["backends"]["profile"], "relative");
    assert!(
        picked["provenance"]["backends"]["depth"]
            .as_str()
            .unwrap()
            .starts_with("onnx depth-relative.onnx blake3:")
    );
    lies_near(&picked, from_picture, "options.perception = relative");

    // `run --perception-profile` asks it of every job it makes: refused for composed guides.
    let out = imaginarium(
        dir,
        catalog,
        index,
        &[
            "run",
            "--prompt",
            "a bedroom",
            "--count",
            "1",
            "--perception-profile",
            "relative",
            "--dataset",
            "dataset-composed",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("profiles apply to image and http-images guides"),
        "{err}"
    );

    let perturbed = Command::new(common::exe())
        .args([
            "perturb",
            "procedural",
            "--out",
            "relative-guide",
            "--level",
            "exact",
            "--relative-depth",
        ])
        .current_dir(dir)
        .output()
        .unwrap();
    let said = common::succeeded(["perturb"], perturbed);
    assert!(said.contains("relative answer"), "{said}");
    let rel = |f: &str| format!("relative-guide/{f}");
    let args = [
        "reconstruct",
        "--image",
        &rel("guide.png"),
        "--depth",
        &rel("guide_inverse_depth.png"),
        "--relative-depth",
        "--instances",
        &rel("guide_instances.png"),
        "--labels",
        &rel("guide_labels.json"),
        "--seed",
        "3",
        "--out",
        "from_relative_file",
    ];
    common::succeeded(args, imaginarium(dir, catalog, index, &args));
    let from_file = layout(&dir.join("from_relative_file"));
    assert_eq!(from_file["provenance"]["backends"]["depth"], "files (relative)");
    lies_near(&from_file, from_files, "reconstruct --relative-depth");
}

/// Image jobs run three at once (`run --concurrency 3`) through the batched depth model: each
/// layout is the one the picture gives alone.
fn image_jobs_at_once_through_a_batched_model(
    dir: &Path,
    catalog: &Path,
    index: &Path,
    expected: &[(String, String, [i64; 3])],
) {
    let jobs: Vec<String> = (0..3)
        .map(|k| {
            let mut job = common::generate_job(&format!("at-once-{k}"), "unused", 3);
            job.spec = imaginarium_shared::job::JobSpec::Generate {
                prompt: None,
                guide_image: Some("room.png".into()),
            };
            serde_json::to_string(&job).unwrap()
        })
        .collect();
    std::fs::write(dir.join("at-once.jsonl"), jobs.join("\n")).unwrap();
    let args = [
        "run",
        "--jsonl",
        "at-once.jsonl",
        "--dataset",
        "dataset-at-once",
        "--input-root",
        ".",
        "--concurrency",
        "3",
    ];
    let said = common::succeeded(args, imaginarium(dir, catalog, index, &args));
    assert!(said.contains("3 jobs done, 0 failed"), "{said}");
    for k in 0..3 {
        let got = layout(&dir.join(format!("dataset-at-once/scenes/at-once-{k}")));
        assert_eq!(placed(&got), expected, "job {k}");
    }
}

/// Queue jobs choose among the worker's guide sources: the default (procedural) and the image
/// server, which the job names in its options; returns the job that asked for the server.
fn queue_jobs_choose_their_guide_source(
    dir: &Path,
    catalog: &Path,
    index: &Path,
    prompt: &str,
    drawn: &serde_json::Value,
) -> imaginarium_shared::job::Job {
    let mut drawn_job = common::generate_job("drawn-by-server", prompt, 3);
    drawn_job.options.size = Some(256);
    drawn_job.options.guide = Some(imaginarium_shared::job::PromptGuide::HttpImages);
    let mut composed_job = common::generate_job("composed", prompt, 3);
    composed_job.options.size = Some(256);
    let jobs = [&drawn_job, &composed_job]
        .map(|j| serde_json::to_string(j).unwrap())
        .join("\n");
    std::fs::write(dir.join("jobs.jsonl"), jobs).unwrap();
    let args = ["run", "--jsonl", "jobs.jsonl", "--dataset", "dataset"];
    common::succeeded(args, imaginarium(dir, catalog, index, &args));
    let from_queue = layout(&dir.join("dataset/scenes/drawn-by-server"));
    assert!(
        from_queue["provenance"]["backends"]["guide"]
            .as_str()
            .unwrap()
            .starts_with("http-images")
    );
    assert_eq!(placed(&from_queue), placed(drawn));
    let composed = layout(&dir.join("dataset/scenes/composed"));
    assert_eq!(composed["provenance"]["backends"]["guide"], "procedural");

    drawn_job
}

#[test]
fn rgb_guides_reconstruct_through_configured_models_and_an_image_server() {
    let (catalog, index) = common::fixture();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let run = |args: &[&str]| common::succeeded(args, imaginarium(dir, &catalog, &index, args));
    let prompt = "a bedroom with a bed and a nightstand";
    run(&[
        "generate",
        "--prompt",
        prompt,
        "--seed",
        "3",
        "--size",
        "256",
        "--out",
        "procedural",
    ]);
    let guide = dir.join("procedural");
    let fov = memorise(&guide, dir);
    // The picture the image server will draw: the procedural guide's.
    use base64::Engine as _;
    let picture = base64::engine::general_purpose::STANDARD.encode(std::fs::read(guide.join("guide.png")).unwrap());
    let server = serve(vec![json(200, serde_json::json!({"data": [{"b64_json": picture}]}))]);
    // imaginarium.toml in the working folder: read without being named.
    std::fs::write(dir.join("imaginarium.toml"), config(&server.url, fov)).unwrap();
    // The reference: the guide's own files (depth in whole millimetres, as the models learnt it).
    let g = |f: &str| guide.join(f).to_string_lossy().into_owned();
    let (image, depth, ids, labels_file) = (
        g("guide.png"),
        g("guide_depth.png"),
        g("guide_instances.png"),
        g("guide_labels.json"),
    );
    run(&[
        "reconstruct",
        "--image",
        &image,
        "--depth",
        &depth,
        "--instances",
        &ids,
        "--labels",
        &labels_file,
        "--seed",
        "3",
        "--out",
        "from_files",
    ]);
    let from_files = layout(&dir.join("from_files"));
    let expected = placed(&from_files);
    assert!(expected.len() >= 3, "{expected:?}");

    // The picture alone.
    std::fs::copy(guide.join("guide.png"), dir.join("room.png")).unwrap();
    let said = run(&[
        "reconstruct",
        "--image",
        "room.png",
        "--seed",
        "3",
        "--out",
        "from_picture",
    ]);
    assert!(said.contains("objects → from_picture"), "{said}");
    let from_picture = layout(&dir.join("from_picture"));
    assert!(dir.join("from_picture/scene.glb").is_file() && dir.join("from_picture/compare.png").is_file());
    assert!(
        from_picture["provenance"]["backends"]["depth"]
            .as_str()
            .unwrap()
            .starts_with("onnx depth.onnx blake3:")
    );

    // A prompt drawn by the image server.
    let said = run(&[
        "generate",
        "--guide-source",
        "http-images",
        "--prompt",
        prompt,
        "--seed",
        "3",
        "--size",
        "256",
        "--out",
        "drawn",
    ]);
    assert!(said.contains("objects from"), "{said}");
    let drawn = layout(&dir.join("drawn"));
    assert!(!dir.join("drawn/truth_layout.json").exists());
    assert_eq!(
        drawn["provenance"]["backends"]["guide"],
        format!("http-images test-painter at {}", server.url)
    );
    // Each perception stage and the drawing are timed (and so in the worker's metrics).
    let timings = &drawn["provenance"]["stage_timings_ms"];
    for stage in ["guide", "perception_depth", "perception_segmentation", "analysis"] {
        assert!(timings[stage].as_f64().is_some_and(|ms| ms > 0.0), "{stage}: {timings}");
    }
    let request = server.requests()[0].clone();
    let body: serde_json::Value = serde_json::from_str(&request.body).unwrap();
    assert_eq!(
        (body["prompt"].as_str(), body["size"].as_str()),
        (Some(prompt), Some("256x256"))
    );

    for got in [placed(&from_picture), placed(&drawn)] {
        assert_eq!(got.len(), expected.len(), "{got:?} vs {expected:?}");
        for (g, e) in got.iter().zip(&expected) {
            assert_eq!((&g.0, &g.1), (&e.0, &e.1));
            assert_eq!(g.2, e.2, "{g:?} vs {e:?}");
        }
    }

    image_jobs_at_once_through_a_batched_model(dir, &catalog, &index, &expected);
    let drawn_job = queue_jobs_choose_their_guide_source(dir, &catalog, &index, prompt, &drawn);
    relative_depth_by_profile_and_by_file(dir, &catalog, &index, &from_picture, &from_files);

    // Without the models, the same picture is refused with what to configure.
    std::fs::remove_file(dir.join("imaginarium.toml")).unwrap();
    let out = imaginarium(
        dir,
        &catalog,
        &index,
        &["reconstruct", "--image", "room.png", "--out", "nothing", "--fov", "60"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("[perception.depth]"), "{err}");
    // And a job asking for an image server this worker has none of fails for good, saying why.
    let mut lost = drawn_job.clone();
    lost.job_id = "no-server".into();
    std::fs::write(dir.join("lost.jsonl"), serde_json::to_string(&lost).unwrap()).unwrap();
    let out = imaginarium(
        dir,
        &catalog,
        &index,
        &["run", "--jsonl", "lost.jsonl", "--dataset", "dataset2"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("[guide.http-images]"), "{err}");
    assert!(err.contains("after 1 attempts"), "permanent, not retried: {err}");
}
