//! Perception: one observation into the maps (occupancy, value, objects), the robot's
//! own footprint, bumps into what the camera did not see, and the planning mask that
//! keeps repeatedly bumped cells out.

use nalgebra::Point2;
use ssmg_map::CellState;

use super::keepout::COLLISION_STEPS;
use super::{NavGoal, Navigator, PerceptionPart, RecoveryDetail, RecoveryKind};
use crate::driver::{DriverObservation, Pose2};

impl Navigator {
    /// A forward step that did not move the robot hit something the map does not
    /// show (too close or too low to see). The cells the disc would have swept into
    /// become occupied: those the camera never saw down to the floor, or, after three
    /// bumps at one place (turns in between do not count), all of them (a bump at a door frame's corner that
    /// the map does show is the disc's geometry; marking cells seen free from afar at
    /// the first bump could close a doorway).
    pub(super) fn note_bump(&mut self, now: Pose2) {
        // A turn between bumps keeps the count: the robot is still where it bumped
        // (bump, bump, turn away and back, bump, bump... never made three in a row).
        let Some(in_a_row) = self.sub.motion.bumped(now) else {
            return;
        };
        let force = in_a_row >= 3;
        let occ = self.memory.occupancy_mut();
        let spec = *occ.spec();
        let r = occ.footprint().inscribed_radius_m();
        let (s, c) = now.yaw_rad.sin_cos();
        let here = now.position();
        // The disc one step ahead (forward steps are longer than this; the first
        // 0.1 m is what it would have swept into).
        let q = Point2::new(now.x_m + c * 0.1, now.y_m + s * 0.1);
        if spec.signed_cell_of(q).is_none() {
            return;
        }
        let (mut marked, mut held) = (0, 0);
        for cell in spec.cells_in_disc(q, r + spec.resolution_m()) {
            let p = spec.cell_center(cell);
            let swept = (p - here).norm() > r;
            let ahead = (p.x - here.x) * c + (p.y - here.y) * s > 0.0;
            if !(swept && ahead) || occ.state(cell) == Some(CellState::Occupied) {
                continue;
            }
            if occ.seen_low(cell) == Some(false) {
                let _ = occ.mark_contact(cell);
                marked += 1;
            } else if force {
                self.sub.keep_outs.hold(p, self.sub.steps);
                held += 1;
            }
        }
        self.recovery(
            RecoveryKind::Bumped,
            self.sub.targets.current(),
            RecoveryDetail::Bumped {
                in_a_row,
                marked,
                held,
                for_steps: COLLISION_STEPS,
            },
        );
    }

    /// Integrates the observation into the maps, then builds this step's planning mask
    /// and the robot's region on it. A model or map that fails is reported and the step
    /// goes on with the maps as they were.
    pub(super) fn perceive(&mut self, obs: &DriverObservation, goal: &NavGoal) {
        let frame = &obs.observation.frame;
        self.hfov_rad = f64::from(frame.intrinsics().hfov_rad());
        match self.memory.occupancy_mut().integrate(frame) {
            Ok(footprint) => {
                match self
                    .models
                    .scorer
                    .score_target(&obs.observation, &goal.category)
                {
                    Ok(score) => {
                        if let Err(e) = self.sub.value.fuse(&footprint, score) {
                            self.perception_failed(PerceptionPart::ValueMap, &e);
                        }
                    }
                    Err(e) => self.perception_failed(PerceptionPart::Scorer, &e),
                }
                self.fuse_detections(obs);
            }
            Err(e) => self.perception_failed(PerceptionPart::Occupancy, &e),
        }
        self.clear_footprint();
        if self.config.variant.uses_graph()
            && self
                .sub
                .steps
                .is_multiple_of(self.config.graph_refresh_steps)
        {
            // The refresh computed this step's navigable mask already.
            self.memory.refresh();
            self.nav = self.memory.free_mask().clone();
        } else {
            self.nav.clone_from(self.memory.occupancy_mut().navigable());
        }
        self.plan_on_mask();
    }

    /// The planning mask and the region built again from the memory's navigable mask,
    /// after evidence behind them was taken back (bumps, keep-outs).
    pub(super) fn replan_from_memory(&mut self) {
        self.nav.clone_from(self.memory.occupancy_mut().navigable());
        self.plan_on_mask();
    }

    /// On this step's navigable mask (in `nav`): the frontier cells kept up to date,
    /// the subtask's kept-out bump points taken out, and the robot's region found.
    pub(super) fn plan_on_mask(&mut self) {
        // Kept up to date here, the frontier cells spare exploring a scan of the
        // whole observed area every step.
        self.memory.occupancy_mut().frontier_cells();
        self.keep_out_collisions();
        self.reach = self.find_reach();
    }

    pub(super) fn fuse_detections(&mut self, obs: &DriverObservation) {
        let detections = match self.models.detector.detect(&obs.observation) {
            Ok(d) => d,
            Err(e) => return self.perception_failed(PerceptionPart::Detector, &e),
        };
        for d in &detections {
            // Without a caption the view still places and counts the object; the
            // failure is reported, not hidden.
            let caption = match self
                .models
                .captioner
                .caption_region(&obs.observation, &d.bbox)
            {
                Ok(c) => c,
                Err(e) => {
                    self.perception_failed(PerceptionPart::Captioner, &e);
                    String::new()
                }
            };
            if let Err(e) =
                self.memory
                    .objects_mut()
                    .fuse_detection(d, &obs.observation.frame, caption, None)
            {
                self.perception_failed(PerceptionPart::ObjectMap, &e);
            }
        }
    }

    fn perception_failed(&mut self, part: PerceptionPart, error: &dyn std::fmt::Display) {
        self.recovery(
            RecoveryKind::PerceptionFailed,
            None,
            RecoveryDetail::Perception {
                part,
                error: error.to_string(),
            },
        );
    }

    /// Cells where the robot kept bumping although the camera saw their floor (a door
    /// frame's corner clipped by a coarse step, say) leave the planning mask, inflated
    /// as the map inflates obstacles, for a while and within this subtask only: written
    /// into the memory, they would narrow doorways for every later subtask.
    pub(super) fn keep_out_collisions(&mut self) {
        let spec = *self.nav.spec();
        let clearance_m =
            self.memory.occupancy().footprint().inscribed_radius_m() + spec.resolution_m() / 2.0;
        for p in self.sub.keep_outs.held_at(self.sub.steps) {
            for cell in spec.cells_in_disc(p, clearance_m) {
                self.nav[cell] = false;
            }
        }
    }

    /// The robot stands on its footprint: unknown cells under it are free (the camera
    /// cannot see the floor at its feet).
    fn clear_footprint(&mut self) {
        if !self.pose.is_finite() {
            return;
        }
        let occ = self.memory.occupancy_mut();
        let spec = *occ.spec();
        let footprint = occ.footprint().clone();
        let here = self.pose.position();
        let under = spec
            .cells_in_disc(here, footprint.circumscribed_radius_m())
            .filter(|&c| {
                // A polygon's cells are those whose centre it covers at the robot's yaw.
                footprint.is_disc()
                    || footprint.near_point(
                        self.pose.yaw_rad,
                        Point2::from(spec.cell_center(c) - here),
                        0.0,
                    )
            });
        for c in under {
            if occ.state(c) == Some(CellState::Unknown) {
                let _ = occ.set_state(c, CellState::Free);
            }
        }
    }
}
