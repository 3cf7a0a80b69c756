use std::path::PathBuf;

use ssmg_map::MapError;
use ssmg_skeleton::{NodeId, SkeletonError};

/// Everything that can go wrong in `ssmg-graph`.
///
/// Loading never half-succeeds: a memory file that is truncated, corrupt, of another
/// format version or internally inconsistent gives one of these and nothing else.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GraphError {
    /// A parameter is out of range.
    #[error("invalid memory-graph config: {0}")]
    InvalidConfig(String),
    /// A node id that the graph does not hold.
    #[error("no node {0} in the memory graph")]
    UnknownNode(NodeId),
    /// Reading or writing a memory file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// The bytes do not start like a memory file.
    #[error("not an ssmg memory file (bad magic bytes)")]
    NotAMemoryFile,
    /// A memory file of a format version this build does not read.
    #[error("memory file format version {found}, this build reads versions 1 to {supported}")]
    UnsupportedVersion {
        /// The file's version.
        found: u32,
        /// The newest version this build reads (it writes [`crate::FORMAT_VERSION`]
        /// for one floor's memory, [`crate::FLOORS_FORMAT_VERSION`] for several
        /// floors').
        supported: u32,
    },
    /// A memory file of several floors was read as the memory of one.
    #[error("the file holds the memories of several floors: read it as FloorMemories")]
    SeveralFloors,
    /// The file is shorter than its header says (a crash mid-copy, a partial download).
    #[error("memory file truncated: header says {expected} bytes, found {found}")]
    Truncated {
        /// Bytes the header announces.
        expected: u64,
        /// Bytes present.
        found: u64,
    },
    /// The file's content is damaged or inconsistent (checksum, encoding, references
    /// between its parts).
    #[error("corrupt memory file: {0}")]
    Corrupt(String),
    /// A map layer rejected its saved content or a parameter.
    #[error(transparent)]
    Map(#[from] MapError),
    /// The skeletonizer rejected its saved parameters.
    #[error(transparent)]
    Skeleton(#[from] SkeletonError),
    /// Encoding a picture failed.
    #[error("picture encoding failed: {0}")]
    Picture(String),
}
