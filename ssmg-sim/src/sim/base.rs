//! `SimBase`: the policy crate's `Driver` over a world, with Habitat's discrete
//! actions and a unicycle model for velocity commands.

use std::sync::{Arc, Mutex};

use nalgebra::Point2;
use ssmg_map::{DepthFrame, Grid, Observation};
use ssmg_policy::{
    Action, Command, Driver, DriverObservation, FloorLinkInfo, LINK_REACH_M, LinkOutcome,
    LinkRefusal, PolicyError, Pose2,
};

use super::camera::{Camera, Render};
use crate::rng::Rng;
use crate::world::{AGENT_RADIUS_M, World};

/// The last frame the base rendered, shared with the simulated models (they read the
/// instance image of the frame the navigator is looking at, as a detector running on
/// the robot reads the camera's image).
#[derive(Debug, Clone, Default)]
pub struct Tap(Arc<Mutex<Option<Arc<Render>>>>);

impl Tap {
    /// The latest frame, if any.
    pub fn latest(&self) -> Option<Arc<Render>> {
        self.0.lock().ok().and_then(|g| g.clone())
    }

    fn publish(&self, r: Arc<Render>) {
        if let Ok(mut g) = self.0.lock() {
            *g = Some(r);
        }
    }
}

/// Motion and odometry noise (all zero by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseNoise {
    /// Standard deviation of the distance actually moved per forward step, metres.
    pub forward_std_m: f64,
    /// Standard deviation of the angle actually turned per turn, radians.
    pub turn_std_rad: f64,
    /// Standard deviation of the odometry drift added per step (position), metres.
    pub odometry_std_m: f64,
}

/// A forward step's length, metres (Habitat's action space).
pub const FORWARD_M: f64 = 0.25;

/// A simulated wheeled base with an RGB-D camera.
#[derive(Debug, Clone)]
pub struct SimBase {
    world: Arc<World>,
    obstacles: Grid<bool>,
    camera: Camera,
    pose: Pose2,
    drift: [f64; 2],
    noise: BaseNoise,
    rng: Rng,
    tap: Tap,
    /// Forward step, metres (0.25).
    pub forward_m: f64,
    /// Turn step, radians (30°).
    pub turn_rad: f64,
    /// Control period of a velocity command, seconds.
    pub period_s: f64,
    travelled_m: f64,
    refused: u32,
    trajectory: Vec<Pose2>,
    floors: Option<SimFloors>,
    depth_noise: Option<super::DepthNoise>,
}

/// A base's building: the floors' offsets in the merged world it moves in, the links,
/// and its floor.
#[derive(Debug, Clone)]
struct SimFloors {
    offsets: Vec<nalgebra::Vector2<f64>>,
    links: Vec<FloorLinkInfo>,
    floor: usize,
    link_steps: u32,
}

impl SimBase {
    /// A base at `start` (true pose) in a world.
    pub fn new(
        world: Arc<World>,
        camera: Camera,
        start: Pose2,
        noise: BaseNoise,
        seed: u64,
    ) -> Self {
        let obstacles = world.obstacles();
        Self {
            world,
            obstacles,
            camera,
            pose: start,
            drift: [0.0; 2],
            noise,
            rng: Rng::stream(seed, "base"),
            tap: Tap::default(),
            forward_m: FORWARD_M,
            turn_rad: 30f64.to_radians(),
            period_s: 0.25,
            travelled_m: 0.0,
            refused: 0,
            trajectory: vec![start],
            floors: None,
            depth_noise: None,
        }
    }

    /// Gives the camera a real sensor's depth flaws ([`super::DepthNoise`]); `None`
    /// for exact depth (the default).
    pub fn set_depth_noise(&mut self, noise: Option<super::DepthNoise>) {
        self.depth_noise = noise;
    }

    /// A base in a building of several floors, on `floor` at `start` (true pose, in
    /// that floor's frame): it moves in the merged world (see
    /// [`crate::world::Building::merged`]) and reports poses in its floor's frame.
    pub fn in_building(
        building: &crate::world::Building,
        merged: &crate::world::MergedFloors,
        camera: Camera,
        floor: usize,
        start: Pose2,
        noise: BaseNoise,
        seed: u64,
    ) -> Result<Self, PolicyError> {
        let offset = *merged
            .offsets
            .get(floor)
            .ok_or_else(|| PolicyError::Driver(format!("no floor {floor}")))?;
        let start_merged = Pose2::new(start.x_m + offset.x, start.y_m + offset.y, start.yaw_rad);
        let mut base = Self::new(
            Arc::new(merged.world.clone()),
            camera,
            start_merged,
            noise,
            seed,
        );
        let links = building
            .floor_graph()
            .links()
            .iter()
            .zip(building.connectors())
            .map(|(&link, c)| FloorLinkInfo {
                link,
                steps: c.steps,
            })
            .collect();
        base.floors = Some(SimFloors {
            offsets: merged.offsets.clone(),
            links,
            floor,
            link_steps: 0,
        });
        Ok(base)
    }

