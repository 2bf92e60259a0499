//! The dataset on a tiny file system (a 2 MiB tmpfs, mounted by the test; CI runs as root): jobs
//! that do not fit fail with the file system's reason ("No space left on device", not an asset
//! library error), no half-written scene is counted as done, and once space is given back the
//! dataset compacts and `dataset verify` passes on what was committed.

mod common;

use std::path::Path;
use std::process::Command;

use common::*;

struct Mount(std::path::PathBuf);

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn mount_tmpfs(dir: &Path, size: &str, remount: bool) -> bool {
    let opts = if remount {
        format!("remount,size={size}")
    } else {
        format!("size={size}")
    };
    Command::new("mount")
        .args(["-t", "tmpfs", "-o", &opts, "tmpfs"])
        .arg(dir)
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn a_full_disk_fails_jobs_cleanly_and_loses_nothing_committed() {
    let tmp = tempfile::tempdir().unwrap();
    let dataset = tmp.path().join("dataset");
    std::fs::create_dir_all(&dataset).unwrap();
    assert!(
        mount_tmpfs(&dataset, "2m", false),
        "mounting a tmpfs needs root (CI runs as root); run this test as root"
    );
    let _mount = Mount(dataset.clone());
    let out = run_command(&dataset)
        .args(["--count", "6", "--prompt", "a living room"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "6 scenes do not fit in 2 MiB:\n{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    assert!(
        !stderr.contains("asset library:"),
        "a full disk is not a library error:\n{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let done = finished_scenes(&dataset);
    assert!(!done.is_empty() && done.len() < 6, "{} scenes fit", done.len());
    // No folder of a failed attempt is left in the scenes folder, hidden or not.
    let leftovers: Vec<String> = std::fs::read_dir(dataset.join("scenes"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| !done.contains(n))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // Space is given back; what was committed compacts and verifies.
    assert!(mount_tmpfs(&dataset, "64m", true), "remount bigger");
    assert_eq!(compact_verify_and_read(&dataset, &done), done);
}
