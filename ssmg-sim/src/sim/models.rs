//! Simulated models behind the real seams: a detector, a captioner and a relevance
//! scorer that look at the rendered frame (through the base's [`Tap`]), and a
//! reasoner that sees only its prompt.

use std::collections::BTreeMap;

use ssmg_map::{
    Captioner, Detection, Detector, InstanceMask, MapError, Observation, PixelBox, RelevanceScorer,
};
use ssmg_vlm::{
    Belief, CandidateContext, FloorContext, Goal, NodeContext, Reasoner, Source, VerdictInput,
    Verification, VlmError,
};

use super::base::Tap;
use super::camera::Render;
use super::commonsense;
use crate::rng::{Rng, hash64};
use crate::world::{RoomType, World};

/// What a detector knows of each instance id: labels, as a trained detector knows the
/// categories it outputs. Built from the world, handed to the perception models only.
#[derive(Debug, Clone)]
pub struct Labels {
    /// Per object id: category, colour, material.
    pub objects: Vec<(String, String, String)>,
    /// Per room index: its type.
    pub rooms: Vec<RoomType>,
}

impl Labels {
    /// The labels of a world.
    pub fn of(world: &World) -> Self {
        Self {
            objects: world
                .objects
                .iter()
                .map(|o| (o.category.clone(), o.color.clone(), o.material.clone()))
                .collect(),
            rooms: world.rooms.iter().map(|r| r.kind).collect(),
        }
    }
}

/// The frame behind an observation: the tap's latest, if it is this observation's.
fn frame_of(tap: &Tap, observation: &Observation) -> Option<std::sync::Arc<Render>> {
    let r = tap.latest()?;
    let (a, b) = (r.depth.data(), observation.frame.depth().data());
    // Same size and the same depth at three places: the same frame.
    let same = a.len() == b.len()
        && !a.is_empty()
        && [0, a.len() / 2, a.len() - 1]
            .iter()
            .all(|&i| a[i].to_bits() == b[i].to_bits());
    same.then_some(r)
}

/// Categories a detector mixes up.
fn confusable(category: &str) -> Option<&'static str> {
    Some(match category {
        "chair" | "sofa" => "armchair",
        "armchair" => "sofa",
        "sink" => "washbasin",
        "washbasin" => "sink",
        "desk" => "dining table",
        "dining table" => "desk",
        "shelf" => "bookshelf",
        "bookshelf" => "shelf",
        "dresser" => "nightstand",
        "washing machine" => "dryer",
        "dryer" => "washing machine",
        _ => return None,
    })
}

/// A detector from the instance image: objects with at least `min_pixels` visible
/// pixels within `max_range_m`; score from visible area and distance; seeded misses
/// and category confusions.
#[derive(Debug, Clone)]
pub struct SimDetector {
    /// Where frames come from.
    pub tap: Tap,
    /// Instance labels.
    pub labels: Labels,
    /// Smallest visible area, pixels (at 640 x 480; scaled with the image).
    pub min_pixels: usize,
    /// Farthest detection, metres.
    pub max_range_m: f32,
    /// Probability of missing a visible object in one frame.
    pub miss_rate: f64,
    /// Probability of reporting a confusable category instead.
    pub confusion_rate: f64,
    /// Seed.
    pub seed: u64,
}

impl SimDetector {
    /// Defaults: 400 pixels, 5 m, 10 % misses, 5 % confusions.
    pub fn new(tap: Tap, labels: Labels, seed: u64) -> Self {
        Self {
            tap,
            labels,
            min_pixels: 400,
            max_range_m: 5.0,
            miss_rate: 0.1,
            confusion_rate: 0.05,
            seed,
        }
    }
}

