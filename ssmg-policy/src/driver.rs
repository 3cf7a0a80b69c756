//! The robot side: what the navigator sees and what it asks the base to do.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::Observation;
use ssmg_plan::FloorLink;

use crate::PolicyError;

/// A discrete action (Habitat's action space).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Action {
    /// Move forward one step (0.25 m by default).
    Forward,
    /// Turn left (counter-clockwise) one step (30° by default).
    TurnLeft,
    /// Turn right one step.
    TurnRight,
    /// End the subtask here.
    Stop,
}

/// A velocity command for a wheeled (unicycle) base.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Velocity {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Turn rate, rad/s, counter-clockwise positive.
    pub w_radps: f64,
}

/// What the navigator asks of the base for one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Command {
    /// A discrete action.
    Discrete(Action),
    /// A velocity to hold for one control period.
    Velocity(Velocity),
}

impl Command {
    /// Whether this ends the subtask.
    pub const fn is_stop(&self) -> bool {
        matches!(self, Self::Discrete(Action::Stop))
    }

    /// Whether this turns the base where it stands: a discrete turn, or a velocity
    /// with a turn rate and no forward speed.
    pub fn turns_in_place(&self) -> bool {
        match self {
            Self::Discrete(a) => matches!(a, Action::TurnLeft | Action::TurnRight),
            Self::Velocity(v) => v.v_mps.abs() <= f64::EPSILON && v.w_radps.abs() > f64::EPSILON,
        }
    }
}

/// A planar pose of the base in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// Metres.
    pub x_m: f64,
    /// Metres.
    pub y_m: f64,
    /// Heading, counter-clockwise from +x.
    pub yaw_rad: f64,
}

impl Pose2 {
    /// A pose.
    pub const fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self { x_m, y_m, yaw_rad }
    }

    /// The position.
    pub const fn position(&self) -> Point2<f64> {
        Point2::new(self.x_m, self.y_m)
    }

    /// Whether every component is finite.
    pub const fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.yaw_rad.is_finite()
    }

    /// The bearing of a point relative to the heading, in (-π, π].
    pub fn bearing_to(&self, point_in_world: Point2<f64>) -> f64 {
        let d = point_in_world - self.position();
        wrap_angle(d.y.atan2(d.x) - self.yaw_rad)
    }
}

/// An angle wrapped to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI;
    if r <= -std::f64::consts::PI { r + t } else { r }
}

/// One step's sensing: the RGB-D observation (depth, intrinsics and
/// `world_from_camera` live in its frame) and the base pose.
#[derive(Debug, Clone)]
pub struct DriverObservation {
    /// Colour and posed depth.
    pub observation: Observation,
    /// The base pose in the world frame (the frame of the floor it is on).
    pub base_in_world: Pose2,
    /// The floor the base is on (0 for a base of one floor).
    pub floor: usize,
}

impl DriverObservation {
    /// An observation on floor 0.
    pub const fn new(observation: Observation, base_in_world: Pose2) -> Self {
        Self {
            observation,
            base_in_world,
            floor: 0,
        }
    }
}

/// A robot base with an RGB-D camera: the seam between the navigator and a simulator
/// or real hardware.
///
/// Implement it for your robot: `observe` returns the latest synchronised RGB-D frame
/// with its camera pose and the base pose, `act` executes one command (a discrete
/// action, or a velocity for one control period) and returns when it is done. A base
/// in a building of several floors also reports its floor (in each observation) and
/// the links between floors, and takes a link when asked (the provided methods
/// describe one floor).
pub trait Driver {
    /// The latest observation.
    fn observe(&mut self) -> Result<DriverObservation, PolicyError>;

    /// Executes one command.
    fn act(&mut self, command: &Command) -> Result<(), PolicyError>;

    /// The links (stairs, lifts) between the building's floors as the base knows
    /// them, ends in each floor's frame, and their traversal in `steps` of the
    /// budget ([`FloorLink::cost_m`] is the path length that counts as). None by
    /// default: one floor.
    fn floor_links(&self) -> Vec<FloorLinkInfo> {
        Vec::new()
    }

