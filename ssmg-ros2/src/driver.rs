//! A ROS 2 robot as an [`ssmg_policy::Driver`]: the navigator steps on posed RGB-D
//! frames from DDS and its commands go out as `geometry_msgs/Twist` on `cmd_vel`.
//!
//! A velocity command is one twist (the base holds it until the next). A discrete
//! action becomes a timed twist: forward at `forward_speed_mps` for `forward_m`, or a
//! turn at `turn_speed_radps` through `turn_rad`, repeated at `twist_rate_hz`, then
//! zero. `Stop` is one zero twist. After a command, [`Driver::observe`] waits for a
//! frame newer than the last one it returned, so a step never acts on stale data.

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use ssmg_policy::{Action, Command, Driver, DriverObservation, PolicyError};

use crate::Ros2Error;
use crate::detections::{FrameDetections, TopicDetector};
use crate::node::RosNode;

/// How commands become twists, and how long to wait for a frame.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriverConfig {
    /// A step forward, metres (Habitat's 0.25 m).
    pub forward_m: f64,
    /// A turn, radians (Habitat's 30°).
    pub turn_rad: f64,
    /// Speed of a forward step, m/s.
    pub forward_speed_mps: f64,
    /// Speed of a turn, rad/s.
    pub turn_speed_radps: f64,
    /// How often a timed twist is repeated, Hz.
    pub twist_rate_hz: f64,
    /// Longest wait for a new posed frame before `observe` fails, seconds.
    pub frame_timeout_s: f64,
    /// A navigator step out this long (a model thinking) holds the robot still: zero
    /// twists at `twist_rate_hz` until its command comes, seconds. A base holds the
    /// last twist it was sent; without this it would drive on blind.
    pub hold_after_s: f64,
}

impl Default for DriverConfig {
    fn default() -> Self {
        Self {
            forward_m: 0.25,
            turn_rad: 30f64.to_radians(),
            forward_speed_mps: 0.25,
            turn_speed_radps: 0.5,
            twist_rate_hz: 10.0,
            frame_timeout_s: 5.0,
            hold_after_s: 0.25,
        }
    }
}

impl DriverConfig {
    /// Checks that every value is finite and positive, within reason.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        // Each a range, not just a sign: a rate of 1e-300 Hz is a period no clock holds
        // (Duration::from_secs_f64 panics on it), and a step at 1e-300 m/s never ends.
        for (name, v, min, max) in [
            ("forward_m", self.forward_m, 0.01, 5.0),
            ("turn_rad", self.turn_rad, 0.01, std::f64::consts::PI),
            ("forward_speed_mps", self.forward_speed_mps, 0.01, 5.0),
            ("turn_speed_radps", self.turn_speed_radps, 0.01, 10.0),
            ("twist_rate_hz", self.twist_rate_hz, 0.1, 1000.0),
            ("frame_timeout_s", self.frame_timeout_s, 0.1, 600.0),
            ("hold_after_s", self.hold_after_s, 0.01, 10.0),
        ] {
            if !(v.is_finite() && (min..=max).contains(&v)) {
                return Err(Ros2Error::Config(format!(
                    "{name} {v:?} is not between {min} and {max}"
                )));
            }
        }
        Ok(())
    }
}

/// The node as a driver. Build it with [`RosDriver::new`]; the node is switched to
/// drive mode (it hands its frames over and publishes only what it is asked to).
pub struct RosDriver {
    node: RosNode,
    config: DriverConfig,
    last_stamp_s: Option<f64>,
    detector: Option<TopicDetector>,
}

fn driver_err(e: impl std::fmt::Display) -> PolicyError {
    PolicyError::Driver(e.to_string())
}

impl RosDriver {
    /// A driver over `node`.
    pub fn new(mut node: RosNode, config: DriverConfig) -> Result<Self, Ros2Error> {
        config.validate()?;
        node.drive();
        Ok(Self {
            node,
            config,
            last_stamp_s: None,
            detector: None,
        })
    }

    /// Hands each frame's detections (`perception.detector` in the node's config) to
    /// `detector`, a clone of the navigator's, as the frame is observed.
    #[must_use]
    pub fn with_detector(mut self, detector: TopicDetector) -> Self {
        self.detector = Some(detector);
        self
    }

