//! Every prompt the reasoner sends, in one place. A change to any of them shows in the
//! snapshot tests (`tests/snapshots/`; regenerate with
//! `SSMG_UPDATE_SNAPSHOTS=1 cargo test -p ssmg-vlm --test vlm`).
//!
//! - Node belief (endpoint): background knowledge (the node's objects as a list, and a
//!   bird's-eye picture of its subgraph with object ids drawn), step-by-step reasoning,
//!   then a strict JSON answer `{"belief": 0..10, "reason": "...", "object_ids": [...]}`.
//! - Node belief (junction): the same, plus each linked endpoint's objects and belief.
//! - Node beliefs (batch): several nodes in one prompt, each with its objects (and a
//!   junction with its endpoints' evidence), their pictures in the order listed,
//!   answered `{"beliefs": [{"node": id, "belief": 0..10, "reason": "...",
//!   "object_ids": [...]}, ...]}` with one entry per node.
//! - Verification: a candidate object's views (captions, images, scores) against the
//!   goal, answered `{"is_target": true|false, "confidence": 0..1}`.
//! - Verification (batch): several candidates, answered `{"verdicts": [{"object": id,
//!   "is_target": .., "confidence": ..}, ...]}` with one entry per candidate.
//! - Floor beliefs: in a building of several floors, each floor's objects seen, area
//!   seen and frontiers left, answered `{"beliefs": [{"floor": index, "belief":
//!   0..10, "reason": "...", "object_ids": [...]}, ...]}` with one entry per floor.
//! - Correction: sent after an unreadable answer, asking for the JSON object only; a
//!   batch's correction names the nodes or objects it left out.

use std::fmt::Write as _;

use crate::chat::{Message, Part, Role};
use crate::goal::{CandidateContext, FloorContext, Goal, NodeContext, NodeKind, ObjectEntry};

/// The system prompt of every request.
pub const SYSTEM: &str = "You are the reasoning module of a mobile robot that searches buildings for objects. \
You are given what the robot has seen at one place of its map. Use common sense about where objects are \
usually found. Be calibrated: say so when the evidence is weak.";

fn object_lines(out: &mut String, node: &NodeContext, indent: &str) {
    object_list(out, &node.objects, indent);
}

fn object_list(out: &mut String, objects: &[ObjectEntry], indent: &str) {
    if objects.is_empty() {
        let _ = writeln!(out, "{indent}(no objects seen here yet)");
    }
    for o in objects {
        let captions = if o.captions.is_empty() {
            "no caption".to_owned()
        } else {
            o.captions.join("; ")
        };
        let _ = writeln!(out, "{indent}- [{}] {}: {}", o.id, o.class, captions);
    }
}

/// The belief prompt for a node (endpoint, or junction with its endpoints' evidence).
pub fn node_belief(goal: &Goal, node: &NodeContext) -> Vec<Message> {
    let mut t = String::new();
    let _ = writeln!(t, "Goal: find {}.", goal.describe());
    place_line(&mut t, node);
    if node.bev_png.is_some() {
        let _ = writeln!(
            t,
            "The image is a bird's-eye map around this place; the numbers on it are the object ids below."
        );
    }
    evidence_lines(&mut t, node);
    let _ = writeln!(
        t,
        "Think step by step: what kind of area this is, whether the goal is usually found in such an area, \
and whether any listed object is the goal or usually near it."
    );
    let _ = write!(
        t,
        "Then end your answer with one JSON object on its own line:\n\
{{\"belief\": <number from 0 (certainly not here) to 10 (certainly here)>, \"reason\": \"<one sentence>\", \
\"object_ids\": [<ids of listed objects that support your belief>]}}"
    );
    conversation(t, node.bev_png.iter(), goal)
}

/// The line that says which node a belief prompt is about, and what kind of place.
fn place_line(t: &mut String, node: &NodeContext) {
    let place = match node.kind {
        NodeKind::Endpoint => "a dead end of the map, such as a room or an alcove",
        NodeKind::Junction => "a junction where corridors or rooms meet",
    };
    let _ = writeln!(t, "Place: node {}, {place}.", node.node_id);
}

/// A node's evidence in a belief prompt: its objects and, for a junction, its
/// endpoints with the beliefs they received.
fn evidence_lines(t: &mut String, node: &NodeContext) {
    let _ = writeln!(t, "Objects at this place (id, class, captions):");
    object_lines(t, node, "");
    if node.kind == NodeKind::Junction && !node.endpoints.is_empty() {
        let _ = writeln!(
            t,
            "Places one step away from this junction, with the belief each received:"
        );
        for e in &node.endpoints {
            let belief = e.belief_tenths.map_or("not asked".to_owned(), |b| {
                format!("{:.1}/10", f64::from(b) / 10.0)
            });
            let _ = writeln!(t, "  * node {} (belief {belief}):", e.context.node_id);
            object_lines(t, &e.context, "    ");
        }
    }
}

