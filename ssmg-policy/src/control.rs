//! Controllers: from the base pose and a lookahead point to a command.

use nalgebra::Point2;

use crate::PolicyError;
use crate::driver::{Action, Command, Pose2, Velocity};

/// The local controller: the next command toward a lookahead point on the planned path.
///
/// Implement it to bring another local planner (the paper uses a learned point-goal
/// policy; a real base may use its own). [`DiscreteController`] and [`PurePursuit`]
/// are the geometric ones.
pub trait Controller {
    /// The next command toward `lookahead_in_world`.
    fn command(&mut self, base_in_world: &Pose2, lookahead_in_world: Point2<f64>) -> Command;

    /// One step of a spin in place (counter-clockwise), for looking around.
    fn spin_step(&mut self) -> Command {
        Command::Discrete(Action::TurnLeft)
    }

    /// A command that turns toward a point without moving (to bring it into view).
    fn face(&mut self, base_in_world: &Pose2, point_in_world: Point2<f64>) -> Command {
        if base_in_world.bearing_to(point_in_world) >= 0.0 {
            Command::Discrete(Action::TurnLeft)
        } else {
            Command::Discrete(Action::TurnRight)
        }
    }
}

impl<T: Controller + ?Sized> Controller for &mut T {
    fn command(&mut self, base_in_world: &Pose2, lookahead_in_world: Point2<f64>) -> Command {
        (**self).command(base_in_world, lookahead_in_world)
    }
    fn spin_step(&mut self) -> Command {
        (**self).spin_step()
    }
    fn face(&mut self, base_in_world: &Pose2, point_in_world: Point2<f64>) -> Command {
        (**self).face(base_in_world, point_in_world)
    }
}

impl<T: Controller + ?Sized> Controller for Box<T> {
    fn command(&mut self, base_in_world: &Pose2, lookahead_in_world: Point2<f64>) -> Command {
        (**self).command(base_in_world, lookahead_in_world)
    }
    fn spin_step(&mut self) -> Command {
        (**self).spin_step()
    }
    fn face(&mut self, base_in_world: &Pose2, point_in_world: Point2<f64>) -> Command {
        (**self).face(base_in_world, point_in_world)
    }
}

/// Discrete actions: turn toward the lookahead point while it is off the heading by
/// more than the tolerance, else step forward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteController {
    /// Largest heading error that still moves forward. The default, 16°, is just over
    /// half a 30° turn, so the heading error after turning is always within it.
    pub heading_tolerance_rad: f64,
}

impl Default for DiscreteController {
    fn default() -> Self {
        Self {
            heading_tolerance_rad: 16f64.to_radians(),
        }
    }
}

impl DiscreteController {
    /// A controller with a checked tolerance (0 to π).
    pub fn new(heading_tolerance_rad: f64) -> Result<Self, PolicyError> {
        if heading_tolerance_rad.is_finite()
            && (0.0..=std::f64::consts::PI).contains(&heading_tolerance_rad)
        {
            Ok(Self {
                heading_tolerance_rad,
            })
        } else {
            Err(PolicyError::InvalidConfig(format!(
                "heading tolerance {heading_tolerance_rad} rad"
            )))
        }
    }
}

impl Controller for DiscreteController {
    fn command(&mut self, base_in_world: &Pose2, lookahead_in_world: Point2<f64>) -> Command {
        let e = base_in_world.bearing_to(lookahead_in_world);
        if !e.is_finite() {
            return Command::Discrete(Action::Stop);
        }
        if e > self.heading_tolerance_rad {
            Command::Discrete(Action::TurnLeft)
        } else if e < -self.heading_tolerance_rad {
            Command::Discrete(Action::TurnRight)
        } else {
            Command::Discrete(Action::Forward)
        }
    }
}

/// Pure pursuit for a unicycle base: the arc through the lookahead point, curvature
/// `2 sin(α) / L` (α the bearing, L the distance), at a speed that slows with the
/// bearing; beyond `rotate_in_place_rad` it turns in place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PurePursuit {
    /// Top forward speed, m/s.
    pub max_speed_mps: f64,
    /// Top turn rate, rad/s.
    pub max_turn_rate_radps: f64,
    /// Bearing beyond which the base turns in place.
    pub rotate_in_place_rad: f64,
}

