//! Retrieval: on a new goal, look the target up in memory and verify same-category
//! candidates with the reasoner, best view first; without a match, explore (or
//! revisit, when nothing is left to explore). Verification also serves the other
//! stages: a new same-category detection is verified as it appears.

use std::collections::BTreeMap;

use ssmg_graph::Memory;
use ssmg_map::{ObjectId, ObjectInstance, ObjectMap, ObjectView};
use ssmg_vlm::{
    CandidateContext, CandidateView, Goal, ObjectEntry, VerdictInput, Verification, VlmError,
};

use super::ask::{Asking, cost_a_question};
use super::floors::Building;
use super::sight::Sight;
use super::spins::Spins;
use super::targets::Targets;
use super::verdicts::{Judgement, MAX_VERIFY_ERRORS, Verdicts, add_views, read_digest};
use super::view::View;
use super::{
    Decision, NavEvent, NavGoal, Navigator, RecoveryDetail, RecoveryKind, Stage, StageReason,
    Target,
};
use crate::StopRule;

/// A candidate waiting for its next verdict (`reverify_after_steps`) is asked at once
/// when the robot is within this distance of it, metres ...
const CLOSE_M: f64 = 3.0;

/// ... and at most half as far as at the last verdict: views from near tell what far
/// ones could not, and a robot that waits for them may have turned away by then.
fn came_closer(then_m: f64, now_m: f64) -> bool {
    now_m <= CLOSE_M && now_m < then_m / 2.0
}

/// An instance at least this share of whose voxels another category's holds ...
const OUTVOTED_SHARE: f32 = 0.5;

/// ... with at least this many times its detections is that other object, labelled
/// by a detector's occasional confusion ([`ObjectMap::outvoted_by`]).
const OUTVOTED_RATIO: f32 = 3.0;

/// Objects of a candidate's memory whose centres lie within this distance of its
/// centre, metres, with no wall of that memory's map between, are shown with it: a
/// description's "next to the sofa" is the room's object nearest the target, most
/// often within a few metres ...
const NEARBY_M: f64 = 3.0;

/// ... at most this many, nearest first.
const MAX_NEARBY: usize = 6;

/// For a description, whose neighbour is the room's object nearest the target at
/// whatever distance, this far, metres: in the large rooms of office maps that object
/// lay 3.5 to 11 m from the target in 11 of 17 failures traced (docs/research/README.md).
/// Not for a picture: the objects it names are what one viewpoint saw, and any one of
/// them around a wrong instance reads as a match.
const DESCRIBED_NEARBY_M: f64 = 6.0;

/// How far around a candidate the objects shown with it may lie for `goal`, metres.
pub(super) const fn nearby_radius_m(goal: &Goal) -> f64 {
    match goal {
        Goal::Description { .. } => DESCRIBED_NEARBY_M,
        _ => NEARBY_M,
    }
}

/// The objects of `memory` around `o` that a verification shows with it
/// ([`CandidateContext::nearby`]): other categories' instances within `within_m`
/// ([`nearby_radius_m`]) that `o` sees past the walls of the memory's map, at most
/// [`MAX_NEARBY`], nearest first, each with its best view's caption. Instances of
/// `o`'s own category and those a detector's confusion made ([`candidates`]) say
/// nothing about where `o` is.
pub(super) fn nearby(memory: &Memory, o: &ObjectInstance, within_m: f64) -> Vec<ObjectEntry> {
    let objects = memory.objects();
    let centre = o.centroid_xy();
    let mut near: Vec<(f64, &ObjectInstance)> = objects
        .iter()
        .filter(|p| p.id() != o.id() && p.category() != o.category())
        .map(|p| ((p.centroid_xy() - centre).norm(), p))
        .filter(|(d, _)| *d <= within_m)
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.id().cmp(&b.1.id())));
    near.into_iter()
        .map(|(_, p)| p)
        .filter(|p| {
            objects
                .outvoted_by(p.id(), OUTVOTED_SHARE, OUTVOTED_RATIO)
                .is_none()
        })
        .filter(|p| {
            Sight::of(objects, p)
                .and_from(o)
                .seen_from(memory.occupancy(), centre)
        })
        .take(MAX_NEARBY)
        .map(|p| ObjectEntry {
            id: u64::from(p.id().0),
            class: p.category().to_owned(),
            captions: p
                .best_view()
                .map(|v| v.caption.clone())
                .filter(|c| !c.is_empty())
                .into_iter()
                .collect(),
        })
        .collect()
}