impl Detector for SimDetector {
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError> {
        let Some(frame) = frame_of(&self.tap, observation) else {
            return Ok(Vec::new());
        };
        let (w, h) = (frame.depth.width(), frame.depth.height());
        let scale = (w * h) as f64 / (640.0 * 480.0);
        let min_px = ((self.min_pixels as f64 * scale) as usize).max(4);
        let mut px: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
        for (i, &id) in frame.ids.iter().enumerate() {
            if (id as usize) < self.labels.objects.len()
                && frame.depth.data()[i] <= self.max_range_m
            {
                px.entry(id).or_default().push(i);
            }
        }
        let pose = observation.frame.world_from_camera().translation.vector;
        let frame_seed = hash64(
            self.seed,
            format!(
                "{:.3} {:.3} {:.3}",
                pose.x,
                pose.y,
                observation.frame.world_from_camera().rotation.angle()
            )
            .as_bytes(),
        );
        let mut out = Vec::new();
        for (id, pixels) in px {
            if pixels.len() < min_px {
                continue;
            }
            let mut rng = Rng::new(hash64(frame_seed, &id.to_le_bytes()));
            if rng.chance(self.miss_rate) {
                continue;
            }
            let (cat, _, _) = &self.labels.objects[id as usize];
            let category = match confusable(cat) {
                Some(other) if rng.chance(self.confusion_rate) => other.to_owned(),
                _ => cat.clone(),
            };
            let mut bits = vec![false; w * h];
            let (mut u0, mut v0, mut u1, mut v1) = (w, h, 0, 0);
            let mut depth_sum = 0.0f32;
            for &i in &pixels {
                bits[i] = true;
                let (u, v) = (i % w, i / w);
                u0 = u0.min(u);
                v0 = v0.min(v);
                u1 = u1.max(u);
                v1 = v1.max(v);
                depth_sum += frame.depth.data()[i];
            }
            let mean_depth = depth_sum / pixels.len() as f32;
            let area = pixels.len() as f32 / (w * h) as f32;
            let score = ((0.5 + 2.0 * area.sqrt()) * (1.0 - mean_depth / (2.0 * self.max_range_m)))
                .clamp(0.05, 0.99);
            out.push(Detection {
                bbox: PixelBox {
                    u_min: u0,
                    v_min: v0,
                    u_max: u1,
                    v_max: v1,
                },
                score,
                category,
                mask: InstanceMask::new(w, h, bits)?,
            });
        }
        Ok(out)
    }
}

/// Captions from the frame: a region's main object ("a red wooden chair"), the whole
/// view's room and objects ("a kitchen with a sink, a stove and a red kettle").
#[derive(Debug, Clone)]
pub struct SimCaptioner {
    /// Where frames come from.
    pub tap: Tap,
    /// Instance labels.
    pub labels: Labels,
}

impl SimCaptioner {
    fn phrase(&self, id: u32) -> Option<String> {
        self.labels
            .objects
            .get(id as usize)
            .map(|(c, col, m)| format!("a {col} {m} {c}"))
    }
}

impl Captioner for SimCaptioner {
    fn caption(&mut self, observation: &Observation) -> Result<String, MapError> {
        let Some(frame) = frame_of(&self.tap, observation) else {
            return Ok("a room".into());
        };
        Ok(view_caption(&frame, &self.labels, 3))
    }

    fn caption_region(
        &mut self,
        observation: &Observation,
        region: &PixelBox,
    ) -> Result<String, MapError> {
        let Some(frame) = frame_of(&self.tap, observation) else {
            return Ok("something".into());
        };
        let w = frame.depth.width();
        let mut count: BTreeMap<u32, usize> = BTreeMap::new();
        for v in region.v_min..=region.v_max.min(frame.depth.height().saturating_sub(1)) {
            for u in region.u_min..=region.u_max.min(w.saturating_sub(1)) {
                let id = frame.ids[v * w + u];
                if (id as usize) < self.labels.objects.len() {
                    *count.entry(id).or_default() += 1;
                }
            }
        }
        let main = count
            .into_iter()
            .max_by_key(|(id, n)| (*n, std::cmp::Reverse(*id)))
            .map(|(id, _)| id);
        let room = dominant_room(&frame, &self.labels);
        let Some(phrase) = main.and_then(|id| self.phrase(id)) else {
            return Ok("something".into());
        };
        // The other objects in view, largest first: the context a captioning model
        // would mention ("... near a whiteboard and a chair").
        let mut others: BTreeMap<u32, usize> = BTreeMap::new();
        for &id in &frame.ids {
            if (id as usize) < self.labels.objects.len() && Some(id) != main {
                *others.entry(id).or_default() += 1;
            }
        }
        let mut others: Vec<(u32, usize)> = others.into_iter().filter(|(_, n)| *n >= 20).collect();
        others.sort_by_key(|(id, n)| (std::cmp::Reverse(*n), *id));
        let near: Vec<String> = others
            .iter()
            .filter_map(|(id, _)| {
                self.labels
                    .objects
                    .get(*id as usize)
                    .map(|(c, _, _)| format!("a {c}"))
            })
            .take(3)
            .collect();
        let mut out = phrase;
        if let Some(r) = room {
            out.push_str(" in a ");
            out.push_str(r.name());
        }
        if !near.is_empty() {
            out.push_str(", near ");
            out.push_str(&near.join(" and "));
        }
        Ok(out)
    }
}

