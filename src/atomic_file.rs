//! Atomic file writes (temporary file in the same folder, fsync, rename) so an interrupted job never
//! leaves a half-written checkpoint, dataset or log behind.

use anyhow::Context;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically; the parent folder must exist.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes).map_err(Into::into))
}

/// The hidden temporary file next to `path` that an atomic write fills before renaming it over
/// `path` (for writers that stream, e.g. MCAP logs, and rename when they finish).
pub fn temp_path(path: &Path) -> anyhow::Result<PathBuf> {
    let name = path.file_name().with_context(|| format!("{} is not a file path", path.display()))?;
    Ok(path.with_file_name(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id())))
}

/// Runs `fill` on a temporary file next to `path`, then renames it over `path`.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::fs::File) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let tmp = temp_path(path)?;
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        fill(&mut f)?;
        f.sync_all().with_context(|| format!("cannot sync {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_replaces_without_leftovers() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("a.bin");
        write_atomic(&p, b"one").expect("first write");
        write_atomic(&p, b"two").expect("second write");
        assert_eq!(std::fs::read(&p).expect("read"), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 1);
        let failing = write_atomic_with(&p, |_| anyhow::bail!("disk full"));
        assert!(failing.is_err());
        assert_eq!(std::fs::read(&p).expect("read"), b"two", "old content survives a failed write");
        assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 1);
    }
}
