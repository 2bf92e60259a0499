//! `imaginarium view` in a real browser: headless Chromium (Debian's `chromium`) loads the page for
//! a dataset made by `run`, the 3D view draws something that is not the background, and the object
//! list is the scene's `layout.json`, also for a scene whose meshes are references to the catalog
//! (`--meshes external`); the server answers 404 for unknown scenes and files and for paths that
//! try to leave the dataset.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::{Process, exe, fixture, generate_job, http, run_command};
use serde_json::Value;

/// Chromium's path, or `None` where it is not installed (.ci/setup installs it).
fn chromium() -> Option<&'static str> {
    ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .find(|p| std::path::Path::new(p).is_file())
}

fn chromium_run(url: &str, extra: &[&str]) -> std::process::Output {
    Command::new(chromium().expect("chromium (.ci/setup installs Debian's chromium)"))
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-dev-shm-usage",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--window-size=1400,900",
            "--virtual-time-budget=30000",
            "--run-all-compositor-stages-before-draw",
        ])
        .args(extra)
        .arg(url)
        .env("HOME", std::env::temp_dir())
        .output()
        .unwrap()
}

/// The page's DOM after its scripts ran. Under a full test run on two cores the page's modules
/// have been seen not to have run at all within the virtual-time budget (the view still in its
/// initial "empty" state, no error; on the first page and, on a new machine, on a later one):
/// one more try then. A page that fails ("error") or loads wrong fails at once.
fn dump_dom(url: &str) -> std::process::Output {
    let out = chromium_run(url, &["--dump-dom"]);
    if String::from_utf8_lossy(&out.stdout).contains("data-state=\"empty\"") {
        eprintln!("the 3D view of {url} had not started; trying once more");
        return chromium_run(url, &["--dump-dom"]);
    }
    out
}