fn dominant_room(frame: &Render, labels: &Labels) -> Option<RoomType> {
    let mut count: BTreeMap<u16, usize> = BTreeMap::new();
    for &r in &frame.rooms {
        if usize::from(r) < labels.rooms.len() {
            *count.entry(r).or_default() += 1;
        }
    }
    count
        .into_iter()
        .max_by_key(|(r, n)| (*n, std::cmp::Reverse(*r)))
        .and_then(|(r, _)| labels.rooms.get(usize::from(r)).copied())
}

/// "a kitchen with a sink, a stove and a red kettle": the room and up to `max` objects
/// by visible area.
pub(crate) fn view_caption(frame: &Render, labels: &Labels, max: usize) -> String {
    let mut count: BTreeMap<u32, usize> = BTreeMap::new();
    for &id in &frame.ids {
        if (id as usize) < labels.objects.len() {
            *count.entry(id).or_default() += 1;
        }
    }
    let mut seen: Vec<(u32, usize)> = count.into_iter().filter(|(_, n)| *n >= 50).collect();
    seen.sort_by_key(|(id, n)| (std::cmp::Reverse(*n), *id));
    let phrases: Vec<String> = seen
        .iter()
        .take(max)
        .filter_map(|(id, _)| {
            labels.objects.get(*id as usize).map(|(c, col, m)| {
                if *col == "white" || *col == "black" {
                    format!("a {col} {c}")
                } else {
                    format!("a {col} {m} {c}")
                }
            })
        })
        .collect();
    let room = dominant_room(frame, labels).map_or("room", RoomType::name);
    match phrases.len() {
        0 => format!("a {room}"),
        1 => format!("a {room} with {}", phrases[0]),
        n => format!(
            "a {room} with {} and {}",
            phrases[..n - 1].join(", "),
            phrases[n - 1]
        ),
    }
}

/// Image-text relevance for the value map: high when the target category is in view
/// (by visible area), else the commonsense likelihood of the target in the room seen.
#[derive(Debug, Clone)]
pub struct SimScorer {
    /// Where frames come from.
    pub tap: Tap,
    /// Instance labels.
    pub labels: Labels,
}

impl RelevanceScorer for SimScorer {
    fn score(&mut self, observation: &Observation, text: &str) -> Result<f32, MapError> {
        let Some(frame) = frame_of(&self.tap, observation) else {
            return Ok(0.0);
        };
        let Some(target) = commonsense::category_in(text) else {
            return Ok(0.0);
        };
        let n = frame
            .ids
            .iter()
            .filter(|&&id| {
                self.labels
                    .objects
                    .get(id as usize)
                    .is_some_and(|(c, _, _)| c == target)
            })
            .count();
        let area = n as f32 / frame.ids.len().max(1) as f32;
        let prior = dominant_room(&frame, &self.labels)
            .map_or(0.05, |r| commonsense::likelihood(target, r)) as f32;
        Ok(if n > 0 {
            (0.6 + 4.0 * area).min(1.0)
        } else {
            0.4 * prior
        })
    }
}

// The area seen at which a floor's evidence counts for half against even odds.
const FLOOR_HALF_SEEN_M2: f64 = 100.0;

/// How good the simulated reasoner is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReasonerQuality {
    /// Standard deviation of the noise on beliefs (0 to 10 scale).
    pub belief_noise: f64,
    /// Probability a verification verdict is flipped.
    pub verify_error: f64,
}

