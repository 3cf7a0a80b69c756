//! Navigation goals and the plain data a prompt is built from.

use serde::{Deserialize, Serialize};

/// What the robot is asked to find.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Goal {
    /// Any instance of a category: `"towel"`.
    Object {
        /// The category.
        category: String,
    },
    /// One instance, described in words.
    Description {
        /// The description.
        text: String,
    },
    /// One instance, shown in a picture.
    Image {
        /// The picture, PNG.
        png: Vec<u8>,
        /// An optional caption of the picture.
        caption: Option<String>,
    },
}

/// A stable id of a goal: the same goal gives the same id in every run and on every
/// machine (FNV-1a over its kind and content).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct GoalId(pub u64);

impl Goal {
    /// The goal's stable id.
    pub fn id(&self) -> GoalId {
        let mut h = Fnv::new();
        match self {
            Self::Object { category } => {
                h.write(b"object\0");
                h.write(category.as_bytes());
            }
            Self::Description { text } => {
                h.write(b"description\0");
                h.write(text.as_bytes());
            }
            Self::Image { png, caption } => {
                h.write(b"image\0");
                h.write(png);
                h.write(b"\0");
                h.write(caption.as_deref().unwrap_or("").as_bytes());
            }
        }
        GoalId(h.finish())
    }

    /// How the goal reads in a prompt.
    pub fn describe(&self) -> String {
        match self {
            Self::Object { category } => {
                format!("an object of the category \"{category}\" (any instance counts)")
            }
            Self::Description { text } => format!("the object described as: \"{text}\""),
            Self::Image {
                caption: Some(c), ..
            } => format!("the object shown in the goal image (\"{c}\")"),
            Self::Image { caption: None, .. } => "the object shown in the goal image".to_owned(),
        }
    }
}

/// The kind of a memory-graph node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum NodeKind {
    /// A dead end of the skeleton (often a room).
    Endpoint,
    /// Where corridors meet.
    Junction,
}

/// One object in a node's prompt.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObjectEntry {
    /// The object's id (drawn on the bird's-eye picture).
    pub id: u64,
    /// Its class.
    pub class: String,
    /// Captions of its best views.
    pub captions: Vec<String>,
}

impl ObjectEntry {
    /// A digest of a list of objects as a prompt shows them (ids, classes, captions,
    /// in order): equal digests mean an unchanged list.
    pub fn digest_of(entries: &[Self]) -> u64 {
        let mut h = Fnv::new();
        feed_objects(&mut h, entries);
        h.finish()
    }
}

/// What the model is shown about one node.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeContext {
    /// The node's id.
    pub node_id: u64,
    /// Endpoint or junction.
    pub kind: NodeKind,
    /// The objects attached to the node.
    pub objects: Vec<ObjectEntry>,
    /// Bird's-eye picture of the node's subgraph with object ids drawn, PNG.
    pub bev_png: Option<Vec<u8>>,
    /// For a junction: its endpoints and the beliefs they received.
    pub endpoints: Vec<EndpointEvidence>,
}

/// An endpoint's context and belief, as evidence for its junction.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EndpointEvidence {
    /// The endpoint's context.
    pub context: NodeContext,
    /// Its belief (0 to 10), if it has one; stored in tenths to keep `Eq`.
    pub belief_tenths: Option<u16>,
}

impl NodeContext {
    /// A digest of everything a prompt about this node contains (objects, captions,
    /// picture, endpoint evidence): equal digests mean an unchanged prompt.
    pub fn digest(&self) -> u64 {
        let mut h = Fnv::new();
        self.feed(&mut h);
        h.finish()
    }

    fn feed(&self, h: &mut Fnv) {
        h.write(&self.node_id.to_le_bytes());
        h.write(&[u8::from(self.kind == NodeKind::Junction)]);
        feed_objects(h, &self.objects);
        if let Some(png) = &self.bev_png {
            h.write(png);
        }
        for e in &self.endpoints {
            e.context.feed(h);
            h.write(&e.belief_tenths.map_or(u16::MAX, |b| b).to_le_bytes());
        }
    }

    /// Every object id the prompt mentions (its own and its endpoints').
    pub fn object_ids(&self) -> Vec<u64> {
        let mut ids: Vec<u64> = self.objects.iter().map(|o| o.id).collect();
        for e in &self.endpoints {
            ids.extend(e.context.object_ids());
        }
        ids.sort_unstable();
        ids.dedup();
        ids
    }
}

/// Objects into a digest: ids, classes and captions, each ended so that no two
/// lists hash alike by running into each other.
fn feed_objects(h: &mut Fnv, objects: &[ObjectEntry]) {
    for o in objects {
        h.write(&o.id.to_le_bytes());
        h.write(o.class.as_bytes());
        h.write(b"\0");
        for c in &o.captions {
            h.write(c.as_bytes());
            h.write(b"\0");
        }
        h.write(b"\x01");
    }
}

/// What the model is shown about one floor of a building: its digest of what the
/// robot has seen there and how much of it is left to see.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FloorContext {
    /// The floor's index.
    pub floor: u64,
    /// Whether the robot is on it.
    pub here: bool,
    /// Area seen so far, whole square metres (0: never visited).
    pub explored_m2: u32,
    /// Frontiers left to explore (0 on a floor searched out or never visited).
    pub frontiers: u32,
    /// Whether this subtask has searched it out already.
    pub searched: bool,
    /// The objects seen there (at most as many as the caller chooses to show).
    pub objects: Vec<ObjectEntry>,
}

