//! The lock of an output root: one process at a time changes its outputs and its manifest.
//!
//! The lock is an advisory file lock (`flock` on Unix, `LockFileEx` on Windows, through `fs2`)
//! on `.bvh2gltf.lock` in the output root. The operating system releases it when the process
//! ends, however it ends, so a killed build never leaves a stale lock behind. The file itself is
//! never removed (removing a lock file while another process waits on it would let two in).

use std::fs::File;
use std::path::{Path, PathBuf};

use super::{PipelineError, Result};

/// The lock file's name in the output root.
pub const FILE_NAME: &str = ".bvh2gltf.lock";

/// A held lock of an output root; released when dropped.
#[derive(Debug)]
pub struct OutputLock {
    file: File,
}

/// Opens (creating) the lock file of an output root.
fn open(root: &Path) -> Result<(File, PathBuf)> {
    let path = root.join(FILE_NAME);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(&path)
        .map_err(|e| PipelineError::Io {
            path: path.clone(),
            what: "cannot open the lock of the output root".into(),
            source: e.into(),
        })?;
    Ok((file, path))
}

impl OutputLock {
    /// Takes the lock of an output root (which must exist) if no other process holds it;
    /// Ok(None) when one does.
    pub fn try_acquire(root: &Path) -> Result<Option<OutputLock>> {
        let (file, path) = open(root)?;
        match fs2::FileExt::try_lock_exclusive(&file) {
            Ok(()) => Ok(Some(OutputLock { file })),
            Err(e) if e.kind() == fs2::lock_contended_error().kind() => Ok(None),
            Err(e) => Err(PipelineError::Io {
                path,
                what: "cannot lock the output root".into(),
                source: e.into(),
            }),
        }
    }

    /// Takes the lock of an output root. When another process holds it: with `wait`, calls
    /// `waiting` once and blocks until it is free; without, fails with [`PipelineError::Locked`].
    pub fn acquire(root: &Path, wait: bool, waiting: &dyn Fn(&Path)) -> Result<OutputLock> {
        if let Some(lock) = OutputLock::try_acquire(root)? {
            return Ok(lock);
        }
        let (file, path) = open(root)?;
        if !wait {
            return Err(PipelineError::Locked {
                root: root.to_path_buf(),
                lock: path,
            });
        }
        waiting(&path);
        fs2::FileExt::lock_exclusive(&file).map_err(|e| PipelineError::Io {
            path,
            what: "cannot lock the output root".into(),
            source: e.into(),
        })?;
        Ok(OutputLock { file })
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Closing the file releases the lock too; unlocking first says so at once.
        let _ = fs2::FileExt::unlock(&self.file);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_holder_at_a_time_and_released_on_drop() {
        let t = tempfile::tempdir().unwrap();
        let held = OutputLock::try_acquire(t.path()).unwrap().expect("free");
        assert!(OutputLock::try_acquire(t.path()).unwrap().is_none());
        let e = OutputLock::acquire(t.path(), false, &|_| panic!("must not wait")).unwrap_err();
        assert!(e.is_usage(), "{e}");
        assert!(e.to_string().contains("--no-wait"), "{e}");
        drop(held);
        assert!(OutputLock::try_acquire(t.path()).unwrap().is_some());
    }
}
