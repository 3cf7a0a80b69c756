//! Outputs that appear whole or not at all: each is written to a partial file beside
//! its destination and renamed into place when complete, so that an interrupted or
//! failed run leaves the previous output as it was. On SIGINT the partial files are
//! removed and the command exits 130.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{Context, Result};

/// Numbers partial files within a process.
static NEXT_PARTIAL: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Partial files not yet renamed into place, for the interrupt handler to remove.
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// An output being written: [`Partial::path`] to write to, [`Partial::commit`] to put
/// it in place. Dropped without a commit, the partial file is removed.
#[derive(Debug)]
pub struct Partial {
    tmp: PathBuf,
    dest: PathBuf,
    done: bool,
}

impl Partial {
    /// A partial output for `dest`: `NAME.partial.EXT` beside it (the extension kept,
    /// since some writers choose the format by it).
    pub fn new(dest: &Path) -> Self {
        let stem = dest
            .file_stem()
            .map_or_else(Default::default, |s| s.to_string_lossy());
        // Unique to this process and output, so that runs writing into one folder at
        // once do not write into each other's partial files.
        let n = NEXT_PARTIAL.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let id = format!("{}-{n}", std::process::id());
        let name = match dest.extension() {
            Some(ext) => format!(".{stem}.partial-{id}.{}", ext.to_string_lossy()),
            None => format!(".{stem}.partial-{id}"),
        };
        let tmp = dest.with_file_name(name);
        if let Ok(mut p) = PENDING.lock() {
            p.push(tmp.clone());
        }
        Self {
            tmp,
            dest: dest.to_path_buf(),
            done: false,
        }
    }

    /// Where to write.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Renames the partial file into place.
    pub fn commit(mut self) -> Result<()> {
        std::fs::rename(&self.tmp, &self.dest)
            .with_context(|| format!("{}: cannot put in place", self.dest.display()))?;
        self.done = true;
        Ok(())
    }
}

impl Drop for Partial {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.tmp);
        }
        if let Ok(mut p) = PENDING.lock() {
            p.retain(|t| *t != self.tmp);
        }
    }
}

/// Puts every partial output in place, or none: what a destination held before is
/// moved aside first and put back if any rename fails, so that a failure never leaves
/// new outputs beside old ones.
pub fn commit_all(parts: Vec<Partial>) -> Result<()> {
    let mut aside: Vec<(PathBuf, PathBuf)> = Vec::new();
    let restore = |aside: &[(PathBuf, PathBuf)]| {
        for (dest, old) in aside {
            let _ = std::fs::rename(old, dest);
        }
    };
    for p in &parts {
        if p.dest.exists() {
            let old = p.tmp.with_extension("old");
            if let Err(e) = std::fs::rename(&p.dest, &old) {
                restore(&aside);
                return Err(e).with_context(|| format!("{}: cannot move aside", p.dest.display()));
            }
            aside.push((p.dest.clone(), old));
        }
    }
    let mut placed = Vec::new();
    for mut p in parts {
        if let Err(e) = std::fs::rename(&p.tmp, &p.dest) {
            for dest in &placed {
                let _ = std::fs::remove_file(dest);
            }
            restore(&aside);
            return Err(e).with_context(|| format!("{}: cannot put in place", p.dest.display()));
        }
        p.done = true;
        placed.push(p.dest.clone());
    }
    for (_, old) in aside {
        let _ = std::fs::remove_file(old);
    }
    Ok(())
}

/// Writes `bytes` to `dest` whole or not at all.
pub fn write(dest: &Path, bytes: impl AsRef<[u8]>) -> Result<()> {
    let p = Partial::new(dest);
    std::fs::write(p.path(), bytes).with_context(|| format!("{}: cannot write", dest.display()))?;
    p.commit()
}

/// Set by a command that stops on its own when asked (`ssmg ros2`): SIGINT then sets
/// [`STOP`] instead of exiting, so the command can hold the robot still first.
pub static GRACEFUL: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// SIGINT arrived while [`GRACEFUL`] was set.
pub static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// On SIGINT (Ctrl-C): remove every partial file, say so, exit 130 (or, for a graceful
/// command, ask it to stop).
pub fn remove_on_interrupt() {
    let _ = ctrlc::set_handler(|| {
        use std::sync::atomic::Ordering;
        if GRACEFUL.load(Ordering::SeqCst) {
            STOP.store(true, Ordering::SeqCst);
            return;
        }
        let pending = PENDING.lock().map(|p| p.clone()).unwrap_or_default();
        for p in &pending {
            let _ = std::fs::remove_file(p);
        }
        eprintln!(
            "interrupted: {} unfinished output(s) removed, earlier ones left as they were",
            pending.len()
        );
        std::process::exit(130);
    });
}