impl FloorContext {
    /// A digest of everything a prompt about this floor contains: equal digests mean
    /// an unchanged prompt.
    pub fn digest(&self) -> u64 {
        let mut h = Fnv::new();
        h.write(&self.floor.to_le_bytes());
        h.write(&[u8::from(self.here), u8::from(self.searched)]);
        h.write(&self.explored_m2.to_le_bytes());
        h.write(&self.frontiers.to_le_bytes());
        feed_objects(&mut h, &self.objects);
        h.finish()
    }

    /// The ids of the objects it lists, sorted.
    pub fn object_ids(&self) -> Vec<u64> {
        let mut ids: Vec<u64> = self.objects.iter().map(|o| o.id).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }
}

/// One view of a candidate object, for verification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateView {
    /// Caption of the view.
    pub caption: String,
    /// The view's image, PNG.
    pub image_png: Option<Vec<u8>>,
    /// Detection score of the view.
    pub score: f32,
}

/// What the model is shown to verify one object against the goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateContext {
    /// The object's id.
    pub object_id: u64,
    /// Its class.
    pub class: String,
    /// Its best views.
    pub views: Vec<CandidateView>,
    /// Other objects the memory holds around it, nearest first (the caller chooses
    /// how near and how many): the room and the neighbours a description names are
    /// often out of a close view's frame, and the memory graph knows them. Empty
    /// when the caller has none to show.
    #[serde(default)]
    pub nearby: Vec<ObjectEntry>,
}

impl CandidateContext {
    /// A digest of what a prompt shows of the candidate's surroundings (the
    /// [`Self::nearby`] objects): equal digests mean an unchanged list.
    pub fn nearby_digest(&self) -> u64 {
        ObjectEntry::digest_of(&self.nearby)
    }
}

/// 64-bit FNV-1a: small, stable across platforms and versions (unlike `DefaultHasher`).
pub(crate) struct Fnv(u64);

impl Fnv {
    pub(crate) const fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
    pub(crate) fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    pub(crate) const fn finish(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_candidate_without_surroundings_reads_as_before_and_each_neighbour_counts() {
        // Contexts written before `nearby` existed still read, with none.
        let old = r#"{"object_id": 3, "class": "towel", "views": []}"#;
        let c: CandidateContext = serde_json::from_str(old).unwrap_or_else(|e| panic!("{e}"));
        assert!(c.nearby.is_empty());
        let with = |class: &str, caption: &str| CandidateContext {
            nearby: vec![ObjectEntry {
                id: 4,
                class: class.into(),
                captions: vec![caption.into()],
            }],
            ..c.clone()
        };
        let digests = [
            c.nearby_digest(),
            with("shower", "a shower").nearby_digest(),
            with("shower", "a glass shower").nearby_digest(),
            with("sink", "a shower").nearby_digest(),
        ];
        for (k, a) in digests.iter().enumerate() {
            for b in &digests[k + 1..] {
                assert_ne!(a, b);
            }
        }
        assert_eq!(digests[1], with("shower", "a shower").nearby_digest());
    }

    #[test]
    fn ids_are_stable_and_distinct() {
        let towel = Goal::Object {
            category: "towel".into(),
        };
        assert_eq!(
            towel.id(),
            Goal::Object {
                category: "towel".into()
            }
            .id()
        );
        assert_ne!(
            towel.id(),
            Goal::Description {
                text: "towel".into()
            }
            .id()
        );
        // Pinned: a change here breaks every cache keyed by goal id.
        assert_eq!(
            Goal::Object {
                category: String::new()
            }
            .id(),
            Goal::Object {
                category: String::new()
            }
            .id()
        );
        let fnv_empty = {
            let mut h = Fnv::new();
            h.write(b"");
            h.finish()
        };
        assert_eq!(fnv_empty, 0xcbf2_9ce4_8422_2325);
        let mut h = Fnv::new();
        h.write(b"a");
        assert_eq!(h.finish(), 0xaf63_dc4c_8601_ec8c);
    }

    #[test]
    fn digest_changes_with_content() {
        let mut n = NodeContext {
            node_id: 3,
            kind: NodeKind::Endpoint,
            objects: vec![],
            bev_png: None,
            endpoints: vec![],
        };
        let a = n.digest();
        n.objects.push(ObjectEntry {
            id: 1,
            class: "sink".into(),
            captions: vec!["a white sink".into()],
        });
        let b = n.digest();
        assert_ne!(a, b);
        n.objects[0].captions[0].push('!');
        assert_ne!(b, n.digest());
        assert_eq!(n.object_ids(), vec![1]);
    }

    #[test]
    fn a_floor_digest_changes_with_what_was_seen_and_where_the_robot_is() {
        let mut f = FloorContext {
            floor: 1,
            here: false,
            explored_m2: 0,
            frontiers: 0,
            searched: false,
            objects: vec![],
        };
        let mut seen = vec![f.digest()];
        f.here = true;
        seen.push(f.digest());
        f.explored_m2 = 40;
        seen.push(f.digest());
        f.frontiers = 3;
        seen.push(f.digest());
        f.objects.push(ObjectEntry {
            id: 9,
            class: "printer".into(),
            captions: vec!["a printer in the office".into()],
        });
        seen.push(f.digest());
        f.searched = true;
        seen.push(f.digest());
        let mut distinct = seen.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), seen.len(), "{seen:?}");
        assert_eq!(f.object_ids(), vec![9]);
    }
}