/// The instances of `category` in `objects` that may be the goal's: those whose
/// voxels another category's instance does not hold with far more detections. A
/// detector that now and then calls a shelf a bookshelf leaves a bookshelf on the
/// shelf's voxels; a category goal's verifier reads the category it is given, so
/// only the votes can tell.
pub(super) fn candidates<'a>(
    objects: &'a ObjectMap,
    category: &'a str,
) -> impl Iterator<Item = &'a ObjectInstance> {
    objects.of_category(category).filter(|o| {
        objects
            .outvoted_by(o.id(), OUTVOTED_SHARE, OUTVOTED_RATIO)
            .is_none()
    })
}

/// The retrieval stage's hold on the navigator: verification (on this floor and,
/// from their kept views, on others), the building it reads for the way to another
/// floor, and the spins, for a first look around ([`Navigator::retrieving`]).
pub(super) struct Retrieval<'a> {
    pub(super) verifying: Verifying<'a>,
    pub(super) building: Building<'a>,
    pub(super) spins: &'a mut Spins,
}

impl Retrieval<'_> {
    /// This step's decision: the object verified in memory ([`Decision::HeadFor`]),
    /// another floor's ([`Decision::Leave`]), or exploring (revisiting, when nothing
    /// is left to explore).
    pub(super) fn decide(&mut self, goal: &NavGoal) -> Decision {
        let view = self.verifying.view;
        let keeps_memory = view.config.variant.keeps_memory();
        if keeps_memory && let Some(object) = self.verifying.verify_candidates(goal, usize::MAX, 0)
        {
            return Decision::HeadFor(object, StageReason::MemoryMatch { object });
        }
        if keeps_memory && let Some((leaving, object)) = self.verify_elsewhere(goal) {
            let reason = StageReason::TargetOnFloor {
                floor: leaving.to,
                object,
            };
            return Decision::Leave(leaving, reason);
        }
        if keeps_memory && let Some(leaving) = self.floor_with_match(goal) {
            return Decision::Leave(leaving, StageReason::MatchOnFloor { floor: leaving.to });
        }
        if !view.frontier_points(self.verifying.targets).is_empty() {
            // A first look around where most of the robot's surroundings are unknown
            // (a fresh start: the camera has only seen ahead).
            if view.unknown_fraction_around(2.0) > 0.5 {
                self.spins
                    .queue(view.pose.position(), view.config.spin_turns);
            }
            Decision::Switch(Stage::Exploring, StageReason::NoMatchFrontiersRemain)
        } else if view.config.variant.revisits() {
            Decision::Switch(Stage::Revisiting, StageReason::NoMatchNothingToExplore)
        } else {
            Decision::Switch(Stage::Exploring, StageReason::NoMatch)
        }
    }
}

impl Navigator {
    /// The retrieval stage's parts, split off the rest.
    pub(super) fn retrieving(&mut self) -> Retrieval<'_> {
        let (view, s) = self.split();
        Retrieval {
            verifying: Verifying {
                view,
                verdicts: s.verdicts,
                targets: s.targets,
                asking: s.asking,
                resume: s.resume,
            },
            building: Building {
                view,
                floors: s.floors,
                search: s.search,
            },
            spins: s.spins,
        }
    }

    /// Verification's parts, split off the rest.
    pub(super) fn verifying(&mut self) -> Verifying<'_> {
        let (view, s) = self.split();
        Verifying {
            view,
            verdicts: s.verdicts,
            targets: s.targets,
            asking: s.asking,
            resume: s.resume,
        }
    }
}

