//! Every file an asset names — its model, a glTF's buffers and images, an OBJ's MTL libraries and
//! textures — is read only from inside the asset's own folder. The check is made on canonical
//! paths, so `..`, absolute paths, `file:` URIs and symlinks that lead out are all refused with the
//! name that was written, and an asset library cannot make ingestion copy an outside file (a key, a
//! password file, another user's picture) into a catalog.

use std::path::{Component, Path, PathBuf};

/// Why a named file is not read: it is missing (the asset may do without it, as without a
/// texture), or it is refused (it leads outside the folder; the asset is refused with it).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unreadable {
    #[error("{0}")]
    Missing(String),
    #[error("{0}")]
    Refused(String),
}

/// The folder an asset may read from, canonical.
#[derive(Debug, Clone)]
pub struct AssetFolder {
    root: PathBuf,
}

impl AssetFolder {
    /// The folder `dir` (it must exist).
    pub fn new(dir: &Path) -> Result<AssetFolder, String> {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        let root = dir
            .canonicalize()
            .map_err(|e| format!("asset folder {}: {e}", dir.display()))?;
        Ok(AssetFolder { root })
    }

    /// The folder a model file sits in.
    pub fn of_file(file: &Path) -> Result<AssetFolder, String> {
        AssetFolder::new(file.parent().unwrap_or(Path::new(".")))
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// A file named by `reference` (as written in the file that names it), relative to `base`: it
    /// must exist and its canonical path must lie inside this folder.
    pub fn resolve(&self, what: &str, base: &Path, reference: &str) -> Result<PathBuf, Unreadable> {
        let message = |why: &str| format!("{what} '{reference}' {why}");
        let refused = |why: &str| Unreadable::Refused(message(why));
        if reference.is_empty() {
            return Err(refused("is empty"));
        }
        if has_uri_scheme(reference) {
            return Err(refused("is a URI; only paths relative to the asset's folder are read"));
        }
        let rel = Path::new(reference);
        if rel.is_absolute()
            || rel
                .components()
                .any(|c| matches!(c, Component::Prefix(_) | Component::RootDir))
        {
            return Err(refused(
                "is an absolute path; only paths inside the asset's folder are read",
            ));
        }
        let joined = base.join(rel);
        let real = joined
            .canonicalize()
            .map_err(|e| Unreadable::Missing(message(&format!("cannot be opened ({e})"))))?;
        if !real.starts_with(&self.root) {
            return Err(refused(&format!(
                "resolves outside the asset's folder {} (to {})",
                self.root.display(),
                real.display()
            )));
        }
        if !real.is_file() {
            return Err(Unreadable::Missing(message("is not a file")));
        }
        Ok(real)
    }

    /// A file given as a path already joined (an asset.json's `model`): absolute paths are allowed
    /// when they lead inside the folder.
    pub fn check(&self, what: &str, path: &Path) -> Result<PathBuf, String> {
        let real = path
            .canonicalize()
            .map_err(|e| format!("{what} {}: {e}", path.display()))?;
        if !real.starts_with(&self.root) {
            return Err(format!(
                "{what} {} resolves outside the asset's folder {}",
                path.display(),
                self.root.display()
            ));
        }
        Ok(real)
    }
}

/// `scheme:` at the start (RFC 3986: a letter, then letters, digits, `+`, `-` or `.`).
fn has_uri_scheme(s: &str) -> bool {
    let Some(colon) = s.find(':') else { return false };
    let scheme = &s[..colon];
    scheme.len() > 1
        && scheme.starts_with(|c: char| c.is_ascii_alphabetic())
        && scheme.chars().all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
}

/// Decodes `%XX` escapes of a glTF URI (as the glTF specification writes file names); a malformed
/// escape or bytes that are not UTF-8 are an error, not a panic.
pub fn percent_decode(uri: &str) -> Result<String, String> {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = bytes
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("URI '{uri}' has a malformed %-escape"))?;
            out.push(hex);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| format!("URI '{uri}' does not decode to UTF-8"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_files_inside_the_folder_resolve() {
        let tmp = tempfile::tempdir().unwrap();
        let asset = tmp.path().join("asset");
        std::fs::create_dir_all(asset.join("tex")).unwrap();
        std::fs::write(asset.join("tex/a b.png"), b"x").unwrap();
        std::fs::write(tmp.path().join("secret.png"), b"s").unwrap();
        std::os::unix::fs::symlink(tmp.path().join("secret.png"), asset.join("link.png")).unwrap();
        std::os::unix::fs::symlink(asset.join("tex/a b.png"), asset.join("inner.png")).unwrap();
        let folder = AssetFolder::new(&asset).unwrap();
        assert!(folder.resolve("image", &asset, "tex/a b.png").is_ok());
        assert!(
            folder.resolve("image", &asset.join("tex"), "../inner.png").is_ok(),
            "a link inside is fine"
        );
        let abs = tmp.path().join("secret.png");
        for (reference, why) in [
            ("../secret.png", "outside"),
            ("link.png", "outside"),
            (abs.to_str().unwrap(), "absolute"),
            ("file:///etc/passwd", "URI"),
            ("https://example.org/x.png", "URI"),
            ("missing.png", "cannot be opened"),
            ("tex", "not a file"),
            ("", "empty"),
        ] {
            let e = folder.resolve("image", &asset, reference).unwrap_err();
            let missing = matches!(e, Unreadable::Missing(_));
            assert_eq!(
                missing,
                why == "cannot be opened" || why == "not a file",
                "{reference}: {e:?}"
            );
            assert!(e.to_string().contains(why), "{reference}: {e}");
        }
        assert!(folder.check("model", &abs).unwrap_err().contains("outside"));
        assert_eq!(percent_decode("a%20b.png").unwrap(), "a b.png");
        assert!(percent_decode("%FF.png").is_err());
        assert!(percent_decode("%2").is_err());
        assert!(percent_decode("%zz").is_err());
    }
}