impl ReasonerQuality {
    /// A good model (the default).
    pub const STRONG: Self = Self {
        belief_noise: 0.8,
        verify_error: 0.03,
    };
    /// A weaker one.
    pub const WEAK: Self = Self {
        belief_noise: 2.5,
        verify_error: 0.15,
    };
    /// A perfect one (no noise).
    pub const ORACLE: Self = Self {
        belief_noise: 0.0,
        verify_error: 0.0,
    };
}

/// A reasoner that decides only from the prompt it is given (objects, captions, the
/// goal) and its own commonsense table, with seeded noise that depends on the prompt:
/// the same prompt gets the same answer. It holds no reference to any world.
#[derive(Debug, Clone)]
pub struct SimReasoner {
    /// Seed of the noise.
    pub seed: u64,
    /// Quality.
    pub quality: ReasonerQuality,
    /// Nodes or candidates one question may carry ([`Reasoner::batch_limit`]). A
    /// batch is answered item by item, exactly as single questions are: the simulation
    /// does not model what a long prompt costs a real model in accuracy.
    pub batch_size: usize,
}

impl SimReasoner {
    /// A reasoner of this quality and seed that asks about one node at a time.
    pub const fn new(seed: u64, quality: ReasonerQuality) -> Self {
        Self {
            seed,
            quality,
            batch_size: 1,
        }
    }
}

/// The target category and the words that single out the instance.
/// The room names and other object categories a description or image goal mentions
/// besides its target.
fn goal_context(goal: &Goal, target: Option<&str>) -> (Vec<String>, Vec<String>) {
    let text = match goal {
        Goal::Object { .. } => return (Vec::new(), Vec::new()),
        Goal::Description { text } => text.to_ascii_lowercase(),
        Goal::Image { caption, .. } => caption.clone().unwrap_or_default().to_ascii_lowercase(),
    };
    let rooms = crate::world::RoomType::ALL
        .iter()
        .map(|r| r.name())
        .filter(|n| *n != "room" && text.contains(&format!(" {n}")))
        .map(str::to_owned)
        .take(1)
        .collect();
    let mut rest = text.clone();
    if let Some(t) = target
        && let Some(at) = rest.find(t)
    {
        rest.replace_range(at..at + t.len(), "");
    }
    let context = commonsense::known_categories()
        .into_iter()
        .filter(|c| Some(*c) != target && rest.contains(c))
        .map(str::to_owned)
        .collect();
    (rooms, context)
}

fn read_goal(goal: &Goal) -> (Option<&'static str>, Vec<String>) {
    let text = match goal {
        Goal::Object { category } => return (commonsense::category_in(category), Vec::new()),
        Goal::Description { text } => text.clone(),
        Goal::Image { caption, .. } => caption.clone().unwrap_or_default(),
    };
    let cat = commonsense::category_in(&text);
    // The words before the category name in the goal's first phrase: colour, material.
    let first = text.to_ascii_lowercase();
    let words: Vec<String> = cat
        .and_then(|c| {
            first.find(c).map(|k| {
                first[..k]
                    .split_whitespace()
                    .rev()
                    .take(2)
                    .map(str::to_owned)
                    .collect()
            })
        })
        .unwrap_or_default();
    (
        cat,
        words
            .into_iter()
            .filter(|w| !["a", "an", "the"].contains(&w.as_str()))
            .collect(),
    )
}

/// For a description, the other instances of `world` that the simulated verifier's
/// rule accepts as readily as `target`, given views that show each instance, its room
/// and the objects in that room: the goal's category, its colour and material words,
/// the room it names, and one of the other objects it names in the same room. Empty
/// for a category goal (every instance is a target) and for a picture, whose room and
/// objects are what one viewpoint saw, not the target's room.
pub(crate) fn look_alikes(world: &World, goal: &Goal, target: u32) -> Vec<u32> {
    if !matches!(goal, Goal::Description { .. }) {
        return Vec::new();
    }
    let (category, words) = read_goal(goal);
    let Some(category) = category else {
        return Vec::new();
    };
    let (rooms, context) = goal_context(goal, Some(category));
    let room_kind = |room: usize| world.rooms.get(room).map(|r| r.kind.name());
    world
        .objects
        .iter()
        .filter(|o| o.id != target && o.category == category)
        .filter(|o| words.iter().all(|w| *w == o.color || *w == o.material))
        .filter(|o| rooms.iter().all(|r| room_kind(o.room) == Some(r.as_str())))
        .filter(|o| {
            context.is_empty()
                || world
                    .objects
                    .iter()
                    .any(|p| p.id != o.id && p.room == o.room && context.contains(&p.category))
        })
        .map(|o| o.id)
        .collect()
}