/// Verification's hold on the navigator: the verdicts it keeps, the reasoner it
/// asks, the targets it reads (and drops when a stop is not confirmed), and a view of
/// the rest ([`Navigator::verifying`]). Retrieval, the other stages' check for a
/// newly verified detection and the stop's confirmation all verify through it.
pub(super) struct Verifying<'a> {
    pub(super) view: View<'a>,
    pub(super) verdicts: &'a mut Verdicts,
    pub(super) targets: &'a mut Targets,
    pub(super) asking: Asking<'a>,
    /// The stage a stop not confirmed goes back to.
    pub(super) resume: Stage,
}

impl Verifying<'_> {
    /// Verifies unjudged same-category objects, and changed ones judged at least
    /// `patience` steps ago, best view first, at most `limit` of them, in batches of
    /// the reasoner's size; the first verified one.
    pub(super) fn verify_candidates(
        &mut self,
        goal: &NavGoal,
        limit: usize,
        patience: u32,
    ) -> Option<ObjectId> {
        let input = self.asking.reasoner.verdict_input();
        let steps = self.view.step;
        let patient = |o: &ObjectInstance| {
            self.verdicts.get(o.id()).is_none_or(|j| {
                steps >= j.at_step().saturating_add(patience)
                    || came_closer(j.distance_m(), self.view.distance_to(o))
            })
        };
        let here = self.view.floor;
        let within_m = nearby_radius_m(&goal.goal);
        // Each candidate's surroundings are listed once: what decides whether it
        // awaits a verdict is what it is asked on.
        let (cands, waiting): (Vec<Listed>, Vec<Listed>) =
            candidates(self.view.memory.objects(), &goal.category)
                .filter(|o| !self.targets.is_blocked(Target::Object(o.id())))
                .map(|o| (o, nearby(self.view.memory, o, within_m)))
                .filter(|(o, near)| self.verdicts.awaits(o, near, input))
                .partition(|(o, _)| patient(o));
        for (o, _) in waiting {
            let views = o.views().iter().map(candidate_view);
            self.verdicts.keep_waiting(here, o.id(), views);
        }
        // Any instance is the goal of a category: the nearest is asked about first,
        // so the first verified is the nearest verified. A description or a picture
        // names one instance, and the best view tells it best.
        let mut cands = if matches!(goal.goal, Goal::Object { .. }) && cands.len() > 1 {
            let mut by_distance: Vec<(f32, Listed)> = cands
                .into_iter()
                .map(|c| (self.view.path_to_m(c.0), c))
                .collect();
            by_distance.sort_by(|(da, (a, _)), (db, (b, _))| {
                da.total_cmp(db)
                    .then(best_score(b).total_cmp(&best_score(a)))
                    .then(a.id().cmp(&b.id()))
            });
            by_distance
                .into_iter()
                .take(limit)
                .map(|(_, c)| Candidate::of(c, input))
                .collect()
        } else {
            ranked(cands, input, limit)
        };
        for c in &mut cands {
            let waited = self.verdicts.take_waited(here, c.id);
            add_views(&mut c.context.views, waited.into_iter().flatten());
        }
        let skip_verification =
            matches!(goal.goal, Goal::Object { .. }) && !self.view.config.verify_object_goals;
        if skip_verification {
            return cands.first().map(|c| c.id);
        }
        let size = self.asking.reasoner.batch_limit().max(1);
        for batch in cands.chunks(size) {
            // With the budget spent, the detector's category is the verdict, as
            // without a reasoning model.
            if !self
                .asking
                .may_ask(self.view.config, self.targets.current())
            {
                return batch.first().map(|c| c.id);
            }
            // The first positive verdict wins. A later positive one is not kept as
            // judged: were the winner given up, it is asked about again, as it would
            // have been one question at a time.
            let verified = self.judge_batch(goal, here, batch);
            if let Some((&first, later)) = verified.split_first() {
                for id in later {
                    self.verdicts.forget(*id);
                }
                if let Some(c) = batch.iter().find(|c| c.id == first) {
                    self.verdicts.keep_yes_views(first, c.context.views.clone());
                }
                return Some(first);
            }
        }
        None
    }

    /// Asks the reasoner about one batch of candidates of `floor`'s memory (the
    /// question counted) and keeps each verdict in that floor's record ([`Self::judge`]);
    /// the candidates verified the target, in the batch's order.
    pub(super) fn judge_batch(
        &mut self,
        goal: &NavGoal,
        floor: usize,
        batch: &[Candidate],
    ) -> Vec<ObjectId> {
        let contexts: Vec<CandidateContext> = batch.iter().map(|c| c.context.clone()).collect();
        let answers = self.asking.reasoner.verify_many(&goal.goal, &contexts);
        self.asking.asked.verifications += u32::from(cost_a_question(&answers, |v| v.source));
        batch
            .iter()
            .zip(answers)
            .filter_map(|(c, answer)| self.judge(floor, c.id, c.digests, answer).then_some(c.id))
            .collect()
    }

    /// Before a stop at the target object `id`: a second verdict, when its views have
    /// changed since the one that made it the target, on the views of that verdict
    /// and those kept since together (the object's kept views are its best-scored,
    /// and close ones can push out the far ones that showed its room). A verdict's
    /// error is drawn afresh on other views, and two in a row are seldom both
    /// wrong. `None` to stop;
    /// otherwise the decision to go on, the object released (not blocked: asked about
    /// again when its views change). No verdict on record (the detector's word, a
    /// spent budget, an object since merged), unchanged views, or a failed question:
    /// the earlier verdict stands.
    pub(super) fn confirm_stop(&mut self, goal: &NavGoal, id: ObjectId) -> Option<Decision> {
        if self.view.config.experimental.stop_rule == StopRule::FirstYes {
            return None;
        }
        let views_then = self.verdicts.get(id)?.views_digest();
        let objects = self.view.memory.objects();
        let obj = objects.get(objects.resolve(id)?)?;
        let views = obj.views_digest();
        if obj.id() != id || views == views_then {
            return None;
        }
        let within_m = nearby_radius_m(&goal.goal);
        let mut context = candidate_context(obj, nearby(self.view.memory, obj, within_m));
        let read = read_digest(obj, &context.nearby, self.asking.reasoner.verdict_input());
        add_views(&mut context.views, self.verdicts.yes_views(id).cloned());
        if !self
            .asking
            .may_ask(self.view.config, self.targets.current())
        {
            return None;
        }
        let answers =
            (self.asking.reasoner).verify_many(&goal.goal, std::slice::from_ref(&context));
        self.asking.asked.verifications += u32::from(cost_a_question(&answers, |v| v.source));
        let answer = answers.into_iter().next()?;
        let failed = answer.is_err();
        if self.judge(self.view.floor, id, [views, read], answer) || failed {
            return None;
        }
        self.targets.drop_current();
        Some(Decision::Switch(
            self.resume,
            StageReason::NotConfirmed { object: id },
        ))
    }

    /// [`View::distance_to`] object `id` of `floor`'s memory: infinite on another
    /// floor, or for an id the memory no longer holds.
    fn distance_on(&self, floor: usize, id: ObjectId) -> f64 {
        let objects = self.view.memory.objects();
        (floor == self.view.floor)
            .then(|| objects.get(id).map(|o| self.view.distance_to(o)))
            .flatten()
            .unwrap_or(f64::INFINITY)
    }

    /// The verdicts on `floor`'s candidates in this subtask: the robot's floor's, or
    /// those kept for a floor it has been on or judges from afar.
    pub(super) fn verdicts_on(&mut self, floor: usize) -> &mut BTreeMap<ObjectId, Judgement> {
        self.verdicts.record(floor, self.view.floor)
    }

    /// Keeps the reasoner's verdict on candidate `id` of `floor`'s memory (its views
    /// digest and the digest of what the verdict was read from) in that floor's record;
    /// whether it is the target. Without a reasoning model the detector's category is
    /// the verdict; a failure counts toward giving the candidate up.
    pub(super) fn judge(
        &mut self,
        floor: usize,
        id: ObjectId,
        [views, read]: [u64; 2],
        answer: Result<Verification, VlmError>,
    ) -> bool {
        match answer {
            Ok(v) => {
                self.asking.events.events.push(NavEvent::Verification {
                    step: self.view.step,
                    floor,
                    object: id,
                    is_target: v.is_target,
                    confidence: v.confidence,
                });
                let at_step = self.view.step;
                let from_m = self.distance_on(floor, id);
                let yes = v.is_target && v.confidence >= self.view.config.min_verify_confidence;
                self.verdicts_on(floor)
                    .insert(id, Judgement::answered([views, read], at_step, from_m, yes));
                yes
            }
            Err(VlmError::NoModel) => true,
            Err(e) => {
                let at_step = self.view.step;
                let record = self.verdicts_on(floor);
                let errors = record.get(&id).map_or(0, Judgement::errors) + 1;
                record.insert(id, Judgement::failed(errors, at_step));
                self.asking.events.recovery(
                    RecoveryKind::ReasonerFailed,
                    Some(Target::Object(id)),
                    RecoveryDetail::VerificationFailed {
                        errors,
                        limit: MAX_VERIFY_ERRORS,
                        error: e.to_string(),
                    },
                );
                false
            }
        }
    }
}