    /// The floor the base is on (0 outside a building).
    pub fn floor(&self) -> usize {
        self.floors.as_ref().map_or(0, |f| f.floor)
    }

    /// The true pose in the frame of the floor the base is on.
    pub fn pose_in_floor(&self) -> Pose2 {
        let o = self.offset();
        Pose2::new(self.pose.x_m - o.x, self.pose.y_m - o.y, self.pose.yaw_rad)
    }

    /// Steps the links taken so far took.
    pub fn link_steps(&self) -> u32 {
        self.floors.as_ref().map_or(0, |f| f.link_steps)
    }

    fn offset(&self) -> nalgebra::Vector2<f64> {
        self.floors
            .as_ref()
            .and_then(|f| f.offsets.get(f.floor).copied())
            .unwrap_or_else(nalgebra::Vector2::zeros)
    }

    /// The handle the simulated models read frames from.
    pub fn tap(&self) -> Tap {
        self.tap.clone()
    }

    /// The true pose (in a building, in the merged world: see [`SimBase::pose_in_floor`]).
    pub const fn pose(&self) -> Pose2 {
        self.pose
    }

    /// The world.
    pub fn world(&self) -> &Arc<World> {
        &self.world
    }

    /// Distance actually travelled, metres.
    pub const fn travelled_m(&self) -> f64 {
        self.travelled_m
    }

    /// Moves that did not happen because they would have collided.
    pub const fn refused_moves(&self) -> u32 {
        self.refused
    }

    /// Every true pose so far.
    pub fn trajectory(&self) -> &[Pose2] {
        &self.trajectory
    }

    /// Whether the robot's disc at `p` overlaps an obstacle cell of the true map.
    pub fn collides(&self, p: Point2<f64>) -> bool {
        let spec = self.obstacles.spec();
        let res = spec.resolution_m();
        let half = (AGENT_RADIUS_M / res).ceil() as usize + 1;
        // Off the map is a wall: a window clipped by the map's edge collides.
        let Some(window) = spec
            .window_around(p, half)
            .filter(|w| w.width() == 2 * half + 1 && w.height() == 2 * half + 1)
        else {
            return true;
        };
        let o = spec.origin_xy();
        window.cells().any(|c| {
            self.obstacles[c] && {
                let (x0, y0) = (o[0] + c.ix as f64 * res, o[1] + c.iy as f64 * res);
                let q = Point2::new(p.x.clamp(x0, x0 + res), p.y.clamp(y0, y0 + res));
                (p - q).norm() < AGENT_RADIUS_M
            }
        })
    }

    /// Moves along a straight segment in small steps, stopping before a collision;
    /// returns the distance covered.
    fn slide(&mut self, to: Point2<f64>) -> f64 {
        let from = self.pose.position();
        let total = (to - from).norm();
        let n = ((total / 0.02).ceil() as usize).max(1);
        let mut last = from;
        for k in 1..=n {
            let p = from + (to - from) * (k as f64 / n as f64);
            if self.collides(p) {
                self.refused += 1;
                break;
            }
            last = p;
        }
        self.pose.x_m = last.x;
        self.pose.y_m = last.y;
        (last - from).norm()
    }
}

impl Driver for SimBase {
    fn observe(&mut self) -> Result<DriverObservation, PolicyError> {
        // The camera sees the true scene; with odometry drift, the pose it reports is off.
        let mut render = self
            .camera
            .render(
                &self.world,
                [self.pose.x_m, self.pose.y_m],
                self.pose.yaw_rad,
            )
            .map_err(|e| PolicyError::Driver(e.to_string()))?;
        if let Some(noise) = &self.depth_noise {
            noise.apply(&mut render, &self.world);
        }
        let here = self.pose_in_floor();
        let seen = Pose2::new(
            here.x_m + self.drift[0],
            here.y_m + self.drift[1],
            here.yaw_rad,
        );
        let world_from_camera = ssmg_map::world_from_camera_on_base(
            [seen.x_m, seen.y_m],
            seen.yaw_rad,
            self.camera.height_m,
            0.0,
        );
        let frame = DepthFrame::new(
            render.depth.clone(),
            self.camera.intrinsics,
            world_from_camera,
        )?;
        let observation = Observation {
            rgb: render.rgb.clone(),
            frame,
        };
        self.tap.publish(Arc::new(render));
        Ok(DriverObservation {
            observation,
            base_in_world: seen,
            floor: self.floor(),
        })
    }

