//! Reading input files with a size limit: only regular files (a path to `/dev/zero`,
//! a link to it or a FIFO is refused before it is opened, so nothing hangs), and a
//! file far larger than its kind can be fails at the limit instead of filling memory.

use std::io::Read as _;
use std::path::Path;

use crate::MapError;

/// The whole file at `path`, or an error naming the limit when it holds more than
/// `max_bytes` (at most `max_bytes + 1` bytes are read).
pub fn read_capped(path: &Path, max_bytes: u64) -> Result<Vec<u8>, MapError> {
    let bytes = read_at_most(path, max_bytes.saturating_add(1))?;
    if bytes.len() as u64 > max_bytes {
        return Err(MapError::map_file(
            path,
            format!("larger than the limit of {max_bytes} bytes for this kind of file"),
        ));
    }
    Ok(bytes)
}

/// The first `n` bytes of the regular file at `path` (all of it when shorter).
pub(crate) fn read_at_most(path: &Path, n: u64) -> Result<Vec<u8>, MapError> {
    let io = |source| MapError::Io {
        path: path.to_path_buf(),
        source,
    };
    check_regular_file(path)?;
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .map_err(io)?
        .take(n)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    Ok(bytes)
}

/// An error unless `path` is a regular file (after following links): a device, a FIFO
/// or a folder is not read, and a FIFO would block the reader until a writer came.
pub fn check_regular_file(path: &Path) -> Result<(), MapError> {
    let meta = std::fs::metadata(path).map_err(|source| MapError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if meta.is_file() {
        Ok(())
    } else {
        Err(MapError::map_file(path, "not a regular file"))
    }
}

/// [`read_capped`] for a text file: the bytes must be UTF-8.
pub fn read_text_capped(path: &Path, max_bytes: u64) -> Result<String, MapError> {
    String::from_utf8(read_capped(path, max_bytes)?)
        .map_err(|_| MapError::map_file(path, "not UTF-8 text"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regression_an_endless_file_stops_at_the_limit() {
        let zero = Path::new("/dev/zero");
        if zero.exists() {
            let e = read_capped(zero, 1 << 20).err().map(|e| e.to_string());
            assert!(
                e.as_deref()
                    .is_some_and(|e| e.contains("not a regular file")),
                "{e:?}"
            );
        }
        let path = std::env::temp_dir().join(format!("ssmg-capped-{}", std::process::id()));
        std::fs::write(&path, "abcdef").unwrap_or_default();
        let e = read_capped(&path, 3).err().map(|e| e.to_string());
        assert!(
            e.as_deref().is_some_and(|e| e.contains("limit of 3 bytes")),
            "{e:?}"
        );
        std::fs::write(&path, "abc").unwrap_or_default();
        assert_eq!(read_text_capped(&path, 3).ok().as_deref(), Some("abc"));
        assert!(read_text_capped(&path, 2).is_err());
        std::fs::write(&path, [0xff, 0xfe]).unwrap_or_default();
        assert!(read_text_capped(&path, 10).is_err());
        let _ = std::fs::remove_file(&path);
        assert!(matches!(
            read_capped(Path::new("/nonexistent/x"), 10),
            Err(MapError::Io { .. })
        ));
        // A FIFO is refused before it is opened: opening one blocks until a writer comes.
        let fifo = std::env::temp_dir().join(format!("ssmg-fifo-{}", std::process::id()));
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if made.is_ok_and(|s| s.success()) {
            let e = read_capped(&fifo, 10).err().map(|e| e.to_string());
            assert!(
                e.as_deref()
                    .is_some_and(|e| e.contains("not a regular file")),
                "{e:?}"
            );
            let _ = std::fs::remove_file(&fifo);
        }
    }
}