impl Default for PurePursuit {
    fn default() -> Self {
        Self {
            max_speed_mps: 0.5,
            max_turn_rate_radps: 1.0,
            rotate_in_place_rad: std::f64::consts::FRAC_PI_2,
        }
    }
}

impl PurePursuit {
    /// The command for a pose and a lookahead point, as a velocity.
    pub fn velocity(&self, base_in_world: &Pose2, lookahead_in_world: Point2<f64>) -> Velocity {
        let alpha = base_in_world.bearing_to(lookahead_in_world);
        let l = (lookahead_in_world - base_in_world.position()).norm();
        if !(alpha.is_finite() && l.is_finite()) || l < 1e-6 {
            return Velocity::default();
        }
        let w_max = self.max_turn_rate_radps;
        if alpha.abs() > self.rotate_in_place_rad {
            return Velocity {
                v_mps: 0.0,
                w_radps: w_max.copysign(alpha),
            };
        }
        let kappa = 2.0 * alpha.sin() / l;
        let mut v = self.max_speed_mps * alpha.cos().max(0.0);
        // Keep the curvature: slow down rather than clip the turn rate.
        if (v * kappa).abs() > w_max {
            v = w_max / kappa.abs();
        }
        Velocity {
            v_mps: v,
            w_radps: (v * kappa).clamp(-w_max, w_max),
        }
    }
}

impl Controller for PurePursuit {
    fn command(&mut self, base_in_world: &Pose2, lookahead_in_world: Point2<f64>) -> Command {
        Command::Velocity(self.velocity(base_in_world, lookahead_in_world))
    }

    fn spin_step(&mut self) -> Command {
        Command::Velocity(Velocity {
            v_mps: 0.0,
            w_radps: self.max_turn_rate_radps,
        })
    }

    fn face(&mut self, base_in_world: &Pose2, point_in_world: Point2<f64>) -> Command {
        let a = base_in_world.bearing_to(point_in_world);
        Command::Velocity(Velocity {
            v_mps: 0.0,
            w_radps: (2.0 * a).clamp(-self.max_turn_rate_radps, self.max_turn_rate_radps),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_turns_toward_the_point_then_goes() {
        let mut c = DiscreteController::default();
        let p = Pose2::new(0.0, 0.0, 0.0);
        assert_eq!(
            c.command(&p, Point2::new(1.0, 0.1)),
            Command::Discrete(Action::Forward)
        );
        assert_eq!(
            c.command(&p, Point2::new(0.0, 1.0)),
            Command::Discrete(Action::TurnLeft)
        );
        assert_eq!(
            c.command(&p, Point2::new(0.0, -1.0)),
            Command::Discrete(Action::TurnRight)
        );
        assert_eq!(
            c.command(&p, Point2::new(f64::NAN, 0.0)),
            Command::Discrete(Action::Stop)
        );
        assert!(DiscreteController::new(-1.0).is_err());
    }

    #[test]
    fn pure_pursuit_arcs_through_the_lookahead_point() {
        let pp = PurePursuit::default();
        let p = Pose2::new(0.0, 0.0, 0.0);
        let v = pp.velocity(&p, Point2::new(1.0, 0.0));
        assert!((v.v_mps - 0.5).abs() < 1e-12 && v.w_radps.abs() < 1e-12);
        // A point up-left: positive turn rate, curvature 2 sin(a) / L.
        let target = Point2::new(1.0, 1.0);
        let v = pp.velocity(&p, target);
        let kappa = 2.0 * (std::f64::consts::FRAC_PI_4).sin() / 2f64.sqrt();
        assert!(v.w_radps > 0.0);
        assert!((v.w_radps / v.v_mps - kappa).abs() < 1e-9);
        // Behind: turn in place.
        let v = pp.velocity(&p, Point2::new(-1.0, 0.1));
        assert!(v.v_mps.abs() < 1e-12);
        assert!(v.w_radps > 0.0);
        assert_eq!(pp.velocity(&p, Point2::new(0.0, 0.0)), Velocity::default());
    }
}