    fn act(&mut self, command: &Command) -> Result<(), PolicyError> {
        let before = self.pose.position();
        match *command {
            Command::Discrete(Action::Forward) => {
                let d = self.forward_m + self.noise.forward_std_m * self.rng.normal();
                let to = before
                    + nalgebra::Vector2::new(self.pose.yaw_rad.cos(), self.pose.yaw_rad.sin()) * d;
                // Habitat: a forward step that would collide does not happen.
                if self.collides(to)
                    || (1..=10)
                        .any(|k| self.collides(before + (to - before) * (f64::from(k) / 10.0)))
                {
                    self.refused += 1;
                } else {
                    self.pose.x_m = to.x;
                    self.pose.y_m = to.y;
                }
            }
            Command::Discrete(a @ (Action::TurnLeft | Action::TurnRight)) => {
                let sign = if a == Action::TurnLeft { 1.0 } else { -1.0 };
                self.pose.yaw_rad = ssmg_policy::wrap_angle(
                    self.pose.yaw_rad
                        + sign * self.turn_rad
                        + self.noise.turn_std_rad * self.rng.normal(),
                );
            }
            Command::Discrete(Action::Stop) => {}
            Command::Velocity(v) => {
                if !(v.v_mps.is_finite() && v.w_radps.is_finite()) {
                    return Err(PolicyError::Driver(format!(
                        "velocity command {v:?} is not finite"
                    )));
                }
                // Unicycle, integrated in 10 sub-steps with a collision check each.
                let dt = self.period_s / 10.0;
                for _ in 0..10 {
                    let yaw = self.pose.yaw_rad + v.w_radps * dt / 2.0;
                    let p = self.pose.position();
                    let to = p + nalgebra::Vector2::new(yaw.cos(), yaw.sin()) * (v.v_mps * dt);
                    if self.slide(to) + 1e-9 < (to - p).norm() {
                        break;
                    }
                    self.pose.yaw_rad = ssmg_policy::wrap_angle(self.pose.yaw_rad + v.w_radps * dt);
                }
            }
        }
        let moved = (self.pose.position() - before).norm();
        self.travelled_m += moved;
        if self.noise.odometry_std_m > 0.0 && moved > 0.0 {
            self.drift[0] += self.noise.odometry_std_m * self.rng.normal();
            self.drift[1] += self.noise.odometry_std_m * self.rng.normal();
        }
        self.trajectory.push(self.pose);
        Ok(())
    }

    fn floor_links(&self) -> Vec<FloorLinkInfo> {
        self.floors
            .as_ref()
            .map(|f| f.links.clone())
            .unwrap_or_default()
    }

    fn take_link(&mut self, link: usize) -> Result<LinkOutcome, PolicyError> {
        let here = self.pose_in_floor().position();
        let Some(floors) = self.floors.as_mut() else {
            return Ok(LinkOutcome::Refused(LinkRefusal::NoLinks));
        };
        let Some(info) = floors.links.get(link).copied() else {
            return Ok(LinkOutcome::Refused(LinkRefusal::NoSuchLink));
        };
        let (from, to) = if info.link.a.floor == floors.floor {
            (info.link.a, info.link.b)
        } else if info.link.b.floor == floors.floor {
            (info.link.b, info.link.a)
        } else {
            return Ok(LinkOutcome::Refused(LinkRefusal::NotOnThisFloor));
        };
        if (here - from.point_in_floor).norm() > LINK_REACH_M {
            return Ok(LinkOutcome::Refused(LinkRefusal::TooFar));
        }
        // The base leaves its floor where it stands and arrives at the far end.
        let Some(offset) = floors.offsets.get(to.floor).copied() else {
            return Ok(LinkOutcome::Refused(LinkRefusal::NoSuchLink));
        };
        floors.floor = to.floor;
        floors.link_steps += info.steps;
        let arrive = to.point_in_floor + offset;
        self.pose.x_m = arrive.x;
        self.pose.y_m = arrive.y;
        self.travelled_m += info.link.cost_m;
        self.trajectory.push(self.pose);
        Ok(LinkOutcome::Taken {
            floor: to.floor,
            steps: info.steps,
        })
    }
}