/// The belief prompt for several nodes at once: one answer scores them all. The
/// pictures follow in the order of the nodes that have one, and the text says which
/// node each belongs to.
pub fn node_beliefs(goal: &Goal, nodes: &[NodeContext]) -> Vec<Message> {
    let mut t = String::new();
    let _ = writeln!(t, "Goal: find {}.", goal.describe());
    let _ = writeln!(
        t,
        "Below are {} places of the robot's map. Judge each one on its own evidence.",
        nodes.len()
    );
    let pictured: Vec<u64> = nodes
        .iter()
        .filter(|n| n.bev_png.is_some())
        .map(|n| n.node_id)
        .collect();
    match pictured.as_slice() {
        [] => {}
        [one] => {
            let _ = writeln!(
                t,
                "The image is a bird's-eye map around node {one}; the numbers on it are object ids."
            );
        }
        many => {
            let _ = writeln!(
                t,
                "The images are bird's-eye maps around nodes {}, in that order; the numbers on them are object ids.",
                id_list(many.iter().copied())
            );
        }
    }
    for node in nodes {
        let _ = writeln!(t);
        place_line(&mut t, node);
        evidence_lines(&mut t, node);
    }
    let _ = writeln!(t);
    let _ = writeln!(
        t,
        "Think step by step about each place: what kind of area it is, whether the goal is usually found in such an area, \
and whether any listed object is the goal or usually near it."
    );
    let _ = write!(
        t,
        "Then end your answer with one JSON object on its own line, with exactly one entry for each of the nodes {}:\n\
{{\"beliefs\": [{{\"node\": <node id>, \"belief\": <number from 0 (certainly not here) to 10 (certainly here)>, \
\"reason\": \"<one sentence>\", \"object_ids\": [<ids of that node's listed objects that support the belief>]}}, ...]}}",
        id_list(nodes.iter().map(|n| n.node_id))
    );
    conversation(t, nodes.iter().filter_map(|n| n.bev_png.as_ref()), goal)
}

/// The floor prompt: which floor of the building the goal is likely on, given each
/// floor's digest (objects seen, area seen, frontiers left). One answer scores every
/// floor; it has no pictures.
pub fn floor_beliefs(goal: &Goal, floors: &[FloorContext]) -> Vec<Message> {
    let mut t = String::new();
    let _ = writeln!(t, "Goal: find {}.", goal.describe());
    let _ = writeln!(
        t,
        "The robot is in a building of {} floors. Below is what it has seen on each.",
        floors.len()
    );
    for f in floors {
        let _ = writeln!(t);
        let here = if f.here { " (the robot is here)" } else { "" };
        let state = if f.explored_m2 == 0 {
            "not visited yet".to_owned()
        } else if f.searched {
            format!("{} m2 seen, searched out", f.explored_m2)
        } else {
            format!(
                "{} m2 seen, {} unexplored frontier(s) left",
                f.explored_m2, f.frontiers
            )
        };
        let _ = writeln!(t, "Floor {}{here}: {state}.", f.floor);
        if f.explored_m2 > 0 {
            let _ = writeln!(t, "Objects seen there (id, class, captions):");
            object_list(&mut t, &f.objects, "");
        }
    }
    let _ = writeln!(t);
    let _ = writeln!(
        t,
        "Think step by step about each floor: which rooms its objects suggest, whether the goal is usually found there, \
whether any listed object is the goal, and how much of the floor is still unseen."
    );
    let _ = write!(
        t,
        "Then end your answer with one JSON object on its own line, with exactly one entry for each of the floors {}:\n\
{{\"beliefs\": [{{\"floor\": <floor>, \"belief\": <number from 0 (certainly not on this floor) to 10 (certainly on it)>, \
\"reason\": \"<one sentence>\", \"object_ids\": [<ids of that floor's listed objects that support the belief>]}}, ...]}}",
        id_list(floors.iter().map(|f| f.floor))
    );
    conversation(t, std::iter::empty(), goal)
}

/// The follow-up after a floor answer that left floors out.
pub fn floors_correction(missing: &[u64]) -> Message {
    missing_entries("floors", "beliefs", missing)
}

/// The follow-up after a batch answer that left nodes out or gave unreadable entries
/// for them: the same format, for those nodes only.
pub fn batch_correction(missing: &[u64]) -> Message {
    missing_entries("nodes", "beliefs", missing)
}

/// The follow-up after a batch verification that left candidates out.
pub fn verdicts_correction(missing: &[u64]) -> Message {
    missing_entries("objects", "verdicts", missing)
}

fn missing_entries(noun: &str, list: &str, missing: &[u64]) -> Message {
    Message::text(
        Role::User,
        format!(
            "Your answer has no readable entry for the {noun} {}. Reply again with only the JSON object \
{{\"{list}\": [...]}}, with one entry for each of those {noun}, and nothing else.",
            id_list(missing.iter().copied())
        ),
    )
}

