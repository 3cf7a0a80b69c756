//! What came of a subtask, typed, for whoever runs the navigator where nobody scores
//! it (a robot): [`SubtaskResult`] ([`crate::Navigator::result`]), kept from the
//! subtask's stage reasons as they happen.

use std::fmt;

use serde::{Deserialize, Serialize};
use ssmg_graph::Memory;
use ssmg_map::ObjectId;

use crate::{StageReason, SubtaskEnd};

/// Why a search ended without the target.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum NotFoundReason {
    /// Every reachable frontier was explored and every candidate place revisited.
    SearchedOut,
    /// No floor was left to search, or none could be reached.
    NoFloorLeft,
    /// The navigator stopped for another reason (its tag).
    Other(String),
}

impl fmt::Display for NotFoundReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SearchedOut => f.write_str("the search ran out of frontiers and candidates"),
            Self::NoFloorLeft => f.write_str("no floor left to search, or none in reach"),
            Self::Other(tag) => write!(f, "stopped ({tag})"),
        }
    }
}

/// How a subtask ended, with what a robot's owner needs to act on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "result", rename_all = "snake_case")]
#[non_exhaustive]
pub enum SubtaskResult {
    /// Stopped at the target.
    Found {
        /// The object in the memory.
        object: ObjectId,
        /// Its category.
        category: String,
        /// Its centre on the floor, in the memory's frame (the node's fixed frame),
        /// metres; `None` when the object has left the memory.
        position_xy: Option<[f64; 2]>,
        /// What made it the target: the reason's tag (`detection_verified`,
        /// `memory_match`, `target_on_floor`), or `in_view` for a stop on the
        /// detector's word at the object.
        accepted_by: String,
    },
    /// Stopped without the target.
    NotFound {
        /// Why the search ended.
        reason: NotFoundReason,
    },
    /// The step budget ran out.
    Budget,
    /// The goal was cancelled before it ended (a new goal, a shutdown).
    Cancelled,
}

impl SubtaskResult {
    /// The result's name, the same everywhere (ROS status, `--json`, Python):
    /// `found`, `not_found`, `budget`, `cancelled`.
    pub const fn tag(&self) -> &'static str {
        match self {
            Self::Found { .. } => "found",
            Self::NotFound { .. } => "not_found",
            Self::Budget => "budget",
            Self::Cancelled => "cancelled",
        }
    }
}

impl fmt::Display for SubtaskResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Found {
                object,
                category,
                position_xy,
                accepted_by,
            } => {
                write!(f, "found {category} (object {})", object.0)?;
                if let Some([x, y]) = position_xy {
                    write!(f, " at ({x:.2}, {y:.2}) m")?;
                }
                write!(f, ", accepted by {accepted_by}")
            }
            Self::NotFound { reason } => write!(f, "not found: {reason}"),
            Self::Budget => f.write_str("step budget exhausted"),
            Self::Cancelled => f.write_str("cancelled"),
        }
    }
}

/// Acceptances kept (the newest): a target is stopped at soon after it is accepted.
const MAX_ACCEPTED: usize = 64;

/// Takes in a subtask's stage reasons as they happen and says how it ended; the
/// navigator keeps one per subtask.
#[derive(Debug, Clone, Default)]
pub(crate) struct ResultTracker {
    last: Option<StageReason>,
    /// The reason that made each object the target, newest last.
    accepted: Vec<(ObjectId, StageReason)>,
}

impl ResultTracker {
    /// Takes in one stage transition's reason.
    pub(crate) fn observe_reason(&mut self, reason: &StageReason) {
        match reason {
            StageReason::MemoryMatch { object }
            | StageReason::DetectionVerified { object }
            | StageReason::TargetOnFloor { object, .. } => {
                self.accepted.push((*object, reason.clone()));
                if self.accepted.len() > MAX_ACCEPTED {
                    self.accepted.remove(0);
                }
            }
            _ => {}
        }
        // A bare stop after the reason the navigator stopped for (a stop the
        // controller called) does not hide that reason.
        if *reason != StageReason::Stopped || self.last.is_none() {
            self.last = Some(reason.clone());
        }
    }

