//! `ssmg.sim`: the gridworld from Python (worlds, camera, base, simulated models,
//! episodes and the benchmark's runner), so that Python code can be tested without
//! Habitat.

use std::sync::{Arc, Mutex};

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use ssmg_policy::{Driver, Pose2};
use ssmg_sim::eval::{self, EpisodeSet, EpisodeSpec, RunConfig};
use ssmg_sim::sim::{
    BaseNoise, Camera, GoalKind, ReasonerQuality, SimBase, SimConfig, SimReasoner,
    geodesic_to_nearest, perception_for,
};
use ssmg_sim::world::{BuildingKind, World};

use crate::convert::{depth_array, pose_array, rgb_array};
use crate::models::{Native, NativeModel};
use crate::navigator::{PyCommand, PyGoal, action_of};

fn world_err(e: &dyn std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Python's `json.loads` of a serialisable value.
fn to_python<'py>(py: Python<'py>, v: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A value from Python through `json.dumps`.
fn from_python<T: serde::de::DeserializeOwned>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<T> {
    let text: String = obj
        .py()
        .import("json")?
        .call_method1("dumps", (obj,))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}

/// A building: walls, rooms and furnished objects on a 5 cm grid.
#[pyclass(name = "World", module = "ssmg.sim", frozen)]
#[derive(Clone)]
pub struct PyWorld {
    pub(crate) inner: Arc<World>,
}

#[pymethods]
impl PyWorld {
    /// A generated building: `kind` `house` or `office`.
    #[staticmethod]
    #[pyo3(signature = (kind="house", seed=0))]
    fn generate(py: Python<'_>, kind: &str, seed: u64) -> PyResult<Self> {
        let kind = match kind {
            "house" => BuildingKind::House,
            "office" => BuildingKind::Office,
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown building kind {other:?} (house, office)"
                )));
            }
        };
        let w = py
            .detach(|| ssmg_sim::world::generate(kind, seed))
            .map_err(|e| world_err(&e))?;
        Ok(Self { inner: Arc::new(w) })
    }

    /// A floorplan file of any supported format (ROS map YAML, `HouseExpo` JSON,
    /// Raster-to-Vector TSV), furnished with `seed`.
    #[staticmethod]
    #[pyo3(signature = (path, seed=0))]
    fn load(py: Python<'_>, path: std::path::PathBuf, seed: u64) -> PyResult<Self> {
        if !path.is_file() {
            return Err(PyOSError::new_err(format!(
                "{}: no such file",
                path.display()
            )));
        }
        let w = py
            .detach(|| ssmg_sim::world::load_floorplan(&path, seed))
            .map_err(|e| world_err(&e))?;
        Ok(Self { inner: Arc::new(w) })
    }

    /// `(x_min, y_min, x_max, y_max)`, metres.
    #[getter]
    fn bounds(&self) -> (f64, f64, f64, f64) {
        let s = self.inner.spec();
        let o = s.origin_xy();
        let r = s.resolution_m();
        (
            o[0],
            o[1],
            o[0] + s.width() as f64 * r,
            o[1] + s.height() as f64 * r,
        )
    }

    /// Cell size, metres.
    #[getter]
    fn resolution_m(&self) -> f64 {
        self.inner.spec().resolution_m()
    }

    /// Where the robot may stand, `(H, W) bool`, rows along +y.
    #[getter]
    fn navigable<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m = self.inner.navigable();
        crate::tools::grid_array(py, m.spec(), m.data().to_vec())
    }

    /// The objects: dicts with `id`, `category`, `x_m`, `y_m`.
    #[getter]
    fn objects<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let out = PyList::empty(py);
        for o in &self.inner.objects {
            let d = PyDict::new(py);
            let c = o.center_xy();
            d.set_item("id", o.id)?;
            d.set_item("category", &o.category)?;
            d.set_item("x_m", c.x)?;
            d.set_item("y_m", c.y)?;
            out.append(d)?;
        }
        Ok(out)
    }

    fn __repr__(&self) -> String {
        let (x0, y0, x1, y1) = self.bounds();
        format!(
            "World({:.1} x {:.1} m, {} objects)",
            x1 - x0,
            y1 - y0,
            self.inner.objects.len()
        )
    }
}