/// Ids as a prompt lists them: `3, 7, 12`.
fn id_list(ids: impl Iterator<Item = u64>) -> String {
    ids.map(|id| id.to_string()).collect::<Vec<_>>().join(", ")
}

/// The lines about one candidate: its class, each view's score and caption, and the
/// objects mapped around it.
fn candidate_lines(t: &mut String, candidate: &CandidateContext) {
    let _ = writeln!(
        t,
        "Candidate: object {} of class \"{}\", seen in {} view(s):",
        candidate.object_id,
        candidate.class,
        candidate.views.len()
    );
    for (k, v) in candidate.views.iter().enumerate() {
        let _ = writeln!(
            t,
            "- view {} (detector score {:.2}): {}",
            k + 1,
            v.score,
            v.caption
        );
    }
    if !candidate.nearby.is_empty() {
        let _ = writeln!(
            t,
            "Objects mapped around it, nearest first (id, class, captions):"
        );
        object_list(t, &candidate.nearby, "");
    }
}

/// The verification prompt for several candidates at once, answered with one verdict
/// each. The views' pictures follow in the order listed, and the text says whose each
/// one is.
pub fn verifications(goal: &Goal, candidates: &[CandidateContext]) -> Vec<Message> {
    let mut t = String::new();
    let _ = writeln!(t, "Goal: find {}.", goal.describe());
    let _ = writeln!(
        t,
        "Below are {} candidate objects. Judge each one on its own views and surroundings.",
        candidates.len()
    );
    let pictured: Vec<String> = candidates
        .iter()
        .flat_map(|c| {
            c.views
                .iter()
                .enumerate()
                .filter(|(_, v)| v.image_png.is_some())
                .map(|(k, _)| format!("object {} view {}", c.object_id, k + 1))
        })
        .collect();
    if !pictured.is_empty() {
        let _ = writeln!(
            t,
            "The images are these views, in this order: {}.",
            pictured.join(", ")
        );
    }
    for c in candidates {
        let _ = writeln!(t);
        candidate_lines(&mut t, c);
    }
    let _ = writeln!(t);
    let _ = write!(
        t,
        "Think step by step: compare each candidate's class, attributes and surroundings with the goal. \
Then end your answer with one JSON object on its own line, with exactly one entry for each of the objects {}:\n\
{{\"verdicts\": [{{\"object\": <object id>, \"is_target\": <true or false>, \"confidence\": <number from 0 to 1>}}, ...]}}",
        id_list(candidates.iter().map(|c| c.object_id))
    );
    conversation(
        t,
        candidates
            .iter()
            .flat_map(|c| c.views.iter().filter_map(|v| v.image_png.as_ref())),
        goal,
    )
}

/// The verification prompt for one candidate object.
pub fn verification(goal: &Goal, candidate: &CandidateContext) -> Vec<Message> {
    let mut t = String::new();
    let _ = writeln!(t, "Goal: find {}.", goal.describe());
    candidate_lines(&mut t, candidate);
    let _ = write!(
        t,
        "Think step by step: compare the candidate's class, attributes and surroundings with the goal. \
Then end your answer with one JSON object on its own line:\n\
{{\"is_target\": <true or false>, \"confidence\": <number from 0 to 1>}}"
    );
    conversation(
        t,
        candidate.views.iter().filter_map(|v| v.image_png.as_ref()),
        goal,
    )
}

/// The system prompt, then the user's text, its pictures and the goal image, if any.
fn conversation<'a>(
    text: String,
    images: impl Iterator<Item = &'a Vec<u8>>,
    goal: &Goal,
) -> Vec<Message> {
    let mut parts = vec![Part::Text(text)];
    parts.extend(images.map(|png| Part::ImagePng(png.clone())));
    if let Goal::Image { png, .. } = goal {
        parts.push(Part::Text("The goal image:".into()));
        parts.push(Part::ImagePng(png.clone()));
    }
    vec![
        Message::text(Role::System, SYSTEM),
        Message {
            role: Role::User,
            parts,
        },
    ]
}

/// The follow-up after an answer that could not be read.
pub fn correction(problem: &str) -> Message {
    Message::text(
        Role::User,
        format!(
            "Your answer could not be read ({problem}). Reply again with only the JSON object, in exactly the format asked for, and nothing else."
        ),
    )
}

/// A conversation as plain text (images as their size), for logs and snapshots.
pub fn render(messages: &[Message]) -> String {
    let mut out = String::new();
    for m in messages {
        let role = match m.role {
            Role::System => "system",
            Role::User => "user",
            Role::Assistant => "assistant",
        };
        let _ = writeln!(out, "### {role}");
        for p in &m.parts {
            match p {
                Part::Text(t) => {
                    let _ = writeln!(out, "{t}");
                }
                Part::ImagePng(b) => {
                    let _ = writeln!(out, "<image/png, {} bytes>", b.len());
                }
            }
        }
    }
    out
}
