//! One-file persistence of a [`Memory`].
//!
//! Layout (little-endian):
//!
//! | bytes | content |
//! | --- | --- |
//! | 8 | magic `SSMG-MEM` |
//! | 4 | format version ([`FORMAT_VERSION`]) |
//! | 8 | payload length |
//! | 8 | FNV-1a 64 of the payload |
//! | payload | 8-byte JSON length, JSON (configs, object map, skeleton, graph), occupancy log-odds as f32 per cell, observed flags as bits (8 cells a byte, row-major, lowest bit first) |
//!
//! The JSON part is readable with any JSON tool after skipping the header; the
//! occupancy layer is binary because it is most of the file.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use ssmg_map::{GridSpec, ObjectMap, OccupancyGrid};
use ssmg_skeleton::{SkeletonGraph, Skeletonizer};

use crate::memory::{Memory, MemoryConfig};
use crate::ssmg::Ssmg;
use crate::{GraphError, digest};

/// The memory-file format version this build writes. It reads this one and version 1,
/// whose skeleton pixels were a list of booleans rather than run lengths (version 2 is
/// a file of several floors, [`crate::FLOORS_FORMAT_VERSION`]).
pub const FORMAT_VERSION: u32 = 3;
/// The first one-floor format, still read.
const FIRST_FORMAT_VERSION: u32 = 1;
const MAGIC: &[u8; 8] = b"SSMG-MEM";
const HEADER_LEN: usize = 8 + 4 + 8 + 8;

#[derive(Serialize, Deserialize)]
struct Saved {
    config: MemoryConfig,
    occupancy_spec: GridSpec,
    cells: u64,
    needs_refresh: bool,
    objects: ObjectMap,
    skeleton: Option<SkeletonGraph>,
    next_node_id: u32,
    graph: Ssmg,
    /// Whether the object map changed after the graph was last built (files before
    /// this field had none: `false`).
    #[serde(default)]
    graph_stale: bool,
    /// The frame the memory is in (files before this field, and memories never given
    /// one, have none).
    #[serde(default)]
    frame_id: Option<String>,
}

fn take<'a>(bytes: &mut &'a [u8], n: usize, what: &str) -> Result<&'a [u8], GraphError> {
    if bytes.len() < n {
        return Err(GraphError::Corrupt(format!("{what} runs past the payload")));
    }
    let (head, tail) = bytes.split_at(n);
    *bytes = tail;
    Ok(head)
}

fn u64_of(b: &[u8]) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    u64::from_le_bytes(a)
}

/// Checks the header (magic, a version this build reads, length, checksum) and
/// returns the version and the payload.
pub(crate) fn versioned_payload(bytes: &[u8]) -> Result<(u32, &[u8]), GraphError> {
    header_and_payload(bytes, true)
}