/// The simulated RGB-D camera: 79° field of view, mounted 1.31 m up, 12 m range.
#[pyclass(name = "Camera", module = "ssmg.sim", frozen)]
#[derive(Clone, Copy)]
pub struct PyCamera {
    pub(crate) inner: Camera,
}

#[pymethods]
impl PyCamera {
    #[new]
    #[pyo3(signature = (width=640, height=480))]
    fn new(width: usize, height: usize) -> PyResult<Self> {
        Ok(Self {
            inner: Camera::new(width, height).map_err(|e| world_err(&e))?,
        })
    }

    /// Mounting height, metres.
    #[getter]
    fn height_m(&self) -> f64 {
        self.inner.height_m
    }

    /// Farthest surface rendered, metres (beyond it, depth is infinite).
    #[getter]
    fn max_range_m(&self) -> f64 {
        self.inner.max_range_m
    }

    /// Horizontal field of view, degrees.
    #[getter]
    fn hfov_deg(&self) -> f64 {
        f64::from(self.inner.intrinsics.hfov_rad()).to_degrees()
    }

    /// `(width, height)` in pixels.
    #[getter]
    fn size(&self) -> (usize, usize) {
        (
            self.inner.intrinsics.width(),
            self.inner.intrinsics.height(),
        )
    }

    /// `(fx, fy, cx, cy)` in pixels.
    #[getter]
    fn intrinsics(&self) -> (f32, f32, f32, f32) {
        let k = &self.inner.intrinsics;
        (k.fx(), k.fy(), k.cx(), k.cy())
    }
}

/// One frame of the simulated base: `rgb`, `depth` (metres, `inf` where nothing is in
/// range), `world_from_camera`, `base_pose`.
#[pyclass(name = "Frame", module = "ssmg.sim", frozen, get_all)]
pub struct PyFrame {
    rgb: Py<PyAny>,
    depth: Py<PyAny>,
    world_from_camera: Py<PyAny>,
    base_pose: (f64, f64, f64),
}

/// The simulated wheeled base with its camera: discrete steps of 0.25 m and 30°,
/// collisions refused.
#[pyclass(name = "Base", module = "ssmg.sim")]
pub struct PyBase {
    base: Mutex<SimBase>,
    world: Arc<World>,
    camera: Camera,
}

impl PyBase {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, SimBase>> {
        self.base
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the base failed in an earlier call"))
    }
}

fn quality_of(name: &str) -> PyResult<ReasonerQuality> {
    Ok(match name {
        "strong" => ReasonerQuality::STRONG,
        "weak" => ReasonerQuality::WEAK,
        "oracle" => ReasonerQuality::ORACLE,
        other => {
            return Err(PyValueError::new_err(format!(
                "unknown quality {other:?} (strong, weak, oracle)"
            )));
        }
    })
}

#[pymethods]
impl PyBase {
    /// A base at `start` `(x_m, y_m, yaw_rad)` in `world`; `seed` drives its noise.
    #[new]
    #[pyo3(signature = (world, camera, start, seed=0))]
    fn new(
        world: &PyWorld,
        camera: &PyCamera,
        start: &Bound<'_, PyAny>,
        seed: u64,
    ) -> PyResult<Self> {
        let start = crate::convert::pose2(start, "start")?;
        let base = SimBase::new(
            world.inner.clone(),
            camera.inner,
            start,
            BaseNoise::default(),
            seed,
        );
        Ok(Self {
            base: Mutex::new(base),
            world: world.inner.clone(),
            camera: camera.inner,
        })
    }

    /// Renders the current view.
    fn observe(&self, py: Python<'_>) -> PyResult<PyFrame> {
        let mut base = self.lock()?;
        let b = &mut *base;
        let obs = py
            .detach(move || b.observe())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let o = &obs.observation;
        let p = obs.base_in_world;
        Ok(PyFrame {
            rgb: rgb_array(py, &o.rgb)?.unbind(),
            depth: depth_array(py, o.frame.depth())?.unbind(),
            world_from_camera: pose_array(py, o.frame.world_from_camera())?.unbind(),
            base_pose: (p.x_m, p.y_m, p.yaw_rad),
        })
    }

