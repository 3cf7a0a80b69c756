//! Fakes for tests (feature `testing`): a world of boxes with a discrete or wheeled
//! base, a detector that reads instance ids, a scorer, a captioner, and a scripted
//! reasoner. They talk to the navigator through the real seams only.
//!
//! The world encodes each pixel's instance id in the colour image (red = low byte,
//! green = high byte, blue = 255 for an object, 0 for walls and floor), so the fake
//! models see exactly what a camera would and nothing else.

use std::collections::BTreeMap;

use glam::Vec3;
use nalgebra::Point2;
use ssmg_map::testing::BoxScene;
use ssmg_map::{
    Captioner, DepthFrame, Detection, Detector, InstanceMask, MapError, Observation,
    PinholeIntrinsics, PixelBox, RelevanceScorer, RgbImage, world_from_camera_on_base,
};
use ssmg_vlm::{
    Belief, CandidateContext, FloorContext, Goal, NodeContext, Reasoner, Source, Verification,
    VlmError,
};

use crate::driver::{Action, Command, Driver, DriverObservation, Pose2};
use crate::{Models, PolicyError};

/// A world of axis-aligned boxes: walls (any id without a category) and objects (ids
/// with a category), with a disc-shaped base that does not pass through boxes.
#[derive(Debug, Clone)]
pub struct BoxWorld {
    /// The boxes.
    pub scene: BoxScene,
    /// Category of each object box, by id.
    pub categories: BTreeMap<u32, String>,
    /// The base pose.
    pub pose: Pose2,
    /// The camera.
    pub intrinsics: PinholeIntrinsics,
    /// Camera height above the floor.
    pub camera_height_m: f64,
    /// The base's radius.
    pub radius_m: f64,
    /// Forward step.
    pub forward_m: f64,
    /// Turn step.
    pub turn_rad: f64,
    /// Control period of a velocity command.
    pub period_s: f64,
    /// Every pose the base has been at, in order.
    pub trajectory: Vec<Pose2>,
    /// Moves refused because they would have collided.
    pub refused_moves: u32,
}

impl BoxWorld {
    /// A world with a 160 x 120 camera (79° HFOV) at 1.31 m and Habitat's steps.
    pub fn new(
        scene: BoxScene,
        categories: BTreeMap<u32, String>,
        start: Pose2,
    ) -> Result<Self, PolicyError> {
        let intrinsics = PinholeIntrinsics::from_hfov(160, 120, 79f32.to_radians())?;
        Ok(Self {
            scene,
            categories,
            pose: start,
            intrinsics,
            camera_height_m: 1.31,
            radius_m: 0.17,
            forward_m: 0.25,
            turn_rad: 30f64.to_radians(),
            period_s: 0.25,
            trajectory: vec![start],
            refused_moves: 0,
        })
    }

    /// Whether the base's disc at `p` overlaps a box that reaches into its height.
    pub fn collides(&self, p: Point2<f64>) -> bool {
        self.scene.boxes.iter().any(|b| {
            if b.max.z < 0.05 {
                return false;
            }
            let cx = p.x.clamp(f64::from(b.min.x), f64::from(b.max.x));
            let cy = p.y.clamp(f64::from(b.min.y), f64::from(b.max.y));
            (p.x - cx).hypot(p.y - cy) < self.radius_m
        })
    }

    /// The centre of an object box on the floor plane.
    pub fn object_center(&self, id: u32) -> Option<Point2<f64>> {
        self.scene.boxes.iter().find(|b| b.id == id).map(|b| {
            let c = (b.min + b.max) / 2.0;
            Point2::new(f64::from(c.x), f64::from(c.y))
        })
    }