    /// Takes link `link` (an index into [`Driver::floor_links`]) from its end on the
    /// base's floor, where the base must stand (within [`LINK_REACH_M`]): the base is
    /// then at the other end, on the other floor, facing as before. Returns what it
    /// did; a base of one floor refuses.
    fn take_link(&mut self, link: usize) -> Result<LinkOutcome, PolicyError> {
        let _ = link;
        Ok(LinkOutcome::Refused(LinkRefusal::NoLinks))
    }
}

/// How near a link's end a base must stand to take it, metres.
pub const LINK_REACH_M: f64 = 0.5;

/// A link between floors as a base reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FloorLinkInfo {
    /// The ends and the path length a traversal counts as.
    pub link: FloorLink,
    /// The traversal's time, steps of the budget.
    pub steps: u32,
}

/// What taking a link did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinkOutcome {
    /// The base is on floor `floor`, after `steps` steps.
    Taken {
        /// The floor it is on now.
        floor: usize,
        /// The steps the traversal took.
        steps: u32,
    },
    /// Nothing happened.
    Refused(LinkRefusal),
}

/// Why a base did not take a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum LinkRefusal {
    /// The base knows of no links.
    NoLinks,
    /// No link has that index.
    NoSuchLink,
    /// The link has no end on the base's floor.
    NotOnThisFloor,
    /// The base stands farther than [`LINK_REACH_M`] from the link's end.
    TooFar,
}

impl std::fmt::Display for LinkRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::NoLinks => "the base knows of no links between floors",
            Self::NoSuchLink => "no link has that index",
            Self::NotOnThisFloor => "the link has no end on the base's floor",
            Self::TooFar => "the base is not at the link's end",
        })
    }
}

impl<T: Driver + ?Sized> Driver for &mut T {
    fn observe(&mut self) -> Result<DriverObservation, PolicyError> {
        (**self).observe()
    }
    fn act(&mut self, command: &Command) -> Result<(), PolicyError> {
        (**self).act(command)
    }
    fn floor_links(&self) -> Vec<FloorLinkInfo> {
        (**self).floor_links()
    }
    fn take_link(&mut self, link: usize) -> Result<LinkOutcome, PolicyError> {
        (**self).take_link(link)
    }
}

impl<T: Driver + ?Sized> Driver for Box<T> {
    fn observe(&mut self) -> Result<DriverObservation, PolicyError> {
        (**self).observe()
    }
    fn act(&mut self, command: &Command) -> Result<(), PolicyError> {
        (**self).act(command)
    }
    fn floor_links(&self) -> Vec<FloorLinkInfo> {
        (**self).floor_links()
    }
    fn take_link(&mut self, link: usize) -> Result<LinkOutcome, PolicyError> {
        (**self).take_link(link)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turns_in_place_are_turns_without_forward_motion() {
        let v = |v_mps, w_radps| Command::Velocity(Velocity { v_mps, w_radps });
        for (c, turns) in [
            (Command::Discrete(Action::TurnLeft), true),
            (Command::Discrete(Action::TurnRight), true),
            (Command::Discrete(Action::Forward), false),
            (Command::Discrete(Action::Stop), false),
            (v(0.0, 1.0), true),
            (v(0.0, -0.3), true),
            (v(0.2, 1.0), false),
            (v(0.0, 0.0), false),
            (v(f64::NAN, 1.0), false),
        ] {
            assert_eq!(c.turns_in_place(), turns, "{c:?}");
        }
    }

    #[test]
    fn wrap_angle_lands_in_the_half_open_interval() {
        use std::f64::consts::PI;
        for (a, w) in [
            (0.0, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (2.5 * PI, 0.5 * PI),
            (-0.5 * PI, -0.5 * PI),
        ] {
            assert!(
                (wrap_angle(a) - w).abs() < 1e-12,
                "{a} -> {} not {w}",
                wrap_angle(a)
            );
        }
    }

    #[test]
    fn bearing_is_relative_to_the_heading() {
        let p = Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2);
        assert!((p.bearing_to(Point2::new(1.0, 2.0))).abs() < 1e-12);
        assert!((p.bearing_to(Point2::new(0.0, 1.0)) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