#[test]
fn the_viewer_shows_a_dataset_in_a_real_browser() {
    let tmp = tempfile::tempdir().unwrap();
    let dataset = tmp.path().join("dataset");
    let (catalog, _) = fixture();
    let jobs = tmp.path().join("jobs.jsonl");
    let mut job = generate_job(
        "view-0",
        "a living room with a sofa, a coffee table and a vase on it",
        3,
    );
    job.options.size = Some(256);
    let run = |job: &imaginarium_shared::job::Job, meshes: &str| {
        std::fs::write(&jobs, serde_json::to_string(job).unwrap()).unwrap();
        let ok = run_command(&dataset)
            .arg("--jsonl")
            .arg(&jobs)
            .args(["--meshes", meshes])
            .status()
            .unwrap();
        assert!(ok.success());
    };
    run(&job, "embedded");
    let mut external = generate_job("view-ext", "a bedroom with a bed and a nightstand", 5);
    external.options.size = Some(256);
    run(&external, "external");

    let mut child = Command::new(exe())
        .arg("view")
        .arg(&dataset)
        .args(["--listen", "127.0.0.1:0"])
        .arg("--catalog")
        .arg(&catalog)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let _server = Process::new(child);
    let mut line = String::new();
    BufReader::new(stderr).read_line(&mut line).unwrap();
    let base = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in: {line}"))
        .trim_end_matches('/')
        .to_owned();
    let port: u16 = base.rsplit(':').next().unwrap().parse().unwrap();
    let get = |path: &str| http(port, "GET", path, None, None).unwrap_or_else(|| panic!("GET {path}: no answer"));

    let (status, body) = get("/api/scenes");
    assert_eq!(status, 200, "{body}");
    let scenes: Value = serde_json::from_str(&body).unwrap();
    let scene = &scenes[0];
    assert_eq!(scene["id"], "scenes/view-0");
    let layout: Value =
        serde_json::from_slice(&std::fs::read(dataset.join("scenes/view-0/layout.json")).unwrap()).unwrap();
    assert_eq!(scene["objects"], layout["objects"].as_array().unwrap().len());
    for (path, what) in [
        ("/scenes/scenes/nope/guide.png", "an unknown scene"),
        ("/scenes/scenes/view-0/job.json", "a file not on the list"),
        ("/scenes/scenes/view-0/../../../etc/passwd", "a path out of the dataset"),
        ("/scenes/..%2F..%2Fetc/passwd", "an encoded path out of the dataset"),
        ("/static/../Cargo.toml", "a path out of the static files"),
    ] {
        let (status, _) = get(path);
        assert_eq!(status, 404, "{what}: {path}");
    }
    let (status, body) = get("/scenes/scenes/view-0/layout.json");
    assert_eq!(status, 200);
    assert_eq!(serde_json::from_str::<Value>(&body).unwrap(), layout);

    // The page in Chromium: the DOM after the scripts ran.
    let url = format!("{base}/?scene=scenes/view-0");
    let out = dump_dom(&url);
    let dom = String::from_utf8_lossy(&out.stdout);
    assert!(
        dom.contains("data-state=\"ready\""),
        "the 3D view did not load:\n{dom}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dom.contains("data-nonblank=\"true\""), "the 3D view is blank:\n{dom}");
    assert!(
        dom.contains("data-camera=\"guide\""),
        "the 3D view starts from the guide camera:\n{dom}"
    );
    let mut listed: Vec<&str> = dom
        .split("data-object=\"")
        .skip(1)
        .filter_map(|rest| rest.split('"').next())
        .collect();
    listed.sort_unstable();
    let mut expected: Vec<&str> = layout["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["id"].as_str().unwrap())
        .collect();
    expected.sort_unstable();
    assert_eq!(listed, expected, "the object list is layout.json's");

    // The scene with external meshes: its buffers are served from the catalog, and it draws.
    let buffer = get_bytes(port, "/scenes/scenes/view-ext/buffers/1");
    assert!(
        buffer.starts_with(b"HTTP/1.1 200"),
        "{}",
        String::from_utf8_lossy(&buffer[..buffer.len().min(300)])
    );
    let body_at = buffer.windows(4).position(|w| w == b"\r\n\r\n").unwrap() + 4;
    assert_eq!(&buffer[body_at..body_at + 4], b"glTF", "a catalog GLB");
    let (status, _) = get("/scenes/scenes/view-ext/buffers/999");
    assert_eq!(status, 404, "a buffer the scene does not have");
    let out = dump_dom(&format!("{base}/?scene=scenes/view-ext"));
    let dom = String::from_utf8_lossy(&out.stdout);
    assert!(
        dom.contains("data-state=\"ready\"") && dom.contains("data-nonblank=\"true\""),
        "the 3D view of the external-mesh scene did not draw:\n{dom}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dom.contains("data-object=\"obj_"), "its object list:\n{dom}");

    // A screenshot of the page, not blank.
    let shot = tmp.path().join("viewer.png");
    let out = chromium_run(&url, &[&format!("--screenshot={}", shot.display())]);
    assert!(
        shot.is_file(),
        "no screenshot: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = image::open(&shot).unwrap().to_rgb8();
    let first = *img.get_pixel(0, 0);
    let differing = img.pixels().filter(|p| **p != first).count();
    assert!(
        differing > (img.width() * img.height() / 4) as usize,
        "screenshot looks blank"
    );
    if let Ok(keep) = std::env::var("IMAGINARIUM_VIEWER_SCREENSHOT") {
        std::fs::copy(&shot, keep).unwrap();
    }

    // The list is cached per scene while its files are unchanged: an edited layout shows.
    let mut edited = layout.clone();
    edited["objects"].as_array_mut().unwrap().pop();
    std::fs::write(
        dataset.join("scenes/view-0/layout.json"),
        serde_json::to_vec(&edited).unwrap(),
    )
    .unwrap();
    let (_, body) = get("/api/scenes");
    let scenes: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        scenes[0]["objects"],
        layout["objects"].as_array().unwrap().len() - 1,
        "{body}"
    );
}

/// The whole raw answer to a GET, bytes (a body need not be text).
fn get_bytes(port: u16, path: &str) -> Vec<u8> {
    use std::io::{Read, Write};
    let mut stream = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = Vec::new();
    stream.read_to_end(&mut out).unwrap();
    out
}
