//! `SimBase`: the policy crate's `Driver` over a world, with Habitat's discrete
//! actions and a unicycle model for velocity commands.

use std::sync::{Arc, Mutex};

use nalgebra::Point2;
use ssmg_map::{DepthFrame, Footprint, Grid, Observation, Square};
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
    // A polygon outline the base collides with; `None`: the disc of AGENT_RADIUS_M.
    polygon: Option<Footprint>,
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
            polygon: None,
        }
    }

    /// Gives the base another outline to collide with (a disc of [`AGENT_RADIUS_M`]
    /// by default): forward steps, turns in place and velocity commands that would
    /// bring it onto an obstacle cell do not happen.
    pub fn set_footprint(&mut self, footprint: Footprint) {
        self.polygon = (!footprint.is_disc()).then_some(footprint);
    }

    /// Moves a polygon base that cannot turn in place where it stands (its
    /// circumscribed disc touches an obstacle) to the nearest place within 0.5 m where
    /// it can; failing that, if it overlaps an obstacle, to the nearest pose within
    /// 0.3 m where it does not (the heading nearest its own, in steps of 5 degrees);
    /// failing that, it stays, and may move only where it overlaps nothing it did not
    /// already. A set's starts were chosen for the disc, and with Habitat's actions (no
    /// reverse) a rectangle that cannot turn at its start may never leave it.
    pub fn start_where_it_turns(&mut self) {
        let Some(polygon) = self.polygon.clone() else {
            return;
        };
        let spec = *self.obstacles.spec();
        let res = spec.resolution_m();
        let half = (polygon.circumscribed_radius_m() / res).ceil() as usize + 1;
        let overlaps_at = |p: Point2<f64>, yaw: f64| {
            spec.window_around(p, half).is_none_or(|w| {
                w.cells().any(|c| {
                    self.obstacles[c] && polygon.overlaps(p, yaw, &Square::of_cell(&spec, c))
                })
            })
        };
        let (here, yaw) = (self.pose.position(), self.pose.yaw_rad);
        // Where it can turn in place: its circumscribed disc clear of every obstacle.
        let turns_at = |p: Point2<f64>| {
            let r = polygon.circumscribed_radius_m();
            spec.window_around(p, half).is_some_and(|w| {
                !w.cells().any(|c| {
                    self.obstacles[c] && {
                        let sq = Square::of_cell(&spec, c);
                        (p - sq.closest_point(p)).norm() < r
                    }
                })
            })
        };
        if turns_at(here) {
            return;
        }
        // The nearest place within 0.5 m where it can turn, else the nearest pose
        // (within 0.3 m, the heading nearest the set's in steps of 5 degrees) where it
        // overlaps nothing.
        let yaws: Vec<f64> = std::iter::once(yaw)
            .chain((1..=36).flat_map(|k| {
                [1.0, -1.0].map(|side| yaw + side * f64::from(k) * 5f64.to_radians())
            }))
            .collect();
        let ring = |m: f64| {
            let n = (m / res).ceil() as i64;
            let mut offsets: Vec<(i64, i64)> = (-n..=n)
                .flat_map(|dy| (-n..=n).map(move |dx| (dx, dy)))
                .filter(|&(dx, dy)| dx * dx + dy * dy <= n * n)
                .collect();
            offsets.sort_by_key(|&(dx, dy)| (dx * dx + dy * dy, dy, dx));
            offsets.into_iter().map(move |(dx, dy)| {
                here + nalgebra::Vector2::new(dx as f64 * res, dy as f64 * res)
            })
        };
        let found = ring(0.5)
            .find(|&p| turns_at(p))
            .map(|p| (p, yaw))
            .or_else(|| {
                overlaps_at(here, yaw).then(|| {
                    ring(0.3)
                        .find_map(|p| yaws.iter().find(|&&y| !overlaps_at(p, y)).map(|&y| (p, y)))
                })?
            });
        if let Some((p, y)) = found {
            self.pose = Pose2::new(p.x, p.y, ssmg_policy::wrap_angle(y));
            if let Some(first) = self.trajectory.first_mut() {
                *first = self.pose;
            }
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

    /// Whether the robot's outline at `p`, at its current heading, overlaps an obstacle
    /// cell of the true map.
    pub fn collides(&self, p: Point2<f64>) -> bool {
        self.collides_at(p, self.pose.yaw_rad)
    }

    /// Whether the robot's outline at `p` and `yaw_rad` overlaps an obstacle cell of
    /// the true map (a disc's heading does not matter; a polygon's counts only cells
    /// it does not overlap where it stands).
    pub fn collides_at(&self, p: Point2<f64>, yaw_rad: f64) -> bool {
        let spec = self.obstacles.spec();
        let res = spec.resolution_m();
        let reach = self
            .polygon
            .as_ref()
            .map_or(AGENT_RADIUS_M, Footprint::circumscribed_radius_m);
        let half = (reach / res).ceil() as usize + 1;
        // Off the map is a wall: a window clipped by the map's edge collides.
        let Some(window) = spec
            .window_around(p, half)
            .filter(|w| w.width() == 2 * half + 1 && w.height() == 2 * half + 1)
        else {
            return true;
        };
        if let Some(polygon) = &self.polygon {
            // A base already over a cell (a start chosen for a smaller disc) may move
            // off it: only cells its outline does not cover now count.
            let here = self.pose.position();
            let now = |sq: &Square| polygon.overlaps(here, self.pose.yaw_rad, sq);
            return window.cells().any(|c| {
                self.obstacles[c] && {
                    let sq = Square::of_cell(spec, c);
                    polygon.overlaps(p, yaw_rad, &sq) && !now(&sq)
                }
            });
        }
        window.cells().any(|c| {
            self.obstacles[c]
                && (p - Square::of_cell(spec, c).closest_point(p)).norm() < AGENT_RADIUS_M
        })
    }

    /// Whether turning in place from the current heading to `to_rad` sweeps the outline
    /// over an obstacle cell (never for a disc).
    fn turn_collides(&self, to_rad: f64) -> bool {
        let Some(polygon) = &self.polygon else {
            return false;
        };
        let p = self.pose.position();
        let step = self.obstacles.spec().resolution_m() / 2.0;
        polygon
            .turn_yaws(self.pose.yaw_rad, to_rad, step)
            .into_iter()
            .any(|yaw| self.collides_at(p, yaw))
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
                let to = ssmg_policy::wrap_angle(
                    self.pose.yaw_rad
                        + sign * self.turn_rad
                        + self.noise.turn_std_rad * self.rng.normal(),
                );
                // A polygon's corners sweep past walls a disc never touches.
                if self.turn_collides(to) {
                    self.refused += 1;
                } else {
                    self.pose.yaw_rad = to;
                }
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
                    let turned = ssmg_policy::wrap_angle(self.pose.yaw_rad + v.w_radps * dt);
                    if self.turn_collides(turned) {
                        self.refused += 1;
                        break;
                    }
                    self.pose.yaw_rad = turned;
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
