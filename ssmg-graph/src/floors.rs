//! The memories of a building's floors, joined by its floor graph, in one file.
//!
//! Layout: the header of a memory file (see the `persist` module) with format
//! version [`FLOORS_FORMAT_VERSION`], then a payload of an 8-byte JSON length, the
//! JSON (the floor graph and each floor's part length), and each floor's memory as
//! a whole one-floor memory file (version [`crate::FORMAT_VERSION`], or 1 in files
//! written before it), in floor order.
//! A one-floor memory file reads as a building of one floor.

use std::path::Path;

use serde::{Deserialize, Serialize};
use ssmg_plan::FloorGraph;

use crate::GraphError;
use crate::memory::Memory;
use crate::persist::{framed, read, take_sized, versioned_payload, write_atomic};

/// The format version of a file of several floors' memories.
pub const FLOORS_FORMAT_VERSION: u32 = 2;

/// One [`Memory`] per floor, each in its floor's frame, and the floor graph that
/// joins them.
///
/// Use it for a robot in a building of several floors; a robot of one floor keeps a
/// [`Memory`] (a file of either kind reads here).
///
/// ```
/// use ssmg_graph::{FloorMemories, Memory, MemoryConfig};
/// use ssmg_map::GridSpec;
/// use ssmg_plan::{FloorGraph, FloorLink, FloorPoint};
/// use nalgebra::Point2;
///
/// let spec = GridSpec::new(0.05, [0.0, 0.0], 40, 40)?;
/// let floors = vec![Memory::new(spec, MemoryConfig::default())?; 2];
/// let stairs = FloorLink {
///     a: FloorPoint::new(0, Point2::new(1.0, 1.0)),
///     b: FloorPoint::new(1, Point2::new(1.0, 1.0)),
///     cost_m: 5.0,
/// };
/// let building = FloorMemories::new(floors, FloorGraph::new(2, vec![stairs])?)?;
/// let again = FloorMemories::from_bytes(&building.to_bytes()?)?;
/// assert_eq!(again.graph(), building.graph());
/// assert_eq!(again.floors().len(), 2);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct FloorMemories {
    floors: Vec<Memory>,
    graph: FloorGraph,
}

#[derive(Serialize, Deserialize)]
struct Index {
    graph: FloorGraph,
    floor_bytes: Vec<u64>,
}

impl FloorMemories {
    /// The floors' memories (floor `i` at index `i`) and their floor graph, which must
    /// have as many floors.
    pub fn new(floors: Vec<Memory>, graph: FloorGraph) -> Result<Self, GraphError> {
        if floors.len() != graph.floors() {
            return Err(GraphError::Corrupt(format!(
                "{} floor memories for a floor graph of {} floors",
                floors.len(),
                graph.floors()
            )));
        }
        Ok(Self { floors, graph })
    }

    /// A building of one floor.
    pub fn single(memory: Memory) -> Self {
        Self {
            floors: vec![memory],
            graph: FloorGraph::single(),
        }
    }

    /// The memories, in floor order.
    pub fn floors(&self) -> &[Memory] {
        &self.floors
    }

    /// Floor `floor`'s memory.
    pub fn floor(&self, floor: usize) -> Option<&Memory> {
        self.floors.get(floor)
    }

    /// Floor `floor`'s memory, to update.
    pub fn floor_mut(&mut self, floor: usize) -> Option<&mut Memory> {
        self.floors.get_mut(floor)
    }

    /// The floor graph.
    pub fn graph(&self) -> &FloorGraph {
        &self.graph
    }

    /// The memories and the graph, taken apart.
    pub fn into_parts(self) -> (Vec<Memory>, FloorGraph) {
        (self.floors, self.graph)
    }

    /// The bytes of a file of several floors.
    pub fn to_bytes(&self) -> Result<Vec<u8>, GraphError> {
        let parts: Vec<Vec<u8>> = each_floor(&self.floors, Memory::to_bytes)
            .into_iter()
            .collect::<Result<_, _>>()?;
        let index = Index {
            graph: self.graph.clone(),
            floor_bytes: parts.iter().map(|p| p.len() as u64).collect(),
        };
        let json = serde_json::to_vec(&index)
            .map_err(|e| GraphError::Corrupt(format!("cannot encode the floor index: {e}")))?;
        let total: usize = parts.iter().map(|p| p.len() + 8).sum();
        let mut payload = Vec::with_capacity(8 + json.len() + total);
        payload.extend_from_slice(&(json.len() as u64).to_le_bytes());
        payload.extend_from_slice(&json);
        for p in &parts {
            payload.extend_from_slice(&(p.len() as u64).to_le_bytes());
            payload.extend_from_slice(p);
        }
        Ok(framed(FLOORS_FORMAT_VERSION, &payload))
    }

    /// Floors' memories from a file of several floors, or one floor's from a
    /// one-floor memory file. Every part is checked as [`Memory::from_bytes`] checks
    /// a memory, and the parts against the index.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, GraphError> {
        let (version, payload) = versioned_payload(bytes)?;
        if version != FLOORS_FORMAT_VERSION {
            return Memory::from_bytes(bytes).map(Self::single);
        }
        let mut rest = payload;
        let json = take_sized(&mut rest, "floor index")?;
        let index: Index = serde_json::from_slice(json)
            .map_err(|e| GraphError::Corrupt(format!("floor index: {e}")))?;
        if index.floor_bytes.len() != index.graph.floors() {
            return Err(GraphError::Corrupt(format!(
                "{} floor parts listed for {} floors",
                index.floor_bytes.len(),
                index.graph.floors()
            )));
        }
        let mut parts = Vec::with_capacity(index.floor_bytes.len());
        for (i, &len) in index.floor_bytes.iter().enumerate() {
            let part = take_sized(&mut rest, "floor memory")?;
            if part.len() as u64 != len {
                return Err(GraphError::Corrupt(format!(
                    "floor {i}'s part is {} bytes, the index says {len}",
                    part.len()
                )));
            }
            parts.push(part);
        }
        if !rest.is_empty() {
            return Err(GraphError::Corrupt(format!(
                "{} unexplained bytes after the last floor",
                rest.len()
            )));
        }
        // The file's checksum covered the parts: each is checked but not summed again.
        let floors = each_floor(&parts, |part| Memory::from_covered_bytes(part))
            .into_iter()
            .enumerate()
            .map(|(i, m)| {
                m.map_err(|e| match e {
                    GraphError::Corrupt(why) => GraphError::Corrupt(format!("floor {i}: {why}")),
                    other => other,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Self::new(floors, index.graph)
    }

    /// Writes the file atomically (as [`Memory::save`] does).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), GraphError> {
        write_atomic(path.as_ref(), &self.to_bytes()?)
    }

    /// Reads a file written by [`Self::save`] or [`Memory::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, GraphError> {
        Self::from_bytes(&read(path.as_ref())?)
    }
}

/// `f` of every item, on a thread per item: floors encode and decode independently,
/// and a building's file is most of its floors' grids.
fn each_floor<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    if items.len() < 2 {
        return items.iter().map(&f).collect();
    }
    let f = &f;
    std::thread::scope(|s| {
        let handles: Vec<_> = items.iter().map(|x| s.spawn(move || f(x))).collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    })
}