fn best_score(o: &ObjectInstance) -> f32 {
    o.best_view().map_or(0.0, |v| v.score)
}

/// A candidate as it is asked about: its id, the digests its verdict is kept with
/// ([`Judgement`]), and what the reasoner sees of it.
pub(super) struct Candidate {
    pub(super) id: ObjectId,
    digests: [u64; 2],
    context: CandidateContext,
}

/// A candidate instance with the objects shown around it ([`nearby`]).
pub(super) type Listed<'a> = (&'a ObjectInstance, Vec<ObjectEntry>);

/// The first `limit` of `cands` in the order they are asked about: best view first,
/// then by id.
pub(super) fn ranked(mut cands: Vec<Listed>, input: VerdictInput, limit: usize) -> Vec<Candidate> {
    cands.sort_by(|(a, _), (b, _)| {
        best_score(b)
            .total_cmp(&best_score(a))
            .then(a.id().cmp(&b.id()))
    });
    cands
        .into_iter()
        .take(limit)
        .map(|c| Candidate::of(c, input))
        .collect()
}

impl Candidate {
    fn of((o, nearby): Listed, input: VerdictInput) -> Self {
        let read = read_digest(o, &nearby, input);
        Self {
            id: o.id(),
            digests: [o.views_digest(), read],
            context: candidate_context(o, nearby),
        }
    }
}

