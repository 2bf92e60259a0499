//! The steps that make a write survive a power loss: fsync a file's data before it is renamed into
//! place, and fsync the folder after, so the new name itself is on disk. Every output of the
//! project goes through these three functions, which also let a test see the order in which they
//! ran on its thread ([`record`]): that order is the durability contract, and a test can fail on it.

use std::cell::RefCell;
use std::fs::File;
use std::path::{Path, PathBuf};

/// One durable step, as [`record`] reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FsOp {
    SyncFile(PathBuf),
    SyncDir(PathBuf),
    Rename { from: PathBuf, to: PathBuf },
}

thread_local! {
    static TRACE: RefCell<Option<Vec<FsOp>>> = const { RefCell::new(None) };
}

fn note(op: impl FnOnce() -> FsOp) {
    TRACE.with(|t| {
        if let Some(trace) = t.borrow_mut().as_mut() {
            trace.push(op());
        }
    });
}

/// Runs `f` and returns, with its result, every durable step it took on this thread, in order.
pub fn record<R>(f: impl FnOnce() -> R) -> (R, Vec<FsOp>) {
    let outer = TRACE.with(|t| t.borrow_mut().replace(Vec::new()));
    let result = f();
    let trace = TRACE
        .with(|t| std::mem::replace(&mut *t.borrow_mut(), outer))
        .unwrap_or_default();
    (result, trace)
}

/// Flushes a file's data and metadata to the disk.
pub fn sync_file(file: &File, path: &Path) -> std::io::Result<()> {
    file.sync_all()?;
    note(|| FsOp::SyncFile(path.to_path_buf()));
    Ok(())
}

/// Flushes a folder's entries (names created, renamed or removed in it) to the disk.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()?;
    note(|| FsOp::SyncDir(dir.to_path_buf()));
    Ok(())
}

/// Flushes the folder that holds `path`.
pub fn sync_parent(path: &Path) -> std::io::Result<()> {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => sync_dir(p),
        _ => sync_dir(Path::new(".")),
    }
}

/// Renames `from` to `to` (atomic within one file system).
pub fn rename(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::rename(from, to)?;
    note(|| FsOp::Rename {
        from: from.to_path_buf(),
        to: to.to_path_buf(),
    });
    Ok(())
}

/// Creates `dir` and any missing parents, fsyncing the folder above each one it created, so a
/// folder that a later durable rename lands in is itself on disk.
pub fn create_dir_all(dir: &Path) -> std::io::Result<()> {
    if dir.is_dir() {
        return Ok(());
    }
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        create_dir_all(parent)?;
    }
    match std::fs::create_dir(dir) {
        Ok(()) => sync_parent(dir),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && dir.is_dir() => Ok(()),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_syncs_the_file_before_the_rename_and_the_folder_after() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("a.json");
        let (result, trace) = record(|| crate::store::write_atomic(&path, b"{}"));
        result.unwrap();
        let tmp_file = tmp.path().join("a.json.tmp");
        assert_eq!(
            trace,
            vec![
                FsOp::SyncFile(tmp_file.clone()),
                FsOp::Rename {
                    from: tmp_file,
                    to: path.clone()
                },
                FsOp::SyncDir(tmp.path().to_path_buf()),
            ]
        );
        assert_eq!(std::fs::read(&path).unwrap(), b"{}");
        // Nothing is recorded outside `record`.
        let (_, outside) = record(|| ());
        assert!(outside.is_empty());
    }

    #[test]
    fn created_folders_are_synced_in_their_parents() {
        let tmp = tempfile::tempdir().unwrap();
        let deep = tmp.path().join("a/b");
        let (result, trace) = record(|| create_dir_all(&deep));
        result.unwrap();
        assert_eq!(
            trace,
            vec![
                FsOp::SyncDir(tmp.path().to_path_buf()),
                FsOp::SyncDir(tmp.path().join("a"))
            ]
        );
        let (_, again) = record(|| create_dir_all(&deep));
        assert!(again.is_empty(), "nothing created, nothing synced");
    }
}
