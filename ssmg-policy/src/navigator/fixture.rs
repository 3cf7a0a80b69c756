//! A stage's parts without a navigator, for the stages' unit tests: the memory, the
//! planning mask and region, the pose and each part, owned here and lent to a stage
//! as the navigator's split lends them.

use std::collections::BTreeSet;

use nalgebra::Point2;
use ssmg_graph::Memory;
use ssmg_map::{CellState, Grid, GridSpec, ValueMap};

use super::events::Events;
use super::explore::Exploring;
use super::motion::{Drive, MotionHistory};
use super::order::{Planner, VisitOrder};
use super::region::Reach;
use super::spins::Spins;
use super::targets::Targets;
use super::view::View;
use super::waypoint::Waypoint;
use super::{NavEvent, Stage};
use crate::config::NavigatorConfig;
use crate::control::DiscreteController;
use crate::driver::Pose2;

/// What the view is made of.
pub(super) struct Seen {
    pub(super) config: NavigatorConfig,
    pub(super) memory: Memory,
    pub(super) nav: Grid<bool>,
    pub(super) reach: Option<Reach>,
    pub(super) pose: Pose2,
}

impl Seen {
    /// The view of floor 0 at step 1, with a 79° camera.
    fn view(&self) -> View<'_> {
        View {
            config: &self.config,
            memory: &self.memory,
            nav: &self.nav,
            reach: self.reach.as_ref(),
            pose: self.pose,
            hfov_rad: 79f64.to_radians(),
            floor: 0,
            step: 1,
        }
    }
}

/// What driving is made of.
struct Driving {
    motion: MotionHistory,
    controller: DiscreteController,
    footprint_cells: Option<ssmg_plan::FootprintCells>,
}

impl Driving {
    fn drive(&mut self) -> Drive<'_> {
        Drive {
            motion: &mut self.motion,
            controller: &mut self.controller,
            footprint_cells: &mut self.footprint_cells,
        }
    }
}

/// Everything a moving stage reads or changes, owned.
pub(super) struct Parts {
    pub(super) seen: Seen,
    pub(super) value: ValueMap,
    pub(super) targets: Targets,
    pub(super) spins: Spins,
    pub(super) order: VisitOrder,
    pub(super) events: Vec<NavEvent>,
    pub(super) explored: BTreeSet<usize>,
    driving: Driving,
    solver: ssmg_plan::LongHorizon,
}

impl Parts {
    /// The default configuration over `spec`, each cell set to what `state_at` gives
    /// for its centre (`None` leaves it unseen), the robot at `pose` with the planning
    /// mask and its region made for that map.
    pub(super) fn new(
        spec: GridSpec,
        state_at: impl Fn(Point2<f64>) -> Option<CellState>,
        pose: Pose2,
    ) -> Self {
        let config = NavigatorConfig::default();
        let mut memory = Memory::new(spec, config.memory.clone())
            .unwrap_or_else(|e| panic!("a memory on {spec:?}: {e}"));
        for i in 0..spec.len() {
            let c = spec.cell_at(i);
            if let Some(state) = state_at(spec.cell_center(c)) {
                memory
                    .occupancy_mut()
                    .set_state(c, state)
                    .unwrap_or_else(|e| panic!("cell {c:?}: {e}"));
            }
        }
        let nav = memory.occupancy().navigable_mask();
        let reach = spec
            .cell_of(pose.position())
            .map(|seed| Reach::of(None, &nav, seed, 1));
        Self {
            seen: Seen {
                config,
                memory,
                nav,
                reach,
                pose,
            },
            value: ValueMap::new(spec),
            targets: Targets::default(),
            spins: Spins::default(),
            order: VisitOrder::default(),
            events: Vec::new(),
            explored: BTreeSet::new(),
            driving: Driving {
                motion: MotionHistory::default(),
                controller: DiscreteController::default(),
                footprint_cells: None,
            },
            solver: ssmg_plan::LongHorizon::default(),
        }
    }

    /// The exploring stage over these parts.
    pub(super) fn exploring(&mut self) -> Exploring<'_> {
        Exploring {
            view: self.seen.view(),
            value: &self.value,
            targets: &mut self.targets,
            spins: &mut self.spins,
            drive: self.driving.drive(),
            planner: Planner {
                order: &mut self.order,
                solver: &mut self.solver,
            },
            events: Events {
                events: &mut self.events,
                step: 1,
            },
            explored: &mut self.explored,
        }
    }

    /// The waypoint stage over these parts, falling back to `resume`.
    pub(super) fn waypoint(&mut self, resume: Stage) -> Waypoint<'_> {
        Waypoint {
            view: self.seen.view(),
            targets: &mut self.targets,
            drive: self.driving.drive(),
            events: Events {
                events: &mut self.events,
                step: 1,
            },
            resume,
        }
    }
}
