//! The files a user or a deployment names — configurations, labels, class lists, CA
//! certificates, tokenizers, models — read whole, but only under a cap on their size, checked
//! before a byte is read.

use std::path::Path;

/// The file's bytes; the error is the I/O error's text, or that the file is over `limit` bytes.
pub fn read_capped(path: &Path, limit: u64) -> Result<Vec<u8>, String> {
    let size = std::fs::metadata(path).map_err(|e| e.to_string())?.len();
    if size > limit {
        return Err(format!("{size} bytes is more than the limit of {limit}"));
    }
    std::fs::read(path).map_err(|e| e.to_string())
}

/// [`read_capped`] for a text file, which must be UTF-8.
pub fn read_capped_text(path: &Path, limit: u64) -> Result<String, String> {
    String::from_utf8(read_capped(path, limit)?).map_err(|_| "not UTF-8 text".to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_over_its_cap_is_refused_before_it_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.txt");
        std::fs::write(&path, "twelve bytes").unwrap();
        assert_eq!(read_capped_text(&path, 12).unwrap(), "twelve bytes");
        assert_eq!(
            read_capped(&path, 11).unwrap_err(),
            "12 bytes is more than the limit of 11"
        );
        std::fs::write(&path, [0xff, 0xfe]).unwrap();
        assert_eq!(read_capped_text(&path, 12).unwrap_err(), "not UTF-8 text");
        assert!(read_capped(&dir.path().join("absent"), 12).is_err());
    }
}
