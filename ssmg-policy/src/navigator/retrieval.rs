//! Retrieval: on a new goal, look the target up in memory and verify same-category
//! candidates with the reasoner, best view first; without a match, explore (or
//! revisit, when nothing is left to explore). Verification also serves the other
//! stages: a new same-category detection is verified as it appears.

use ssmg_map::{ObjectId, ObjectInstance};
use ssmg_vlm::{CandidateContext, CandidateView, Goal, Source, VlmError};

use super::{
    Decision, NavEvent, NavGoal, Navigator, RecoveryDetail, RecoveryKind, Stage, StageReason,
    Target,
};

/// A verdict on a candidate, kept until its views change.
#[derive(Debug, Clone, Copy)]
pub(super) struct Judgement {
    views: u64,
    errors: u32,
}

// Verification errors on one object before it is given up.
const MAX_VERIFY_ERRORS: u32 = 3;

impl Navigator {
    pub(super) fn retrieval(&mut self, goal: &NavGoal) -> Decision {
        if self.config.variant.keeps_memory()
            && let Some(object) = self.verify_candidates(goal, usize::MAX)
        {
            return self.start_waypoint(object, StageReason::MemoryMatch { object });
        }
        if !self.frontier_points().is_empty() {
            // A first look around where most of the robot's surroundings are unknown
            // (a fresh start: the camera has only seen ahead).
            if self.unknown_fraction_around(2.0) > 0.5 {
                self.sub.spun_at.push(self.pose.position());
                self.sub.pending_turns = self.config.spin_turns;
            }
            Decision::Switch(Stage::Exploring, StageReason::NoMatchFrontiersRemain)
        } else if self.config.variant.revisits() {
            Decision::Switch(Stage::Revisiting, StageReason::NoMatchNothingToExplore)
        } else {
            Decision::Switch(Stage::Exploring, StageReason::NoMatch)
        }
    }

    /// Verifies unjudged (or changed) same-category objects, best view first, at most
    /// `limit` questions; the first verified one.
    pub(super) fn verify_candidates(&mut self, goal: &NavGoal, limit: usize) -> Option<ObjectId> {
        let mut cands: Vec<&ObjectInstance> = self
            .memory
            .objects()
            .of_category(&goal.category)
            .filter(|o| !self.sub.blocked.contains(&Target::Object(o.id())))
            .filter(|o| {
                self.sub
                    .judged
                    .get(&o.id())
                    .is_none_or(|j| j.views != o.views_digest() && j.errors < MAX_VERIFY_ERRORS)
            })
            .collect();
        cands.sort_by(|a, b| {
            best_score(b)
                .total_cmp(&best_score(a))
                .then(a.id().cmp(&b.id()))
        });
        let cands: Vec<(ObjectId, u64, CandidateContext)> = cands
            .into_iter()
            .take(limit)
            .map(|o| (o.id(), o.views_digest(), candidate_context(o)))
            .collect();
        let skip_verification =
            matches!(goal.goal, Goal::Object { .. }) && !self.config.verify_object_goals;
        for (id, views, ctx) in cands {
            if skip_verification {
                return Some(id);
            }
            // With the budget spent, the detector's category is the verdict, as
            // without a reasoning model.
            let answer = if self.may_ask() {
                self.models.reasoner.verify(&goal.goal, &ctx)
            } else {
                Err(VlmError::NoModel)
            };
            self.sub.asked.verifications += u32::from(
                matches!(&answer, Ok(v) if v.source != Source::Cache)
                    || matches!(&answer, Err(e) if *e != VlmError::NoModel),
            );
            match answer {
                Ok(v) => {
                    let verdict = v.is_target && v.confidence >= self.config.min_verify_confidence;
                    self.events.push(NavEvent::Verification {
                        step: self.sub.steps,
                        object: id,
                        is_target: v.is_target,
                        confidence: v.confidence,
                    });
                    self.sub.judged.insert(id, Judgement { views, errors: 0 });
                    if verdict {
                        return Some(id);
                    }
                }
                // Without a reasoning model the detector's category is the verdict.
                Err(VlmError::NoModel) => return Some(id),
                Err(e) => {
                    let errors = self.sub.judged.get(&id).map_or(0, |j| j.errors) + 1;
                    self.sub.judged.insert(id, Judgement { views: 0, errors });
                    self.recovery(
                        RecoveryKind::ReasonerFailed,
                        Some(Target::Object(id)),
                        RecoveryDetail::VerificationFailed {
                            errors,
                            limit: MAX_VERIFY_ERRORS,
                            error: e.to_string(),
                        },
                    );
                }
            }
        }
        None
    }
}

fn best_score(o: &ObjectInstance) -> f32 {
    o.best_view().map_or(0.0, |v| v.score)
}

/// What the reasoner sees of a candidate: its class and its kept views.
fn candidate_context(o: &ObjectInstance) -> CandidateContext {
    CandidateContext {
        object_id: u64::from(o.id().0),
        class: o.category().to_owned(),
        views: o
            .views()
            .iter()
            .map(|v| CandidateView {
                caption: v.caption.clone(),
                image_png: v.image_png.clone(),
                score: v.score,
            })
            .collect(),
    }
}