impl SimReasoner {
    fn floor_evidence(target: &str, words: &[String], floor: &FloorContext) -> f64 {
        if floor.explored_m2 == 0 {
            return 5.0;
        }
        let own: Vec<(&str, &[String])> = floor
            .objects
            .iter()
            .map(|o| (o.class.as_str(), o.captions.as_slice()))
            .collect();
        if own.iter().any(|(c, _)| *c == target) {
            return Self::evidence(target, words, &own);
        }
        if floor.searched {
            return 0.5;
        }
        let best_room = own
            .iter()
            .flat_map(|(c, _)| commonsense::rooms_suggested_by(c))
            .filter(|(_, p)| *p >= 0.5)
            .map(|(r, _)| commonsense::likelihood(target, r))
            .fold(0.0, f64::max);
        let absent = 1.0 + 7.0 * best_room;
        let seen = f64::from(floor.explored_m2);
        5.0 + (absent - 5.0) * seen / (seen + FLOOR_HALF_SEEN_M2)
    }

    fn noise(&self, key: &[u8]) -> f64 {
        Rng::new(hash64(self.seed, key)).normal() * self.quality.belief_noise
    }

    fn evidence(target: &str, words: &[String], classes: &[(&str, &[String])]) -> f64 {
        if let Some(best) = classes
            .iter()
            .filter(|(c, _)| *c == target)
            .map(|(_, caps)| {
                words
                    .iter()
                    .filter(|w| caps.iter().any(|cap| cap.contains(w.as_str())))
                    .count()
            })
            .max()
        {
            return if words.is_empty() || best == words.len() {
                9.5
            } else {
                7.0 + best as f64
            };
        }
        // Which room do these objects suggest, and how likely is the target there?
        let mut rooms: BTreeMap<RoomType, f64> = BTreeMap::new();
        for (c, _) in classes {
            for (r, p) in commonsense::rooms_suggested_by(c) {
                *rooms.entry(r).or_default() += p;
            }
        }
        let total: f64 = rooms.values().sum();
        if total <= 0.0 {
            return 3.0;
        }
        let p: f64 = rooms
            .iter()
            .map(|(r, w)| w / total * commonsense::likelihood(target, *r))
            .sum();
        1.0 + 7.0 * p
    }
}

impl Reasoner for SimReasoner {
    fn batch_limit(&self) -> usize {
        self.batch_size.max(1)
    }

    /// Its verdict reads the class and the captions (and draws its error from them).
    fn verdict_input(&self) -> VerdictInput {
        VerdictInput::Captions
    }

    /// Per floor, from its digest alone: a floor never visited is even odds (5); one
    /// whose objects include the target's category scores as a node holding it would
    /// (7 to 9.5 by how many of the goal's words its captions say); otherwise the
    /// rooms its objects suggest (1 + 7 x the best room's likelihood of the target,
    /// by the commonsense table), pulled toward 5 while much of the floor is unseen
    /// (weight `seen / (seen + 100 m2)`), and 0.5 once the floor is searched out.
    /// The same seeded noise as node beliefs.
    fn floor_beliefs(
        &mut self,
        goal: &Goal,
        floors: &[FloorContext],
    ) -> Result<Vec<Belief>, VlmError> {
        let (target, words) = read_goal(goal);
        Ok(floors
            .iter()
            .map(|f| {
                let value = target.map_or(5.0, |t| Self::floor_evidence(t, &words, f));
                let key = format!("floor {:?} {}", goal.id(), f.digest());
                let value = value + self.noise(key.as_bytes());
                Belief {
                    value: value.clamp(0.0, 10.0),
                    reason: format!(
                        "{} kinds of object seen on floor {}",
                        f.objects.len(),
                        f.floor
                    ),
                    object_ids: Vec::new(),
                    source: Source::Model,
                    clamped: !(0.0..=10.0).contains(&value),
                }
            })
            .collect())
    }