    /// Distance from `p` to an object box's footprint.
    pub fn distance_to_object(&self, id: u32, p: Point2<f64>) -> Option<f64> {
        self.scene.boxes.iter().find(|b| b.id == id).map(|b| {
            let dx = (f64::from(b.min.x) - p.x)
                .max(p.x - f64::from(b.max.x))
                .max(0.0);
            let dy = (f64::from(b.min.y) - p.y)
                .max(p.y - f64::from(b.max.y))
                .max(0.0);
            dx.hypot(dy)
        })
    }

    fn try_move(&mut self, to: Pose2) {
        // Check along the move so a step cannot jump through a thin wall.
        let from = self.pose.position();
        let ok = (1..=5).all(|k| {
            let t = f64::from(k) / 5.0;
            !self.collides(from + (to.position() - from) * t)
        });
        if ok {
            self.pose = to;
        } else {
            self.refused_moves += 1;
            self.pose.yaw_rad = to.yaw_rad;
        }
        self.trajectory.push(self.pose);
    }
}

impl Driver for BoxWorld {
    fn observe(&mut self) -> Result<DriverObservation, PolicyError> {
        let pose = world_from_camera_on_base(
            [self.pose.x_m, self.pose.y_m],
            self.pose.yaw_rad,
            self.camera_height_m,
            0.0,
        );
        let (depth, ids) = self.scene.render(&self.intrinsics, &pose);
        let mut rgb = Vec::with_capacity(ids.len() * 3);
        for id in &ids {
            let object = *id != u32::MAX && self.categories.contains_key(id);
            let v = if object { *id } else { 0 };
            rgb.extend_from_slice(&[
                (v & 0xff) as u8,
                ((v >> 8) & 0xff) as u8,
                if object { 255 } else { 0 },
            ]);
        }
        let rgb = RgbImage::new(self.intrinsics.width(), self.intrinsics.height(), rgb)?;
        let frame = DepthFrame::new(depth, self.intrinsics, pose)?;
        Ok(DriverObservation::new(
            Observation { rgb, frame },
            self.pose,
        ))
    }

    fn act(&mut self, command: &Command) -> Result<(), PolicyError> {
        let p = self.pose;
        match *command {
            Command::Discrete(Action::Forward) => self.try_move(Pose2::new(
                p.x_m + self.forward_m * p.yaw_rad.cos(),
                p.y_m + self.forward_m * p.yaw_rad.sin(),
                p.yaw_rad,
            )),
            Command::Discrete(Action::TurnLeft) => {
                self.try_move(Pose2::new(p.x_m, p.y_m, p.yaw_rad + self.turn_rad));
            }
            Command::Discrete(Action::TurnRight) => {
                self.try_move(Pose2::new(p.x_m, p.y_m, p.yaw_rad - self.turn_rad));
            }
            Command::Discrete(Action::Stop) => {}
            Command::Velocity(v) => {
                let yaw = p.yaw_rad + v.w_radps * self.period_s / 2.0;
                self.try_move(Pose2::new(
                    p.x_m + v.v_mps * self.period_s * yaw.cos(),
                    p.y_m + v.v_mps * self.period_s * yaw.sin(),
                    p.yaw_rad + v.w_radps * self.period_s,
                ));
            }
        }
        Ok(())
    }
}

/// A 2 m high wall box from (x0, y0) to (x1, y1), 0.1 m thick when given as a line.
pub fn wall(x0: f32, y0: f32, x1: f32, y1: f32) -> (Vec3, Vec3) {
    let t = 0.05;
    (
        Vec3::new(x0.min(x1) - t, y0.min(y1) - t, 0.0),
        Vec3::new(x0.max(x1) + t, y0.max(y1) + t, 2.0),
    )
}

fn decode(rgb: &RgbImage, i: usize) -> Option<u32> {
    let d = rgb.data();
    (d[3 * i + 2] == 255).then(|| u32::from(d[3 * i]) | (u32::from(d[3 * i + 1]) << 8))
}

