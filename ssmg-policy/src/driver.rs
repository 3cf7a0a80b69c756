//! The robot side: what the navigator sees and what it asks the base to do.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::Observation;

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
    /// The base pose in the world frame.
    pub base_in_world: Pose2,
}

/// A robot base with an RGB-D camera: the seam between the navigator and a simulator
/// or real hardware.
///
/// Implement it for your robot: `observe` returns the latest synchronised RGB-D frame
/// with its camera pose and the base pose, `act` executes one command (a discrete
/// action, or a velocity for one control period) and returns when it is done.
pub trait Driver {
    /// The latest observation.
    fn observe(&mut self) -> Result<DriverObservation, PolicyError>;

    /// Executes one command.
    fn act(&mut self, command: &Command) -> Result<(), PolicyError>;
}

impl<T: Driver + ?Sized> Driver for &mut T {
    fn observe(&mut self) -> Result<DriverObservation, PolicyError> {
        (**self).observe()
    }
    fn act(&mut self, command: &Command) -> Result<(), PolicyError> {
        (**self).act(command)
    }
}

impl<T: Driver + ?Sized> Driver for Box<T> {
    fn observe(&mut self) -> Result<DriverObservation, PolicyError> {
        (**self).observe()
    }
    fn act(&mut self, command: &Command) -> Result<(), PolicyError> {
        (**self).act(command)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