/// [`versioned_payload`], the checksum left unchecked when `verify` is false (a part
/// of a file whose own checksum covered it).
fn header_and_payload(bytes: &[u8], verify: bool) -> Result<(u32, &[u8]), GraphError> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        // A prefix of the magic is a truncated memory file, not a stranger.
        if bytes.len() < MAGIC.len() && MAGIC.starts_with(bytes) {
            return Err(GraphError::Truncated {
                expected: HEADER_LEN as u64,
                found: bytes.len() as u64,
            });
        }
        return Err(GraphError::NotAMemoryFile);
    }
    if bytes.len() < HEADER_LEN {
        return Err(GraphError::Truncated {
            expected: HEADER_LEN as u64,
            found: bytes.len() as u64,
        });
    }
    let mut v = [0u8; 4];
    v.copy_from_slice(&bytes[8..12]);
    let version = u32::from_le_bytes(v);
    if ![
        FIRST_FORMAT_VERSION,
        crate::floors::FLOORS_FORMAT_VERSION,
        FORMAT_VERSION,
    ]
    .contains(&version)
    {
        return Err(GraphError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let len = u64_of(&bytes[12..20]);
    let sum = u64_of(&bytes[20..28]);
    let payload = &bytes[HEADER_LEN..];
    let expected = (HEADER_LEN as u64).saturating_add(len);
    if (payload.len() as u64) < len {
        return Err(GraphError::Truncated {
            expected,
            found: bytes.len() as u64,
        });
    }
    if payload.len() as u64 > len {
        return Err(GraphError::Corrupt(format!(
            "{} bytes after the announced end",
            payload.len() as u64 - len
        )));
    }
    if verify && digest::fnv1a64(payload) != sum {
        return Err(GraphError::Corrupt("checksum mismatch".into()));
    }
    Ok((version, payload))
}

/// A file of `version` around `payload`: magic, version, length, checksum.
pub(crate) fn framed(version: u32, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&digest::fnv1a64(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// The next `n`-byte part of a payload named by its 8-byte little-endian length.
pub(crate) fn take_sized<'a>(bytes: &mut &'a [u8], what: &str) -> Result<&'a [u8], GraphError> {
    let n = u64_of(take(bytes, 8, what)?);
    let n = usize::try_from(n).map_err(|_| GraphError::Corrupt(format!("{what} overflows")))?;
    take(bytes, n, what)
}

impl Memory {
    /// The memory as the bytes of a memory file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, GraphError> {
        let saved = SavedRef {
            config: &self.config,
            occupancy_spec: self.occupancy.spec(),
            cells: self.occupancy.spec().len() as u64,
            needs_refresh: self.needs_full || self.occupancy.dirty().is_some(),
            objects: &self.objects,
            skeleton: self.skeletonizer.graph(),
            next_node_id: self.skeletonizer.next_id(),
            graph: &self.graph,
            // Objects fused since the last refresh leave the graph's digests behind
            // them: said in the file, so that the load rebuilds the graph rather
            // than refusing it.
            graph_stale: self
                .graph
                .check_against(self.skeletonizer.graph(), &self.objects)
                .is_err(),
            frame_id: self.frame_id.as_deref(),
        };
        let json = serde_json::to_vec(&saved)
            .map_err(|e| GraphError::Corrupt(format!("cannot encode the memory: {e}")))?;
        let n = self.occupancy.spec().len();
        let mut payload = Vec::with_capacity(8 + json.len() + 4 * n + n.div_ceil(8));
        payload.extend_from_slice(&(json.len() as u64).to_le_bytes());
        payload.extend_from_slice(&json);
        for v in self.occupancy.log_odds_data() {
            payload.extend_from_slice(&v.to_le_bytes());
        }
        for chunk in self.occupancy.observed_data().chunks(8) {
            let byte = chunk
                .iter()
                .enumerate()
                .fold(0u8, |b, (k, &o)| b | (u8::from(o) << k));
            payload.push(byte);
        }
        Ok(framed(FORMAT_VERSION, &payload))
    }

    /// A memory from the bytes of a memory file. Every part is checked (header,
    /// checksum, each layer's own validation, references between layers) before
    /// anything is returned.
    ///
    /// A file of several floors (see [`crate::FloorMemories`]) is refused with
    /// [`GraphError::SeveralFloors`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, GraphError> {
        Self::from_file_bytes(bytes, true)
    }

    /// [`Self::from_bytes`] of a memory file inside a file whose checksum covered it
    /// (a floor of [`crate::FloorMemories`]): its own checksum is not summed again.
    pub(crate) fn from_covered_bytes(bytes: &[u8]) -> Result<Self, GraphError> {
        Self::from_file_bytes(bytes, false)
    }

    fn from_file_bytes(bytes: &[u8], verify: bool) -> Result<Self, GraphError> {
        let (version, payload) = header_and_payload(bytes, verify)?;
        if version == crate::floors::FLOORS_FORMAT_VERSION {
            return Err(GraphError::SeveralFloors);
        }
        let mut rest = payload;
        let json = take_sized(&mut rest, "JSON part")?;
        let saved: Saved = serde_json::from_slice(json)
            .map_err(|e| GraphError::Corrupt(format!("JSON part: {e}")))?;
        let n = saved.occupancy_spec.len();
        if saved.cells != n as u64 {
            return Err(GraphError::Corrupt(format!(
                "{} cells recorded for a {} x {} grid",
                saved.cells,
                saved.occupancy_spec.width(),
                saved.occupancy_spec.height()
            )));
        }
        let lo_bytes = take(&mut rest, 4 * n, "occupancy log-odds")?;
        let log_odds: Vec<f32> = lo_bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let bits = take(&mut rest, n.div_ceil(8), "occupancy observed flags")?;
        if !rest.is_empty() {
            return Err(GraphError::Corrupt(format!(
                "{} unexplained bytes at the end of the payload",
                rest.len()
            )));
        }
        let observed: Vec<bool> = (0..n).map(|i| bits[i / 8] >> (i % 8) & 1 == 1).collect();
        let mut occupancy = OccupancyGrid::from_evidence(
            saved.occupancy_spec,
            saved.config.occupancy.clone(),
            log_odds,
            observed,
        )?;
        ObjectMap::new(*saved.objects.config())?;
        if saved.objects.config() != &saved.config.objects {
            return Err(GraphError::Corrupt(
                "object map config differs from the memory config".into(),
            ));
        }
        if saved.graph.config() != &saved.config.graph {
            return Err(GraphError::Corrupt(
                "graph config differs from the memory config".into(),
            ));
        }
        if !saved.graph_stale {
            saved
                .graph
                .check_against(saved.skeleton.as_ref(), &saved.objects)
                .map_err(GraphError::Corrupt)?;
        }
        let skeletonizer = match saved.skeleton {
            Some(s) => {
                // The grid grew after the last refresh: the skeleton is of the grid
                // before, and the file says a refresh is due (which re-extracts it).
                if s.spec() != &saved.occupancy_spec && !saved.needs_refresh {
                    return Err(GraphError::Corrupt(
                        "skeleton grid differs from the occupancy grid".into(),
                    ));
                }
                Skeletonizer::resume(saved.config.skeleton, s, saved.next_node_id)?
            }
            None => Skeletonizer::new(saved.config.skeleton)?,
        };
        // The saved skeleton and graph are those of the saved grid: no refresh is due
        // unless one was pending at save time.
        occupancy.take_dirty();
        let free = occupancy.navigable_mask();
        let mut graph = saved.graph;
        if saved.graph_stale {
            // Derived data: rebuilt from the checked skeleton and objects, it is what
            // the saver's next refresh would have made of it.
            match skeletonizer.graph() {
                Some(skeleton) => {
                    graph.rebuild(skeleton, &saved.objects, &free);
                }
                None => graph = Ssmg::new(saved.config.graph)?,
            }
        }
        Ok(Self {
            config: saved.config,
            occupancy,
            objects: saved.objects,
            skeletonizer,
            graph,
            free,
            needs_full: saved.needs_refresh,
            frame_id: saved.frame_id,
        })
    }

    /// Writes the memory to `path` atomically: to a temporary file in the same folder,
    /// flushed to disk, then renamed over `path`. A crash at any point leaves either
    /// the old file or the new one, never a mix.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), GraphError> {
        write_atomic(path.as_ref(), &self.to_bytes()?)
    }

    /// Reads a memory written by [`Self::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, GraphError> {
        Self::from_bytes(&read(path.as_ref())?)
    }
}