/// Detects every object with at least `min_pixels` visible pixels within
/// `max_range_m`, reading ids from the colour image; `blind_to` objects are never seen.
#[derive(Debug, Clone)]
pub struct IdDetector {
    /// Category by id.
    pub categories: BTreeMap<u32, String>,
    /// Smallest visible area.
    pub min_pixels: usize,
    /// Farthest detection.
    pub max_range_m: f32,
    /// Ids never reported.
    pub blind_to: Vec<u32>,
}

impl IdDetector {
    /// A detector for these categories (20 pixels, 5 m).
    pub fn new(categories: BTreeMap<u32, String>) -> Self {
        Self {
            categories,
            min_pixels: 20,
            max_range_m: 5.0,
            blind_to: Vec::new(),
        }
    }
}

impl Detector for IdDetector {
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError> {
        let rgb = &observation.rgb;
        let (w, h) = (rgb.width(), rgb.height());
        let depth = observation.frame.depth();
        let mut found: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
        for i in 0..w * h {
            if let Some(id) = decode(rgb, i)
                && depth.data()[i] <= self.max_range_m
            {
                found.entry(id).or_default().push(i);
            }
        }
        Ok(found
            .into_iter()
            .filter(|(id, px)| px.len() >= self.min_pixels && !self.blind_to.contains(id))
            .filter_map(|(id, px)| {
                let category = self.categories.get(&id)?.clone();
                let mut bits = vec![false; w * h];
                let (mut u0, mut v0, mut u1, mut v1) = (w, h, 0, 0);
                for &i in &px {
                    bits[i] = true;
                    let (u, v) = (i % w, i / w);
                    u0 = u0.min(u);
                    v0 = v0.min(v);
                    u1 = u1.max(u);
                    v1 = v1.max(v);
                }
                Some(Detection {
                    bbox: PixelBox {
                        u_min: u0,
                        v_min: v0,
                        u_max: u1,
                        v_max: v1,
                    },
                    score: (px.len() as f32 / (w * h) as f32 * 4.0).min(1.0),
                    category,
                    mask: InstanceMask::new(w, h, bits).ok()?,
                })
            })
            .collect())
    }
}

/// Scores 1 when an object of the target category is in view, 0.1 otherwise.
#[derive(Debug, Clone)]
pub struct IdScorer {
    /// Category by id.
    pub categories: BTreeMap<u32, String>,
}

impl RelevanceScorer for IdScorer {
    fn score(&mut self, observation: &Observation, text: &str) -> Result<f32, MapError> {
        let rgb = &observation.rgb;
        let seen = (0..rgb.width() * rgb.height())
            .filter_map(|i| decode(rgb, i))
            .filter_map(|id| self.categories.get(&id))
            .any(|c| text.contains(c.as_str()));
        Ok(if seen { 1.0 } else { 0.1 })
    }
}

/// Captions a region "a <category>" by its most frequent id.
#[derive(Debug, Clone)]
pub struct IdCaptioner {
    /// Category by id.
    pub categories: BTreeMap<u32, String>,
}

impl Captioner for IdCaptioner {
    fn caption(&mut self, _: &Observation) -> Result<String, MapError> {
        Ok("a room".into())
    }

    fn caption_region(
        &mut self,
        observation: &Observation,
        region: &PixelBox,
    ) -> Result<String, MapError> {
        let rgb = &observation.rgb;
        let mut count: BTreeMap<u32, usize> = BTreeMap::new();
        for v in region.v_min..=region.v_max.min(rgb.height().saturating_sub(1)) {
            for u in region.u_min..=region.u_max.min(rgb.width().saturating_sub(1)) {
                if let Some(id) = decode(rgb, v * rgb.width() + u) {
                    *count.entry(id).or_default() += 1;
                }
            }
        }
        Ok(count
            .into_iter()
            .max_by_key(|(_, n)| *n)
            .and_then(|(id, _)| self.categories.get(&id))
            .map_or_else(|| "something".into(), |c| format!("a {c}")))
    }
}