/// What the reasoner sees of a candidate: its class, its kept views and the objects
/// around it (`nearby`, [`nearby`]).
fn candidate_context(o: &ObjectInstance, nearby: Vec<ObjectEntry>) -> CandidateContext {
    CandidateContext {
        object_id: u64::from(o.id().0),
        class: o.category().to_owned(),
        views: o.views().iter().map(candidate_view).collect(),
        nearby,
    }
}

/// A kept view as the reasoner sees it.
fn candidate_view(v: &ObjectView) -> CandidateView {
    CandidateView {
        caption: v.caption.clone(),
        image_png: v.image_png.clone(),
        score: v.score,
    }
}

#[cfg(test)]
mod tests {
    use glam::Vec3;
    use nalgebra::{Isometry3, Point2};
    use proptest::prelude::*;
    use ssmg_map::{CellState, FuseOutcome, GridSpec, ObjectMapConfig};
    use ssmg_vlm::Source;

    use super::*;
    use crate::Pose2;
    use crate::testing::ScriptedReasoner;

    fn block(at_x: f32) -> Vec<Vec3> {
        (0..216)
            .map(|k| {
                Vec3::new(
                    at_x + (k % 6) as f32 * 0.04,
                    (k / 6 % 6) as f32 * 0.04,
                    (k / 36) as f32 * 0.04,
                )
            })
            .collect()
    }