    /// The result of a subtask that ended with `end`, its objects looked up in
    /// `memory`.
    pub(crate) fn result(&self, end: SubtaskEnd, memory: &Memory) -> SubtaskResult {
        if end == SubtaskEnd::BudgetExhausted {
            return SubtaskResult::Budget;
        }
        match &self.last {
            Some(
                StageReason::ReachedInView { object, .. }
                | StageReason::AsCloseAsMapAllows { object },
            ) => {
                let o = memory.objects().get(*object);
                let accepted_by = self
                    .accepted
                    .iter()
                    .rev()
                    .find(|(id, _)| id == object)
                    .map_or("in_view", |(_, r)| r.tag())
                    .to_owned();
                SubtaskResult::Found {
                    object: *object,
                    category: o.map(|o| o.category().to_owned()).unwrap_or_default(),
                    position_xy: o.map(|o| {
                        let c = o.centroid_xy();
                        [c.x, c.y]
                    }),
                    accepted_by,
                }
            }
            Some(
                StageReason::RevisitedAll
                | StageReason::ExploredNotFound
                | StageReason::NoMatchNothingToExplore,
            ) => SubtaskResult::NotFound {
                reason: NotFoundReason::SearchedOut,
            },
            Some(StageReason::NoFloorLeft) => SubtaskResult::NotFound {
                reason: NotFoundReason::NoFloorLeft,
            },
            Some(other) => SubtaskResult::NotFound {
                reason: NotFoundReason::Other(other.tag().to_owned()),
            },
            None => SubtaskResult::NotFound {
                reason: NotFoundReason::Other("stopped".into()),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ssmg_graph::MemoryConfig;
    use ssmg_map::{GridSpec, ObjectView};

    fn tracked(reasons: &[StageReason]) -> ResultTracker {
        let mut t = ResultTracker::default();
        for r in reasons {
            t.observe_reason(r);
        }
        t
    }

    fn memory_with_chair() -> (Memory, ObjectId) {
        let spec = GridSpec::centered(0.05, [0.0, 0.0], 100).unwrap();
        let mut m = Memory::new(spec, MemoryConfig::default()).unwrap();
        let points: Vec<glam::Vec3> = (0..200)
            .map(|i| {
                glam::Vec3::new(
                    1.0 + (i % 10) as f32 * 0.03,
                    2.0 + (i / 10) as f32 * 0.02,
                    0.4,
                )
            })
            .collect();
        let view = ObjectView {
            world_from_camera: nalgebra::Isometry3::identity(),
            caption: String::new(),
            score: 0.9,
            image_png: None,
        };
        let out = m.objects_mut().fuse_points("chair", &points, view).unwrap();
        let ssmg_map::FuseOutcome::Created(id) = out else {
            panic!("{out:?}");
        };
        (m, id)
    }

    #[test]
    fn a_stop_at_a_verified_object_is_found_with_its_place_and_verdict() {
        let (memory, chair) = memory_with_chair();
        let t = tracked(&[
            StageReason::DetectionVerified { object: chair },
            StageReason::ReachedInView {
                object: chair,
                within_m: 0.9,
            },
            StageReason::Stopped,
        ]);
        let r = t.result(SubtaskEnd::Stopped, &memory);
        let SubtaskResult::Found {
            object,
            category,
            position_xy: Some([x, y]),
            accepted_by,
        } = &r
        else {
            panic!("{r:?}");
        };
        assert_eq!(
            (*object, category.as_str(), accepted_by.as_str()),
            (chair, "chair", "detection_verified")
        );
        assert!((x - 1.13).abs() < 0.1 && (y - 2.19).abs() < 0.1, "{x} {y}");
        assert_eq!(r.tag(), "found");
        assert!(r.to_string().starts_with("found chair (object"), "{r}");
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["result"], "found");
        assert_eq!(json["accepted_by"], "detection_verified");
    }

    #[test]
    fn searches_that_end_otherwise_say_how() {
        let (memory, chair) = memory_with_chair();
        let result = |reasons: &[StageReason], end| tracked(reasons).result(end, &memory);
        assert_eq!(
            result(&[StageReason::RevisitedAll], SubtaskEnd::Stopped),
            SubtaskResult::NotFound {
                reason: NotFoundReason::SearchedOut
            }
        );
        assert_eq!(
            result(&[StageReason::NoFloorLeft], SubtaskEnd::Stopped).tag(),
            "not_found"
        );
        // The budget wins whatever came before.
        assert_eq!(
            result(
                &[StageReason::ReachedInView {
                    object: chair,
                    within_m: 0.9
                }],
                SubtaskEnd::BudgetExhausted
            ),
            SubtaskResult::Budget
        );
        // A stop at an object that left the memory is still a find, without a place.
        let gone = ObjectId(9999);
        let r = result(
            &[StageReason::AsCloseAsMapAllows { object: gone }],
            SubtaskEnd::Stopped,
        );
        assert!(
            matches!(&r, SubtaskResult::Found { position_xy: None, accepted_by, .. } if accepted_by == "in_view"),
            "{r:?}"
        );
        let json = serde_json::to_value(SubtaskResult::NotFound {
            reason: NotFoundReason::SearchedOut,
        })
        .unwrap();
        assert_eq!(
            json,
            serde_json::json!({"result": "not_found", "reason": "searched_out"})
        );
        assert_eq!(SubtaskResult::Cancelled.tag(), "cancelled");
    }
}
