//! Atomic file writes (temporary file in the same folder, fsync, rename) so an interrupted job never
//! leaves a half-written checkpoint, dataset or log behind. Every write gets its own temporary
//! (process id + a per-process counter, created exclusively), so threads or processes writing the
//! same path never share one: the last rename wins with a complete file.

use anyhow::Context;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Writes `bytes` to `path` atomically; the parent folder must exist.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes).map_err(Into::into))
}

/// Distinguishes the temporaries of one process.
static NEXT_TEMP: AtomicU64 = AtomicU64::new(0);

/// A fresh hidden temporary name next to `path` (a new one on every call).
pub fn temp_path(path: &Path) -> anyhow::Result<PathBuf> {
    let name = path.file_name().with_context(|| format!("{} is not a file path", path.display()))?;
    let n = NEXT_TEMP.fetch_add(1, Ordering::Relaxed);
    Ok(path.with_file_name(format!(".{}.tmp{}.{n}", name.to_string_lossy(), std::process::id())))
}

/// A temporary file that becomes `path` on [`PendingFile::commit`] and is removed if dropped
/// uncommitted. For writers that own the open file while they stream (e.g. MCAP logs).
pub struct PendingFile {
    tmp: PathBuf,
    path: PathBuf,
    committed: bool,
}

impl PendingFile {
    /// Creates the temporary (exclusively: an existing file of that name is never reused).
    pub fn create(path: &Path) -> anyhow::Result<(PendingFile, File)> {
        loop {
            let tmp = temp_path(path)?;
            match File::options().write(true).create_new(true).open(&tmp) {
                Ok(file) => return Ok((PendingFile { tmp, path: path.to_path_buf(), committed: false }, file)),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e).with_context(|| format!("cannot create {}", tmp.display())),
            }
        }
    }

    /// Syncs `file` (the one [`PendingFile::create`] returned, fully written) and renames it over
    /// the target; returns the target path.
    pub fn commit(mut self, file: File) -> anyhow::Result<PathBuf> {
        file.sync_all().with_context(|| format!("cannot sync {}", self.tmp.display()))?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path).with_context(|| format!("cannot rename {} to {}", self.tmp.display(), self.path.display()))?;
        self.committed = true;
        Ok(self.path.clone())
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Runs `fill` on a temporary file next to `path`, then renames it over `path`.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::fs::File) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let (pending, mut file) = PendingFile::create(path)?;
    fill(&mut file)?;
    pending.commit(file).map(|_| ())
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

    #[test]
    fn threads_writing_the_same_path_never_collide() {
        // With one temporary per process id, a second writer truncates the first one's temporary
        // and one of the renames fails; each write needs its own.
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("shared.bin");
        let contents: [Vec<u8>; 2] = [vec![b'a'; 64 * 1024], vec![b'b'; 48 * 1024]];
        std::thread::scope(|s| {
            for c in &contents {
                let p = &p;
                s.spawn(move || {
                    for _ in 0..50 {
                        write_atomic(p, c).expect("concurrent atomic write");
                    }
                });
            }
        });
        let last = std::fs::read(&p).expect("read");
        assert!(contents.contains(&last), "the file is one complete write, not a mix ({} bytes)", last.len());
        assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 1, "no temporaries left");
    }

    #[test]
    fn an_uncommitted_pending_file_is_removed() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("log.mcap");
        let (pending, mut f) = PendingFile::create(&p).expect("create");
        f.write_all(b"partial").expect("write");
        drop(pending);
        assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 0);
        assert!(temp_path(&p).expect("name") != temp_path(&p).expect("name"), "every call names a new temporary");
    }
}