    /// Executes a command: an `ssmg.Command` or an action name (`forward`, ...).
    fn act(&self, command: &Bound<'_, PyAny>) -> PyResult<()> {
        let command = if let Ok(c) = command.cast::<PyCommand>() {
            c.get().command()
        } else {
            let name: String = command.extract().map_err(|_| {
                PyValueError::new_err("command must be an ssmg.Command or an action name")
            })?;
            ssmg_policy::Command::Discrete(action_of(&name)?)
        };
        self.lock()?
            .act(&command)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// The true pose `(x_m, y_m, yaw_rad)`.
    #[getter]
    fn pose(&self) -> PyResult<(f64, f64, f64)> {
        let p = self.lock()?.pose();
        Ok((p.x_m, p.y_m, p.yaw_rad))
    }

    /// Path length so far, metres.
    #[getter]
    fn travelled_m(&self) -> PyResult<f64> {
        Ok(self.lock()?.travelled_m())
    }

    /// The simulated models that read this base's frames, as `ssmg.Navigator` keyword
    /// arguments: `detector`, `scorer`, `captioner`, `reasoner` (quality `strong`,
    /// `weak` or `oracle`), seeded as `ssmg eval` seeds them.
    #[pyo3(signature = (seed=0, quality="strong"))]
    fn models<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
        quality: &str,
    ) -> PyResult<Bound<'py, PyDict>> {
        let quality = quality_of(quality)?;
        let sim = SimConfig {
            camera: self.camera,
            ..SimConfig::at(160, 120).map_err(|e| world_err(&e))?
        };
        let (detector, scorer, captioner) = perception_for(&self.world, &*self.lock()?, &sim, seed);
        let d = PyDict::new(py);
        d.set_item(
            "detector",
            NativeModel::new(Native::Detector(Box::new(detector))),
        )?;
        d.set_item("scorer", NativeModel::new(Native::Scorer(Box::new(scorer))))?;
        d.set_item(
            "captioner",
            NativeModel::new(Native::Captioner(Box::new(captioner))),
        )?;
        d.set_item(
            "reasoner",
            NativeModel::new(Native::Reasoner(Box::new(SimReasoner::new(seed, quality)))),
        )?;
        Ok(d)
    }
}

/// One subtask's goal with its ground truth.
#[pyclass(name = "TaskGoal", module = "ssmg.sim", frozen, get_all)]
pub struct PyTaskGoal {
    kind: &'static str,
    goal: PyGoal,
    targets: Vec<u32>,
    viewpoints: Vec<(f64, f64)>,
}

/// An episode realised from its spec: the world, the start, the goals.
#[pyclass(name = "Episode", module = "ssmg.sim", frozen)]
pub struct PyEpisode {
    world: PyWorld,
    start: Pose2,
    goals: Vec<ssmg_sim::sim::TaskGoal>,
    id: usize,
}

#[pymethods]
impl PyEpisode {
    /// Builds an episode from a spec (a dict as in an episode-set file).
    #[new]
    #[pyo3(signature = (spec, camera))]
    fn new(py: Python<'_>, spec: &Bound<'_, PyAny>, camera: &PyCamera) -> PyResult<Self> {
        let spec: EpisodeSpec = from_python(spec, "episode spec")?;
        let cam = camera.inner;
        let ep = py
            .detach(|| eval::realise(&spec, &cam))
            .map_err(|e| world_err(&e))?;
        Ok(Self {
            world: PyWorld { inner: ep.world },
            start: ep.start,
            goals: ep.goals,
            id: spec.id,
        })
    }

    /// The building.
    #[getter]
    fn world(&self) -> PyWorld {
        self.world.clone()
    }

    /// The start pose `(x_m, y_m, yaw_rad)`.
    #[getter]
    fn start(&self) -> (f64, f64, f64) {
        (self.start.x_m, self.start.y_m, self.start.yaw_rad)
    }

    /// The episode's index in its set.
    #[getter]
    fn id(&self) -> usize {
        self.id
    }

    /// The goals, in order.
    #[getter]
    fn goals(&self) -> Vec<PyTaskGoal> {
        self.goals
            .iter()
            .map(|g| PyTaskGoal {
                kind: g.kind.name(),
                goal: PyGoal {
                    inner: g.goal.clone(),
                },
                targets: g.targets.clone(),
                viewpoints: g.viewpoints.iter().map(|p| (p.x, p.y)).collect(),
            })
            .collect()
    }