    /// The node (to publish a navigator's memory, read events and figures).
    pub const fn node(&mut self) -> &mut RosNode {
        &mut self.node
    }

    /// The driver's config.
    pub const fn config(&self) -> &DriverConfig {
        &self.config
    }

    /// Repeats a twist for `seconds`, then sends zero.
    fn timed(&mut self, v_mps: f64, w_radps: f64, seconds: f64) -> Result<(), PolicyError> {
        let end = Instant::now() + Duration::from_secs_f64(seconds);
        let period = Duration::from_secs_f64(1.0 / self.config.twist_rate_hz);
        while Instant::now() < end {
            self.node.send_twist(v_mps, w_radps).map_err(driver_err)?;
            let next = (Instant::now() + period).min(end);
            while Instant::now() < next {
                self.node.spin_once().map_err(driver_err)?;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        self.node.send_twist(0.0, 0.0).map_err(driver_err)
    }
}

impl Driver for RosDriver {
    fn observe(&mut self) -> Result<DriverObservation, PolicyError> {
        let deadline = Instant::now() + Duration::from_secs_f64(self.config.frame_timeout_s);
        loop {
            self.node.spin_once().map_err(driver_err)?;
            if let Some(f) = self.node.take_latest() {
                let newer = self.last_stamp_s.is_none_or(|t| f.stamp_s() > t);
                if let (true, Some(base), Some(observation)) =
                    (newer, f.base_in_world, f.observation())
                {
                    self.last_stamp_s = Some(f.stamp_s());
                    if let Some(d) = &self.detector {
                        d.set(match f.detections {
                            FrameDetections::Boxes(b) => b,
                            FrameDetections::NotRead | FrameDetections::Missing => Vec::new(),
                        });
                    }
                    return Ok(DriverObservation::new(observation, base));
                }
            }
            if Instant::now() >= deadline {
                let why = self
                    .node
                    .drain_events()
                    .last()
                    .map_or_else(|| "no frames".to_owned(), ToString::to_string);
                return Err(PolicyError::Driver(format!(
                    "no new posed frame with a base pose within {} s (last: {why})",
                    self.config.frame_timeout_s
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn act(&mut self, command: &Command) -> Result<(), PolicyError> {
        let c = self.config;
        match *command {
            Command::Velocity(v) => {
                if !(v.v_mps.is_finite() && v.w_radps.is_finite()) {
                    return Err(PolicyError::Driver(format!(
                        "velocity command {v:?} is not finite"
                    )));
                }
                self.node.send_twist(v.v_mps, v.w_radps).map_err(driver_err)
            }
            Command::Discrete(Action::Stop) => self.node.send_twist(0.0, 0.0).map_err(driver_err),
            Command::Discrete(Action::Forward) => {
                self.timed(c.forward_speed_mps, 0.0, c.forward_m / c.forward_speed_mps)
            }
            Command::Discrete(a @ (Action::TurnLeft | Action::TurnRight)) => {
                let sign = if a == Action::TurnLeft { 1.0 } else { -1.0 };
                self.timed(
                    0.0,
                    sign * c.turn_speed_radps,
                    c.turn_rad / c.turn_speed_radps,
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_out_of_range_is_named() {
        assert!(DriverConfig::default().validate().is_ok());
        for (c, field) in [
            (
                DriverConfig {
                    forward_speed_mps: 0.0,
                    ..DriverConfig::default()
                },
                "forward_speed_mps",
            ),
            (
                DriverConfig {
                    turn_rad: f64::NAN,
                    ..DriverConfig::default()
                },
                "turn_rad",
            ),
            (
                DriverConfig {
                    frame_timeout_s: 1e9,
                    ..DriverConfig::default()
                },
                "frame_timeout_s",
            ),
            // Accepted once, then a panic in Duration::from_secs_f64 for a library user.
            (
                DriverConfig {
                    twist_rate_hz: 1e-300,
                    ..DriverConfig::default()
                },
                "twist_rate_hz 1e-300 is not between 0.1 and 1000",
            ),
            (
                DriverConfig {
                    forward_speed_mps: 1e-300,
                    ..DriverConfig::default()
                },
                "forward_speed_mps",
            ),
        ] {
            let e = c.validate().err().map(|e| e.to_string());
            assert!(e.as_deref().is_some_and(|e| e.contains(field)), "{e:?}");
        }
    }
}