/// Largest memory file read: 2 GiB (the largest grid, 2^28 cells, saves in 1.1 GB).
pub const MAX_MEMORY_FILE_BYTES: u64 = 2 << 30;

/// A regular file's bytes, at most [`MAX_MEMORY_FILE_BYTES`] (a device, a FIFO or an
/// endless file is refused, not read until memory runs out), the error naming it.
pub(crate) fn read(path: &Path) -> Result<Vec<u8>, GraphError> {
    ssmg_map::read_capped(path, MAX_MEMORY_FILE_BYTES).map_err(|e| match e {
        ssmg_map::MapError::Io { path, source } => GraphError::Io { path, source },
        other => GraphError::from(other),
    })
}

/// Numbers temporary files within a process, so that saves at once do not collide.
static NEXT_TMP: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Writes `bytes` to `path` atomically: to a temporary file in the same folder,
/// flushed to disk, then renamed over `path`. A crash at any point leaves either the
/// old file or the new one, never a mix.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), GraphError> {
    let io = |source| GraphError::Io {
        path: path.to_path_buf(),
        source,
    };
    let name = path
        .file_name()
        .ok_or_else(|| io(std::io::Error::other("not a file path")))?;
    // Only a regular file is replaced: renaming over a device node or a FIFO would
    // replace it and report success.
    if let Ok(meta) = std::fs::metadata(path)
        && !meta.is_file()
    {
        return Err(io(std::io::Error::other(
            "exists and is not a regular file; not replaced",
        )));
    }
    let n = NEXT_TMP.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut tmp_name = name.to_os_string();
    tmp_name.push(format!(".tmp-{}-{n}", std::process::id()));
    let tmp: PathBuf = path.with_file_name(tmp_name);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        // Make the rename itself durable where the platform allows it.
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
            && let Ok(d) = std::fs::File::open(dir)
        {
            let _ = d.sync_all();
        }
        Ok(())
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
}

#[derive(Serialize)]
struct SavedRef<'a> {
    config: &'a MemoryConfig,
    occupancy_spec: &'a GridSpec,
    cells: u64,
    needs_refresh: bool,
    objects: &'a ObjectMap,
    skeleton: Option<&'a SkeletonGraph>,
    next_node_id: u32,
    graph: &'a Ssmg,
    graph_stale: bool,
    // Left out when none, so that a memory without a frame writes the bytes it did
    // before the field.
    #[serde(skip_serializing_if = "Option::is_none")]
    frame_id: Option<&'a str>,
}