type VerifyFn = dyn FnMut(&Goal, &CandidateContext) -> Result<Verification, VlmError> + Send;
type BeliefFn = dyn FnMut(&Goal, &NodeContext) -> Result<Belief, VlmError> + Send;
type FloorFn = dyn FnMut(&Goal, &[FloorContext]) -> Result<Vec<Belief>, VlmError> + Send;

/// A reasoner whose answers come from closures.
pub struct ScriptedReasoner {
    /// Answers verifications.
    pub verify: Box<VerifyFn>,
    /// Answers node beliefs.
    pub belief: Box<BeliefFn>,
    /// Answers the floor question ([`ScriptedReasoner::by_category`] and
    /// [`ScriptedReasoner::failing`] have no answer: [`VlmError::NoModel`]).
    pub floor: Box<FloorFn>,
}

impl std::fmt::Debug for ScriptedReasoner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ScriptedReasoner")
    }
}

fn goal_text(goal: &Goal) -> String {
    match goal {
        Goal::Object { category } => category.clone(),
        Goal::Description { text } => text.clone(),
        Goal::Image { caption, .. } => caption.clone().unwrap_or_default(),
    }
}

impl ScriptedReasoner {
    /// Verifies a candidate when its class appears in the goal's text; believes 9 in a
    /// node holding such an object (or linked to an endpoint that does), 2 otherwise.
    pub fn by_category() -> Self {
        Self {
            verify: Box::new(|goal, c| {
                let yes = goal_text(goal).contains(c.class.as_str());
                Ok(Verification {
                    is_target: yes,
                    confidence: 0.9,
                    source: Source::Model,
                })
            }),
            belief: Box::new(|goal, n| {
                let text = goal_text(goal);
                let here = n.objects.iter().any(|o| text.contains(o.class.as_str()));
                let near = n.endpoints.iter().any(|e| {
                    e.context
                        .objects
                        .iter()
                        .any(|o| text.contains(o.class.as_str()))
                });
                Ok(Belief {
                    value: if here || near { 9.0 } else { 2.0 },
                    reason: String::new(),
                    object_ids: Vec::new(),
                    source: Source::Model,
                    clamped: false,
                })
            }),
            floor: Box::new(|_, _| Err(VlmError::NoModel)),
        }
    }

    /// A reasoner whose every answer is a transport error.
    pub fn failing() -> Self {
        Self {
            verify: Box::new(|_, _| Err(VlmError::Transport("scripted failure".into()))),
            belief: Box::new(|_, _| Err(VlmError::Transport("scripted failure".into()))),
            floor: Box::new(|_, _| Err(VlmError::NoModel)),
        }
    }
}

impl Reasoner for ScriptedReasoner {
    fn node_belief(&mut self, goal: &Goal, node: &NodeContext) -> Result<Belief, VlmError> {
        (self.belief)(goal, node)
    }

    fn verify(
        &mut self,
        goal: &Goal,
        candidate: &CandidateContext,
    ) -> Result<Verification, VlmError> {
        (self.verify)(goal, candidate)
    }

    fn floor_beliefs(
        &mut self,
        goal: &Goal,
        floors: &[FloorContext],
    ) -> Result<Vec<Belief>, VlmError> {
        (self.floor)(goal, floors)
    }
}

/// The fakes' models for these categories: a detector, scorer and captioner that read
/// object ids from the picture, and `reasoner`.
pub fn id_models(
    categories: &BTreeMap<u32, String>,
    reasoner: impl ssmg_vlm::Reasoner + Send + 'static,
) -> Models {
    Models {
        detector: Box::new(IdDetector::new(categories.clone())),
        scorer: Box::new(IdScorer {
            categories: categories.clone(),
        }),
        captioner: Box::new(IdCaptioner {
            categories: categories.clone(),
        }),
        reasoner: Box::new(reasoner),
    }
}