    /// Geodesic distance, metres, from a point to the nearest viewpoint of goal `index`
    /// (`inf` if unreachable): success is a stop within the success radius of it.
    fn distance_to_goal(&self, py: Python<'_>, index: usize, point: (f64, f64)) -> PyResult<f64> {
        let g = self.goals.get(index).ok_or_else(|| {
            PyValueError::new_err(format!(
                "goal {index}: the episode has {} goals",
                self.goals.len()
            ))
        })?;
        let nav = self.world.inner.navigable();
        let p = nalgebra::Point2::new(point.0, point.1);
        Ok(py.detach(|| geodesic_to_nearest(&nav, p, &g.viewpoints)))
    }
}

/// The seed of episode `id`'s base and models in a run seeded `seed` (as `ssmg eval`).
#[pyfunction]
pub fn episode_seed(seed: u64, id: usize) -> u64 {
    eval::episode_seed(seed, id)
}

/// Generates an episode set (the dict `ssmg eval --generate` writes), with targets
/// within reach of `budget` steps per subtask, which the set records.
#[pyfunction]
#[pyo3(signature = (floorplans=vec!["generated:house".to_owned()], episodes=3, seed=0,
                    subtasks=(2, 4), kinds=vec!["object".to_owned()], budget=500))]
pub fn generate_episodes(
    py: Python<'_>,
    floorplans: Vec<String>,
    episodes: usize,
    seed: u64,
    subtasks: (usize, usize),
    kinds: Vec<String>,
    budget: u32,
) -> PyResult<Bound<'_, PyAny>> {
    if !(1..=1000).contains(&episodes) {
        return Err(PyValueError::new_err(format!(
            "episodes {episodes} is not between 1 and 1000"
        )));
    }
    if subtasks.0 == 0 || subtasks.0 > subtasks.1 || subtasks.1 > 20 {
        return Err(PyValueError::new_err(format!(
            "subtasks {subtasks:?} is not a range within 1..=20"
        )));
    }
    let kinds = kinds
        .iter()
        .map(|k| {
            [GoalKind::Object, GoalKind::Description, GoalKind::Image]
                .into_iter()
                .find(|g| g.name() == k)
                .ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "unknown goal kind {k:?} (object, description, image)"
                    ))
                })
        })
        .collect::<PyResult<Vec<_>>>()?;
    let set = py
        .detach(|| eval::generate_set(&floorplans, episodes, seed, subtasks, &kinds, budget))
        .map_err(|e| world_err(&e))?;
    to_python(py, &set)
}

/// Runs one episode exactly as `ssmg eval` does (simulated models, the method
/// `variant`), returning its subtask records (dicts as in `episodes.jsonl`).
#[pyfunction]
#[pyo3(signature = (spec, *, variant="ssmg-lhp", seed=0, camera=(160, 120), budget=500,
                    radius_m=0.5, quality="strong"))]
#[allow(clippy::too_many_arguments)] // Python keyword arguments, as `ssmg eval`'s flags.
pub fn run_episode<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyAny>,
    variant: &str,
    seed: u64,
    camera: (usize, usize),
    budget: u32,
    radius_m: f64,
    quality: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let spec: EpisodeSpec = from_python(spec, "episode spec")?;
    EpisodeSet {
        version: 1,
        budget: None,
        episodes: vec![spec.clone()],
    }
    .check()
    .map_err(|e| world_err(&e))?;
    let variant = crate::navigator::variant_of(variant)?;
    let cfg = RunConfig {
        variant,
        radius_m,
        budget,
        camera,
        quality: quality_of(quality)?,
        seed,
        vlm: eval::VlmSettings::default(),
        floor_order: ssmg_policy::FloorOrder::default(),
        frontier_prior: ssmg_policy::FrontierPrior::default(),
        sensor: ssmg_sim::sim::DepthSensor::Ideal,
        navigator: ssmg_policy::NavigatorConfig::default(),
    };
    let result = py
        .detach(|| eval::run_one(&spec, &cfg, None))
        .map_err(|e| world_err(&e))?;
    to_python(py, &result.subtasks)
}

/// Loads an episode-set file (checked as `ssmg eval` checks it).
#[pyfunction]
pub fn load_episodes(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Bound<'_, PyAny>> {
    if !path.is_file() {
        return Err(PyOSError::new_err(format!(
            "{}: no such file",
            path.display()
        )));
    }
    let set = EpisodeSet::load(&path).map_err(|e| world_err(&e))?;
    to_python(py, &set)
}
