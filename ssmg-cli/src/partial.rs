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

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ssmg-partial-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn regression_partial_names_are_unique_to_the_output_and_the_process() {
        // Three replays into one folder at once wrote into one fixed partial name.
        let d = scratch("names");
        let dest = d.join("ssmg-replay.png");
        let (a, b) = (Partial::new(&dest), Partial::new(&dest));
        assert_ne!(a.path(), b.path());
        for p in [a.path(), b.path()] {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            assert!(name.starts_with(".ssmg-replay.partial-"), "{name}");
            assert!(name.contains(&std::process::id().to_string()), "{name}");
            assert_eq!(
                p.extension().and_then(|e| e.to_str()),
                Some("png"),
                "the extension is kept: {name}"
            );
        }
        std::fs::write(a.path(), b"first").unwrap();
        std::fs::write(b.path(), b"second").unwrap();
        a.commit().unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"first");
        b.commit().unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"second");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn regression_a_failed_rename_leaves_every_old_output_and_no_new_one() {
        // A failed rename left new outputs beside old ones.
        let d = scratch("all");
        let (one, two) = (d.join("one.memory"), d.join("two.png"));
        std::fs::write(&one, b"old one").unwrap();
        std::fs::write(&two, b"old two").unwrap();
        let (p1, p2) = (Partial::new(&one), Partial::new(&two));
        std::fs::write(p1.path(), b"new one").unwrap();
        // The second partial is never written, so its rename fails.
        assert!(commit_all(vec![p1, p2]).is_err());
        assert_eq!(std::fs::read(&one).unwrap(), b"old one");
        assert_eq!(std::fs::read(&two).unwrap(), b"old two");
        let left: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect();
        assert!(left.is_empty(), "partial or aside files left: {left:?}");
        // And when every rename works, all are new.
        let (p1, p2) = (Partial::new(&one), Partial::new(&two));
        std::fs::write(p1.path(), b"new one").unwrap();
        std::fs::write(p2.path(), b"new two").unwrap();
        commit_all(vec![p1, p2]).unwrap();
        assert_eq!(std::fs::read(&one).unwrap(), b"new one");
        assert_eq!(std::fs::read(&two).unwrap(), b"new two");
        let _ = std::fs::remove_dir_all(&d);
    }
}