    fn fuse(map: &mut ObjectMap, category: &str, at_x: f32, times: usize) {
        for _ in 0..times {
            let view = ObjectView {
                world_from_camera: Isometry3::identity(),
                caption: String::new(),
                score: 0.5,
                image_png: None,
            };
            map.fuse_points(category, &block(at_x), view).unwrap();
        }
    }

    /// A navigator on an 8 x 3 m floor seen free, split by a wall at x 3.0 to 3.2 m,
    /// the robot in the west room.
    fn two_rooms() -> Navigator {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 160, 60).unwrap();
        let state = |p: Point2<f64>| {
            let inside = (0.1..7.9).contains(&p.x) && (0.1..2.9).contains(&p.y);
            let wall = (3.0..3.2).contains(&p.x);
            Some(if inside && !wall {
                CellState::Free
            } else {
                CellState::Occupied
            })
        };
        Navigator::for_tests(spec, state, Pose2::new(0.6, 1.5, 0.0))
    }

    /// A reasoner that verifies a candidate exactly when a toilet is listed around it.
    fn told_by_a_toilet_around() -> Box<dyn ssmg_vlm::Reasoner + Send> {
        Box::new(ScriptedReasoner {
            verify: Box::new(|_, c| {
                Ok(Verification {
                    is_target: c.nearby.iter().any(|o| o.class == "toilet"),
                    confidence: 0.9,
                    source: Source::Model,
                })
            }),
            ..ScriptedReasoner::by_category()
        })
    }

    /// Fuses a view captioned `caption` of a 0.2 m cube of `category` with its corner
    /// at `(x, y)` into the memory.
    fn fuse_cube(
        nav: &mut Navigator,
        category: &str,
        [x, y]: [f32; 2],
        caption: String,
        score: f32,
    ) -> Result<FuseOutcome, ssmg_map::MapError> {
        let points: Vec<Vec3> = (0..125)
            .map(|k| {
                Vec3::new(
                    x + (k % 5) as f32 * 0.05,
                    y + (k / 5 % 5) as f32 * 0.05,
                    (k / 25) as f32 * 0.05,
                )
            })
            .collect();
        let view = ObjectView {
            world_from_camera: Isometry3::identity(),
            caption,
            score,
            image_png: None,
        };
        nav.memory
            .objects_mut()
            .fuse_points(category, &points, view)
    }

    /// Maps a 0.2 m cube of `category` with its corner at `(x, y)`; its id.
    fn place(nav: &mut Navigator, category: &str, x: f32, y: f32) -> ObjectId {
        match fuse_cube(nav, category, [x, y], format!("a {category}"), 0.5) {
            Ok(FuseOutcome::Created(id) | FuseOutcome::Updated(id)) => id,
            Ok(FuseOutcome::Merged { into, .. }) => into,
            other => panic!("{category} at ({x}, {y}): {other:?}"),
        }
    }

    #[test]
    fn a_candidate_is_shown_with_the_objects_around_it_in_its_room_nearest_first() {
        let mut nav = two_rooms();
        let washbasin = place(&mut nav, "washbasin", 1.0, 1.5);
        place(&mut nav, "plant", 0.3, 0.4);
        place(&mut nav, "toilet", 2.2, 1.5);
        // Another washbasin says nothing of where this one is; the lamp is behind
        // the wall; the shelf is too far.
        place(&mut nav, "washbasin", 1.6, 2.3);
        place(&mut nav, "lamp", 3.6, 1.5);
        place(&mut nav, "shelf", 6.5, 1.5);
        let o = nav.memory.objects().get(washbasin).unwrap();
        let shown: Vec<(String, Vec<String>)> = nearby(&nav.memory, o, NEARBY_M)
            .into_iter()
            .map(|e| (e.class, e.captions))
            .collect();
        assert_eq!(
            shown,
            [
                ("toilet".to_owned(), vec!["a toilet".to_owned()]),
                ("plant".to_owned(), vec!["a plant".to_owned()]),
            ]
        );
    }

    #[test]
    fn a_description_shows_a_neighbour_across_a_large_room_a_picture_does_not() {
        let mut nav = two_rooms();
        // The model can tell this washbasin only by the toilet across the room.
        nav.models.reasoner = told_by_a_toilet_around();
        let washbasin = place(&mut nav, "washbasin", 3.4, 1.5);
        place(&mut nav, "toilet", 7.4, 1.5);
        let picture = NavGoal {
            goal: Goal::Image {
                png: Vec::new(),
                caption: Some("a bathroom with a washbasin and a toilet".into()),
            },
            category: "washbasin".into(),
        };
        assert_eq!(
            nav.verifying().verify_candidates(&picture, usize::MAX, 0),
            None
        );
        let described = NavGoal {
            goal: Goal::Description {
                text: "the washbasin in the bathroom, next to the toilet".into(),
            },
            category: "washbasin".into(),
        };
        nav.sub.verdicts = super::super::verdicts::Verdicts::default();
        assert_eq!(
            nav.verifying().verify_candidates(&described, usize::MAX, 0),
            Some(washbasin)
        );
        // 4 m apart: beyond the list of other goals, within a description's.
        let o = nav.memory.objects().get(washbasin).unwrap();
        assert!(nearby(&nav.memory, o, NEARBY_M).is_empty());
        assert_eq!(
            nearby(&nav.memory, o, nearby_radius_m(&described.goal)).len(),
            1
        );
    }

    #[test]
    fn a_verdict_of_no_is_asked_again_once_the_neighbour_a_description_names_is_mapped() {
        let mut nav = two_rooms();
        // The model can tell this washbasin only by the toilet beside it.
        nav.models.reasoner = told_by_a_toilet_around();
        let goal = NavGoal {
            goal: Goal::Description {
                text: "the washbasin next to the toilet".into(),
            },
            category: "washbasin".into(),
        };
        let washbasin = place(&mut nav, "washbasin", 1.0, 1.5);
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 0),
            None
        );
        assert_eq!(nav.sub.asked.verifications, 1);
        // Nothing it reads has changed: no new question.
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 0),
            None
        );
        place(&mut nav, "lamp", 3.6, 1.5);
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 0),
            None
        );
        assert_eq!(nav.sub.asked.verifications, 1, "the lamp is behind a wall");
        place(&mut nav, "toilet", 2.2, 1.5);
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 0),
            Some(washbasin)
        );
        assert_eq!(nav.sub.asked.verifications, 2);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

        #[test]
        fn the_objects_shown_around_a_candidate_are_near_distinct_others_nearest_first(
            spots in proptest::collection::vec((0.2f32..6.8, 0.2f32..2.6, 0usize..4), 1..14),
        ) {
            let mut nav = two_rooms();
            let kinds = ["washbasin", "toilet", "towel", "mirror"];
            for &(x, y, k) in &spots {
                // Clear of the wall (3.0 to 3.2 m) on either side.
                let x = if x < 2.6 { x } else { x + 0.8 };
                place(&mut nav, kinds[k], x, y);
            }
            for o in nav.memory.objects().iter() {
                let shown = nearby(&nav.memory, o, NEARBY_M);
                prop_assert!(shown.len() <= MAX_NEARBY);
                let mut last = 0.0;
                for e in &shown {
                    let id = ObjectId(u32::try_from(e.id).unwrap());
                    prop_assert!(id != o.id());
                    let p = nav.memory.objects().get(id).unwrap();
                    prop_assert_ne!(p.category(), o.category());
                    prop_assert_eq!(p.category(), e.class.as_str());
                    let d = (p.centroid_xy() - o.centroid_xy()).norm();
                    prop_assert!(d <= NEARBY_M && d >= last, "{} at {}", e.class, d);
                    // Never across the wall.
                    let west = |q: Point2<f64>| q.x < 3.1;
                    prop_assert_eq!(west(p.centroid_xy()), west(o.centroid_xy()));
                    last = d;
                }
            }
        }
    }

    #[test]
    fn a_shelf_called_a_bookshelf_now_and_then_is_no_bookshelf_candidate() {
        let mut map = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        fuse(&mut map, "shelf", 0.0, 12);
        fuse(&mut map, "bookshelf", 0.0, 1);
        fuse(&mut map, "bookshelf", 3.0, 2);
        let found: Vec<f32> = candidates(&map, "bookshelf")
            .map(|o| o.centroid().x)
            .collect();
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(found[0] > 2.0, "{found:?}");
        // The shelf itself stays a shelf candidate.
        assert_eq!(candidates(&map, "shelf").count(), 1);
        // Seen as a bookshelf as often as a shelf, it is a bookshelf candidate too.
        fuse(&mut map, "bookshelf", 0.0, 11);
        assert_eq!(candidates(&map, "bookshelf").count(), 2);
    }

    /// A reasoner that verifies a candidate exactly when a view's caption says it
    /// was seen up close.
    fn told_by_a_close_view() -> Box<dyn ssmg_vlm::Reasoner + Send> {
        Box::new(ScriptedReasoner {
            verify: Box::new(|_, c| {
                Ok(Verification {
                    is_target: c.views.iter().any(|v| v.caption.contains("close")),
                    confidence: 0.9,
                    source: Source::Model,
                })
            }),
            ..ScriptedReasoner::by_category()
        })
    }

    /// Adds a view captioned `caption` to the cube [`place`] mapped at `(x, y)`.
    fn see_again(nav: &mut Navigator, category: &str, x: f32, y: f32, caption: &str) {
        let fused = fuse_cube(nav, category, [x, y], caption.into(), 0.9);
        assert!(matches!(fused, Ok(FuseOutcome::Updated(_))), "{fused:?}");
    }

    #[test]
    fn a_waiting_candidate_is_asked_again_at_once_when_the_robot_comes_close() {
        let goal = NavGoal::object("washbasin");
        // Judged no with the robot at `from_x` at step 0, seen up close since, the
        // robot now at `now_x`; 5 of 35 steps waited.
        let judged_then_seen = |from_x: f64, now_x: f64| {
            let mut nav = two_rooms();
            nav.models.reasoner = told_by_a_close_view();
            nav.pose = Pose2::new(from_x, 1.5, 0.0);
            let id = place(&mut nav, "washbasin", 7.0, 1.4);
            assert_eq!(
                nav.verifying().verify_candidates(&goal, usize::MAX, 35),
                None
            );
            assert!(nav.sub.verdicts.is_no(id));
            see_again(&mut nav, "washbasin", 7.0, 1.4, "a washbasin, close");
            nav.sub.steps = 5;
            nav.pose = Pose2::new(now_x, 1.5, 0.0);
            (nav, id)
        };
        // Judged from 6.5 m, now within 3 m and under half as far: asked, and found.
        let (mut nav, id) = judged_then_seen(0.6, 5.2);
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 35),
            Some(id)
        );
        // 3.4 m away: the wait goes on.
        let (mut nav, _) = judged_then_seen(0.6, 3.7);
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 35),
            None
        );
        // Judged from within 3 m, coming no closer than half that: it waits too.
        let (mut nav, id) = judged_then_seen(5.0, 6.0);
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 35),
            None
        );
        // Without a wait it is asked at every change, as before.
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 0),
            Some(id)
        );
    }

    proptest! {
        #[test]
        fn coming_closer_means_near_and_much_nearer_and_nearer_still_counts(
            then_m in 0.0f64..20.0,
            now_m in 0.0f64..20.0,
            nearer in 0.0f64..1.0,
        ) {
            let closer = came_closer(then_m, now_m);
            // Never at or beyond the distance of the last verdict, nor far off.
            prop_assert!(!closer || (now_m < then_m && now_m <= CLOSE_M));
            // Nearer still, or judged from farther, it still counts.
            if closer {
                prop_assert!(came_closer(then_m, now_m * nearer));
                prop_assert!(came_closer(then_m * 2.0, now_m));
            }
            // A candidate judged from another floor counts once the robot is near.
            prop_assert_eq!(came_closer(f64::INFINITY, now_m), now_m <= CLOSE_M);
        }
    }
}
