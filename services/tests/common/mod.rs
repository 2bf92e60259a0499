//! Helpers for the cluster tests: the `imaginarium` binary as separate worker / API processes
//! against the real broker on 127.0.0.1:5672, a small catalog and index built once, and a tiny
//! HTTP client.
#![allow(dead_code)]

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use imaginarium_shared::job::{JOB_SCHEMA_VERSION, Job, JobSpec};

pub const BROKER: &str = "amqp://guest:guest@127.0.0.1:5672/%2f";

pub fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_imaginarium")
}

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

static FIXTURE: Mutex<()> = Mutex::new(());

/// A catalog of the built-in library and its index at 64 px, in the target folder; later calls
/// find them up to date (the index is incremental), so the cost is paid once.
pub fn fixture() -> (PathBuf, PathBuf) {
    let _guard = FIXTURE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cluster-fixture");
    let (catalog, index) = (dir.join("catalog"), dir.join("index"));
    if !catalog.join("assets.parquet").is_file() {
        let ok = Command::new(exe())
            .arg("ingest")
            .arg(repo().join("assets/builtin"))
            .arg("--out")
            .arg(&catalog)
            .status()
            .unwrap()
            .success();
        assert!(ok, "ingest of the built-in library");
    }
    let ok = Command::new(exe())
        .arg("index")
        .arg(&catalog)
        .arg("--out")
        .arg(&index)
        .args(["--size", "64"])
        .stdout(Stdio::null())
        .status()
        .unwrap()
        .success();
    assert!(ok, "index of the built-in library");
    (catalog, index)
}

/// Stdout of a run that must have succeeded; otherwise the test fails with what it printed.
pub fn succeeded(what: impl std::fmt::Debug, out: std::process::Output) -> String {
    assert!(
        out.status.success(),
        "{what:?}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn unique_prefix(name: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    format!("imaginarium-test-{name}-{}-{nanos}", std::process::id())
}

pub fn generate_job(id: &str, prompt: &str, seed: u64) -> Job {
    let options = imaginarium_shared::job::JobOptions {
        size: Some(128),
        ..Default::default()
    };
    Job {
        version: JOB_SCHEMA_VERSION,
        job_id: id.into(),
        spec: JobSpec::Generate {
            prompt: Some(prompt.into()),
            guide_image: None,
        },
        seed,
        options,
        output: "scenes".into(),
    }
}

/// A child process that is killed when dropped, so a failing test leaves no worker or API behind.
pub struct Process(Option<Child>);

impl Process {
    pub fn new(child: Child) -> Process {
        Process(Some(child))
    }

    pub fn id(&self) -> u32 {
        self.0.as_ref().map_or(0, Child::id)
    }

    /// SIGKILL, then reap.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.kill();
    }
}

/// `imaginarium run` writing into `dataset` with the shared built-in catalog and index; the
/// caller adds what to run (`--jsonl`, `--count`, …) and how.
pub fn run_command(dataset: &Path) -> Command {
    let (catalog, index) = fixture();
    let mut command = Command::new(exe());
    command
        .arg("run")
        .arg("--dataset")
        .arg(dataset)
        .arg("--catalog")
        .arg(catalog)
        .arg("--index")
        .arg(index)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir());
    command
}

/// A worker process; its stderr goes to `log`.
pub fn spawn_worker(prefix: &str, dataset: &Path, log: &Path, extra: &[&str]) -> Process {
    let (catalog, index) = fixture();
    Command::new(exe())
        .arg("worker")
        .args(["--amqp", BROKER, "--queue-prefix", prefix, "--backoff-ms", "100"])
        .arg("--dataset")
        .arg(dataset)
        .arg("--catalog")
        .arg(&catalog)
        .arg("--index")
        .arg(&index)
        .args(extra)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .map(Process::new)
        .unwrap()
}

/// The job API with `token`, reading inputs from `input_root` (if any), appending its log to
/// `log`; returned once `/healthz` says it reached the broker.
pub fn start_api(
    port: u16,
    prefix: &str,
    token: &str,
    state: &Path,
    dataset: &Path,
    input_root: Option<&Path>,
    log: &Path,
) -> Process {
    let mut cmd = Command::new(exe());
    cmd.args(["api", "--listen", &format!("127.0.0.1:{port}"), "--amqp", BROKER])
        .args(["--queue-prefix", prefix])
        .arg("--state")
        .arg(state)
        .arg("--dataset")
        .arg(dataset);
    if let Some(root) = input_root {
        cmd.arg("--input-root").arg(root);
    }
    let child = cmd
        .env("IMAGINARIUM_API_TOKEN", token)
        .stdout(Stdio::null())
        .stderr(std::fs::OpenOptions::new().create(true).append(true).open(log).unwrap())
        .spawn()
        .map(Process::new)
        .unwrap();
    wait_for(60, "the API to be healthy", || {
        matches!(http(port, "GET", "/healthz", None, None), Some((200, _)))
    });
    child
}

/// SIGTERM, then wait; the exit status.
pub fn terminate(mut process: Process) -> std::process::ExitStatus {
    let mut child = process.0.take().expect("a running process");
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("process {} did not stop within 60 s of SIGTERM", child.id());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Polls `done` every 50 ms until it holds, failing with `what` after `secs`.
pub fn wait_for(secs: u64, what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while !done() {
        assert!(Instant::now() < deadline, "timed out after {secs} s waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// One HTTP/1.1 request; (status, body). `None` when nothing listens yet.
pub fn http(port: u16, method: &str, path: &str, token: Option<&str>, body: Option<&str>) -> Option<(u16, String)> {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(30))).ok()?;
    let body = body.unwrap_or("");
    let auth = token
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    let request = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(request.as_bytes()).ok()?;
    let mut response = String::new();
    stream.read_to_string(&mut response).ok()?;
    let status = response.split(' ').nth(1)?.parse().ok()?;
    let body = response
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    Some((status, body))
}

/// Scene folders finished under `dataset/scenes`.
pub fn finished_scenes(dataset: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dataset.join("scenes"))
        .map(|it| {
            it.flatten()
                // Hidden folders are attempts in flight or killed (one killed just before its
                // rename holds a complete layout.json); only the renamed folder is the scene.
                .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
                .filter(|e| e.path().join("layout.json").is_file())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// `imaginarium dataset compact` then `verify --jobs`, both must succeed; pyarrow then reads the
/// tables and returns the scene ids.
pub fn compact_verify_and_read(dataset: &Path, job_ids: &[String]) -> Vec<String> {
    let ids = dataset.join("expected-jobs.txt");
    std::fs::write(&ids, job_ids.join("\n")).unwrap();
    for args in [vec!["dataset", "compact"], vec!["dataset", "verify"]] {
        let mut cmd = Command::new(exe());
        cmd.args(&args).arg(dataset);
        if args[1] == "verify" {
            cmd.arg("--jobs").arg(&ids);
        }
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let script = format!(
        "import pyarrow.parquet as pq\nt = pq.read_table('{}/scenes.parquet')\nprint(','.join(sorted(t.column('job_id').to_pylist())))",
        dataset.display()
    );
    let out = Command::new("python3").args(["-c", &script]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout)
        .trim()
        .split(',')
        .map(str::to_owned)
        .collect()
}