    fn node_belief(&mut self, goal: &Goal, node: &NodeContext) -> Result<Belief, VlmError> {
        let (target, words) = read_goal(goal);
        let Some(target) = target else {
            return Ok(Belief {
                value: 5.0,
                reason: "I cannot tell what the goal is".into(),
                object_ids: Vec::new(),
                source: Source::Model,
                clamped: false,
            });
        };
        let own: Vec<(&str, &[String])> = node
            .objects
            .iter()
            .map(|o| (o.class.as_str(), o.captions.as_slice()))
            .collect();
        let mut value = Self::evidence(target, &words, &own);
        if !node.endpoints.is_empty() {
            let best_endpoint = node
                .endpoints
                .iter()
                .map(|e| {
                    e.belief_tenths.map_or_else(
                        || {
                            let objs: Vec<(&str, &[String])> = e
                                .context
                                .objects
                                .iter()
                                .map(|o| (o.class.as_str(), o.captions.as_slice()))
                                .collect();
                            Self::evidence(target, &words, &objs)
                        },
                        |t| f64::from(t) / 10.0,
                    )
                })
                .fold(0.0, f64::max);
            value = value.max(0.3 * value + 0.7 * best_endpoint);
        }
        let key = format!("belief {:?} {}", goal.id(), node.digest());
        let value = value + self.noise(key.as_bytes());
        let cited: Vec<u64> = node
            .objects
            .iter()
            .filter(|o| o.class == target)
            .map(|o| o.id)
            .collect();
        Ok(Belief {
            value: value.clamp(0.0, 10.0),
            reason: format!(
                "{} objects here; looking for a {target}",
                node.objects.len()
            ),
            object_ids: cited,
            source: Source::Model,
            clamped: !(0.0..=10.0).contains(&value),
        })
    }

    /// Yes when the candidate's class is the goal's category, its views' captions
    /// say the colour and material words the goal puts before it, and, for a
    /// description or a picture, the room the goal names and at least one of the
    /// other objects it names are evidenced: by the views' captions, or by the
    /// objects mapped around the candidate ([`CandidateContext::nearby`]: one of
    /// those classes, or a room its captions name). Captions are read as substrings.
    /// The verdict is then flipped with probability `verify_error`, drawn from the
    /// prompt (the same prompt, the same answer).
    fn verify(
        &mut self,
        goal: &Goal,
        candidate: &CandidateContext,
    ) -> Result<Verification, VlmError> {
        let (target, words) = read_goal(goal);
        let class_ok = target.is_some_and(|t| t == candidate.class);
        let said = |w: &str| candidate.views.iter().any(|v| v.caption.contains(w));
        let words_ok = words.iter().all(|w| said(w));
        // Context that tells instances apart: the room and the other objects the goal
        // names. A candidate must show the room and at least one of those objects when
        // the goal names any (its views may not show all of them). The objects mapped
        // around it count as a model told of them would read them: a neighbour's
        // class is a neighbour, a room its captions name is the room.
        let (rooms, context) = goal_context(goal, target);
        let room_around = |r: &str| {
            candidate
                .nearby
                .iter()
                .any(|o| o.captions.iter().any(|c| c.contains(r)))
        };
        let next_to = |c: &str| candidate.nearby.iter().any(|o| o.class == c);
        let room_ok = rooms.iter().all(|r| said(r) || room_around(r));
        let context_ok = context.is_empty() || context.iter().any(|c| said(c) || next_to(c));
        let mut verdict = class_ok && words_ok && room_ok && context_ok;
        let key = format!(
            "verify {:?} {} {}{}",
            goal.id(),
            candidate.object_id,
            candidate
                .views
                .iter()
                .map(|v| v.caption.as_str())
                .collect::<Vec<_>>()
                .join("|"),
            // Without neighbours, the key of a prompt that had none before.
            if candidate.nearby.is_empty() {
                String::new()
            } else {
                format!(" around {}", candidate.nearby_digest())
            }
        );
        if Rng::new(hash64(self.seed, key.as_bytes())).chance(self.quality.verify_error) {
            verdict = !verdict;
        }
        Ok(Verification {
            is_target: verdict,
            confidence: if verdict { 0.85 } else { 0.8 },
            source: Source::Model,
        })
    }
}
