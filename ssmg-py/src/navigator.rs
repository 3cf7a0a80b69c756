//! `ssmg.Navigator`, `ssmg.Goal`, `ssmg.Command` and the memory handle.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use ssmg_graph::Memory;
use ssmg_map::{GridSpec, Observation, RgbImage};
use ssmg_plan::LongHorizon;
use ssmg_policy::{
    Action, Command, Controller, DiscreteController, DriverObservation, Models, NavEvent, NavGoal,
    Navigator, NavigatorConfig, PolicyError, PurePursuit, SubtaskEnd, Variant,
};
use ssmg_vlm::Goal;

use crate::convert;
use crate::models;

/// A policy error as the Python exception that fits it.
pub fn policy_err(e: &PolicyError) -> PyErr {
    match e {
        PolicyError::NoGoal => PyRuntimeError::new_err(e.to_string()),
        PolicyError::Graph(g @ ssmg_graph::GraphError::Io { .. }) => graph_err(g),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// What the robot is asked to find: an object category, a description of one instance,
/// or a picture of one.
#[pyclass(name = "Goal", module = "ssmg", frozen)]
#[derive(Clone)]
pub struct PyGoal {
    pub(crate) inner: NavGoal,
}

#[pymethods]
impl PyGoal {
    /// Any instance of a category.
    #[staticmethod]
    fn object(category: String) -> PyResult<Self> {
        check_category(&category)?;
        Ok(Self {
            inner: NavGoal::object(category),
        })
    }

    /// One instance of `category`, described in words.
    #[staticmethod]
    fn description(category: String, text: String) -> PyResult<Self> {
        check_category(&category)?;
        Ok(Self {
            inner: NavGoal {
                goal: Goal::Description { text },
                category,
            },
        })
    }

    /// One instance of `category`, shown in a picture `(H, W, 3) uint8`.
    #[staticmethod]
    #[pyo3(signature = (category, rgb, caption=None))]
    fn image(category: String, rgb: &Bound<'_, PyAny>, caption: Option<String>) -> PyResult<Self> {
        check_category(&category)?;
        let image = convert::rgb(rgb, "rgb")?;
        Ok(Self {
            inner: NavGoal {
                goal: Goal::Image {
                    png: png_of(&image)?,
                    caption,
                },
                category,
            },
        })
    }

    /// `object`, `description` or `image`.
    #[getter]
    fn kind(&self) -> &'static str {
        match self.inner.goal {
            Goal::Object { .. } => "object",
            Goal::Description { .. } => "description",
            Goal::Image { .. } => "image",
        }
    }

    /// The target's category.
    #[getter]
    fn category(&self) -> &str {
        &self.inner.category
    }

    /// The description of a description goal.
    #[getter]
    fn text(&self) -> Option<&str> {
        match &self.inner.goal {
            Goal::Description { text } => Some(text),
            _ => None,
        }
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    fn __repr__(&self) -> String {
        match &self.inner.goal {
            Goal::Object { category } => format!("Goal.object({category:?})"),
            Goal::Description { text } => {
                format!("Goal.description({:?}, {text:?})", self.inner.category)
            }
            Goal::Image { .. } => format!("Goal.image({:?}, ...)", self.inner.category),
        }
    }
}

fn check_category(category: &str) -> PyResult<()> {
    if category.trim().is_empty() {
        Err(PyValueError::new_err("category is empty"))
    } else {
        Ok(())
    }
}

fn png_of(image: &RgbImage) -> PyResult<Vec<u8>> {
    ssmg_graph::rgb_png(image)
        .map_err(|e| PyValueError::new_err(format!("rgb: cannot encode: {e}")))
}

/// A goal from Python: a `Goal`, or a plain string for an object goal.
pub fn goal_of(obj: &Bound<'_, PyAny>) -> PyResult<NavGoal> {
    if let Ok(g) = obj.cast::<PyGoal>() {
        return Ok(g.get().inner.clone());
    }
    if let Ok(s) = obj.extract::<String>() {
        check_category(&s)?;
        return Ok(NavGoal::object(s));
    }
    Err(PyTypeError::new_err(format!(
        "goal must be an ssmg.Goal or a category string, got {}",
        obj.get_type().name()?
    )))
}

/// The command for the base: `str()` of a discrete one is `stop`, `forward`,
/// `turn_left` or `turn_right`; a velocity one carries `v_mps` and `w_radps`. `end` is
/// set on the step that ends the subtask (`stopped` or `budget`), and `result` says
/// how it ended (`found`, `not_found`, `budget`, as on the ROS status).
#[pyclass(name = "Command", module = "ssmg", frozen)]
#[derive(Clone)]
pub struct PyCommand {
    inner: Command,
    end: Option<SubtaskEnd>,
    result: Option<ssmg_policy::SubtaskResult>,
}

const fn action_name(a: Action) -> &'static str {
    match a {
        Action::Stop => "stop",
        Action::Forward => "forward",
        Action::TurnLeft => "turn_left",
        Action::TurnRight => "turn_right",
    }
}

/// A discrete action from its name.
pub fn action_of(name: &str) -> PyResult<Action> {
    Ok(match name {
        "stop" => Action::Stop,
        "forward" | "move_forward" => Action::Forward,
        "turn_left" => Action::TurnLeft,
        "turn_right" => Action::TurnRight,
        other => {
            return Err(PyValueError::new_err(format!(
                "unknown action {other:?} (stop, forward, turn_left, turn_right)"
            )));
        }
    })
}

impl PyCommand {
    /// The command the Rust side holds.
    pub const fn command(&self) -> Command {
        self.inner
    }
}

#[pymethods]
impl PyCommand {
    /// The discrete action's name, or `None` for a velocity.
    #[getter]
    fn action(&self) -> Option<&'static str> {
        match self.inner {
            Command::Discrete(a) => Some(action_name(a)),
            Command::Velocity(_) => None,
        }
    }

    /// Habitat's number of the action (stop 0, `move_forward` 1, `turn_left` 2,
    /// `turn_right` 3), or `None` for a velocity.
    #[getter]
    fn habitat_action(&self) -> Option<u8> {
        match self.inner {
            Command::Discrete(Action::Stop) => Some(0),
            Command::Discrete(Action::Forward) => Some(1),
            Command::Discrete(Action::TurnLeft) => Some(2),
            Command::Discrete(Action::TurnRight) => Some(3),
            Command::Velocity(_) => None,
        }
    }

    /// Forward speed of a velocity command, m/s (`None` for a discrete one).
    #[getter]
    fn v_mps(&self) -> Option<f64> {
        match self.inner {
            Command::Velocity(v) => Some(v.v_mps),
            Command::Discrete(_) => None,
        }
    }

    /// Turn rate of a velocity command, rad/s counter-clockwise.
    #[getter]
    fn w_radps(&self) -> Option<f64> {
        match self.inner {
            Command::Velocity(v) => Some(v.w_radps),
            Command::Discrete(_) => None,
        }
    }

    /// Whether this ends the subtask.
    #[getter]
    fn is_stop(&self) -> bool {
        self.inner.is_stop()
    }

    /// `stopped` or `budget` on the step that ends the subtask, else `None`.
    #[getter]
    fn end(&self) -> Option<&'static str> {
        self.end.map(|e| match e {
            SubtaskEnd::Stopped => "stopped",
            SubtaskEnd::BudgetExhausted => "budget",
        })
    }

    /// On the step that ends the subtask, how it ended: a dict with `result`
    /// (`found`, `not_found`, `budget`) and its fields (`found`: `object`, `category`,
    /// `position_xy` in the memory's frame, `accepted_by`; `not_found`: `reason`);
    /// else `None`.
    #[getter]
    fn result<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(r) = &self.result else {
            return Ok(None);
        };
        let text = serde_json::to_string(r).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(Some(py.import("json")?.call_method1("loads", (text,))?))
    }

    fn __str__(&self) -> String {
        match self.inner {
            Command::Discrete(a) => action_name(a).to_owned(),
            Command::Velocity(v) => format!("velocity({:.3} m/s, {:.3} rad/s)", v.v_mps, v.w_radps),
        }
    }

    fn __repr__(&self) -> String {
        format!("Command({})", self.__str__())
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        if let Ok(s) = other.extract::<String>() {
            return self.__str__() == s;
        }
        other
            .cast::<Self>()
            .is_ok_and(|c| c.get().inner == self.inner)
    }
}

/// The navigator's tunables a Python caller may set, with the camera and grid.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The navigator's parameters.
    pub config: NavigatorConfig,
    /// Horizontal field of view for frames given without intrinsics, degrees.
    pub hfov_deg: f64,
    /// Map cell size, metres.
    pub resolution_m: f64,
    /// Whether commands are velocities (pure pursuit) rather than discrete actions.
    pub velocity: bool,
}

/// A method variant by name (`ssmg-lhp`, ...), or a `ValueError` listing the names.
pub fn variant_of(name: &str) -> PyResult<Variant> {
    Variant::by_name(name).ok_or_else(|| {
        let names: Vec<&str> = Variant::NAMED.iter().map(|(n, _)| *n).collect();
        PyValueError::new_err(format!("unknown variant {name:?} ({})", names.join(", ")))
    })
}

/// A memory-file error as the Python exception that fits it.
fn graph_err(e: &ssmg_graph::GraphError) -> PyErr {
    match e {
        ssmg_graph::GraphError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// A Python value as a configuration document: dicts, lists and tuples, str, bool,
/// int, float and None; anything else (or a float that is not finite) is an error
/// naming where it is.
fn document(v: &Bound<'_, PyAny>, at: &str) -> PyResult<serde_json::Value> {
    use serde_json::Value;
    let bad = |what: &str| PyTypeError::new_err(format!("{at}: {what}"));
    if v.is_none() {
        return Ok(Value::Null);
    }
    // bool first: a Python bool is an int too.
    if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if v.is_instance_of::<pyo3::types::PyInt>() {
        return match (v.extract::<i64>(), v.extract::<u64>()) {
            (Ok(i), _) => Ok(Value::from(i)),
            (_, Ok(u)) => Ok(Value::from(u)),
            _ => Err(bad("an integer too large for any key")),
        };
    }
    if v.is_instance_of::<pyo3::types::PyFloat>() {
        let x: f64 = v.extract()?;
        return serde_json::Number::from_f64(x)
            .map(Value::Number)
            .ok_or_else(|| PyValueError::new_err(format!("{at}: {x} is not a finite number")));
    }
    if let Ok(text) = v.extract::<String>() {
        return Ok(Value::String(text));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut map = serde_json::Map::new();
        for (k, item) in d.iter() {
            let key: String = k.extract().map_err(|_| bad("a dict's keys must be str"))?;
            let inner = document(&item, &format!("{at}.{key}"))?;
            map.insert(key, inner);
        }
        return Ok(Value::Object(map));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<pyo3::types::PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = v.extract()?;
        return items
            .iter()
            .enumerate()
            .map(|(i, item)| document(item, &format!("{at}[{i}]")))
            .collect::<PyResult<Vec<_>>>()
            .map(Value::Array);
    }
    Err(bad(&format!(
        "a {} is no configuration value",
        v.get_type().name()?
    )))
}

/// Reads a config dict: the navigator's keys (every key of `NavigatorConfig`, nested
/// ones as dicts: `{"memory": {"occupancy": {"max_depth_m": 4.0}}}`) through the same
/// reader as a configuration file, so that an unknown or ill-typed key is one
/// `ValueError` naming it (`config.step_budget: invalid type: ...`); and the keys of
/// Python's own (`hfov_deg`, `resolution_m`, `control`, the depth range and extent
/// shortcuts, the Habitat agent's).
pub fn settings(config: Option<&Bound<'_, PyDict>>, variant: &str) -> PyResult<Settings> {
    let variant = variant_of(variant)?;
    let mut s = Settings {
        config: NavigatorConfig {
            variant,
            ..NavigatorConfig::default()
        },
        hfov_deg: 79.0,
        resolution_m: 0.05,
        velocity: false,
    };
    let Some(config) = config else {
        return Ok(s);
    };
    let mut navigator = serde_json::Map::new();
    let (mut min_depth, mut max_depth, mut extent) = (None, None, None);
    for (k, v) in config.iter() {
        let key: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err("config's keys must be str"))?;
        let at = format!("config.{key}");
        let f = || {
            v.extract::<f64>()
                .map_err(|_| PyValueError::new_err(format!("{at}: expected a number")))
        };
        match key.as_str() {
            "hfov_deg" => s.hfov_deg = f()?,
            "resolution_m" => s.resolution_m = f()?,
            "control" => {
                s.velocity = match v.extract::<String>().ok().as_deref() {
                    Some("discrete") => false,
                    Some("velocity") => true,
                    _ => {
                        return Err(PyValueError::new_err(format!(
                            "{at}: expected \"discrete\" or \"velocity\""
                        )));
                    }
                };
            }
            // The depth sensor's usable range, for every map (ssmg_map::DepthReading).
            "min_depth_m" => min_depth = Some(f()? as f32),
            "max_depth_m" => max_depth = Some(f()? as f32),
            "max_extent_m" => extent = Some(f()?),
            // Keys the Habitat agent reads; the navigator ignores them.
            "camera_height_m" | "agent_radius_m" | "normalize_depth" | "bounds" => {}
            _ => {
                navigator.insert(key.clone(), document(&v, &at)?);
            }
        }
    }
    navigator
        .entry("variant")
        .or_insert_with(|| serde_json::to_value(variant).unwrap_or_default());
    let mut c: NavigatorConfig = ssmg_policy::from_document(serde_json::Value::Object(navigator))
        .map_err(|e| match e {
        PolicyError::InvalidConfig(m) => PyValueError::new_err(format!("config.{m}")),
        other => policy_err(&other),
    })?;
    if let Some(m) = min_depth {
        c.memory.occupancy.min_depth_m = m;
        c.memory.objects.min_depth_m = m;
    }
    if let Some(m) = max_depth {
        c.memory.occupancy.max_depth_m = m;
        c.memory.objects.max_depth_m = m;
    }
    if let Some(e) = extent {
        c.memory.occupancy.max_extent_m = e;
    }
    s.config = c;
    if !(s.hfov_deg.is_finite() && s.hfov_deg > 1.0 && s.hfov_deg < 179.0) {
        return Err(PyValueError::new_err(format!(
            "config[\"hfov_deg\"] {} is not between 1 and 179",
            s.hfov_deg
        )));
    }
    if !(s.resolution_m.is_finite() && (0.01..=1.0).contains(&s.resolution_m)) {
        return Err(PyValueError::new_err(format!(
            "config[\"resolution_m\"] {} is not between 0.01 and 1",
            s.resolution_m
        )));
    }
    s.config.validate().map_err(|e| policy_err(&e))?;
    Ok(s)
}

/// The memory grid: `bounds` `(x_min, y_min, x_max, y_max)` metres if given (a building
/// whose size is known), else 50 m square around the origin; it grows as needed, within
/// `max_extent_m` of its centre. Bounds wider than the extent's square are refused:
/// the grid's memory is what the extent bounds.
pub fn grid_of(
    bounds: Option<(f64, f64, f64, f64)>,
    resolution_m: f64,
    max_extent_m: f64,
) -> PyResult<GridSpec> {
    let (x0, y0, x1, y1) = bounds.unwrap_or((-25.0, -25.0, 25.0, 25.0));
    let ok = [x0, y0, x1, y1]
        .iter()
        .all(|v| v.is_finite() && v.abs() <= 1000.0);
    if !ok || x1 <= x0 || y1 <= y0 {
        return Err(PyValueError::new_err(format!(
            "bounds ({x0}, {y0}, {x1}, {y1}) is not (x_min, y_min, x_max, y_max) within 1 km"
        )));
    }
    let side = 2.0 * max_extent_m;
    if x1 - x0 > side || y1 - y0 > side {
        return Err(PyValueError::new_err(format!(
            "bounds ({x0}, {y0}, {x1}, {y1}) is wider than {side} m, the map's extent \
             (config[\"max_extent_m\"] {max_extent_m} m around its centre)"
        )));
    }
    // A whole number of cells up to rounding is that number, not one more.
    let cells = |a: f64, b: f64| ((b - a) / resolution_m - 1e-6).ceil().max(1.0) as usize;
    GridSpec::new(resolution_m, [x0, y0], cells(x0, x1), cells(y0, y1))
        .map_err(|e| PyValueError::new_err(format!("bounds: {e}")))
}

/// The SSMG-Nav navigator. Give it a goal with `next_goal`, then call `step` with each
/// RGB-D frame and pose until the command's `end` is set; memory is kept between goals.
#[pyclass(name = "Navigator", module = "ssmg")]
pub struct PyNavigator {
    nav: Mutex<Navigator>,
    /// The thread holding `nav` (0: none): a call from that thread while it holds it
    /// is a model calling back into the navigator.
    owner: AtomicU64,
    hfov_deg: f64,
    /// What the Python models noticed (a detector's list cut to the limit), for
    /// [`PyNavigator::events`].
    notes: models::Notes,
    /// What an open-vocabulary detector looks for, set as each goal begins.
    look_for: Option<models::LookFor>,
}

/// This thread's number for [`PyNavigator::owner`] (from 1).
fn thread_number() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    thread_local! {
        static NUMBER: u64 = NEXT.fetch_add(1, Ordering::Relaxed);
    }
    NUMBER.with(|n| *n)
}

/// The navigator, held: lets go of the owner mark when dropped.
struct Held<'a> {
    guard: std::sync::MutexGuard<'a, Navigator>,
    owner: &'a AtomicU64,
}

impl std::ops::Deref for Held<'_> {
    type Target = Navigator;
    fn deref(&self) -> &Navigator {
        &self.guard
    }
}

impl std::ops::DerefMut for Held<'_> {
    fn deref_mut(&mut self) -> &mut Navigator {
        &mut self.guard
    }
}

impl Drop for Held<'_> {
    fn drop(&mut self) {
        self.owner.store(0, Ordering::Release);
    }
}

/// The models of a navigator from its keyword arguments, and what its detector looks
/// for when it is an open-vocabulary one.
fn models_of(
    kwargs: &ModelArgs<'_, '_>,
    notes: &models::Notes,
) -> PyResult<(Models, Option<models::LookFor>)> {
    let (detector, look_for) = models::detector(kwargs.detector, notes)?;
    Ok((
        Models {
            detector,
            scorer: models::scorer(kwargs.scorer)?,
            captioner: models::captioner(kwargs.captioner)?,
            reasoner: models::reasoner(kwargs.reasoner, kwargs.chat_model)?,
        },
        look_for,
    ))
}

struct ModelArgs<'a, 'py> {
    detector: Option<&'a Bound<'py, PyAny>>,
    captioner: Option<&'a Bound<'py, PyAny>>,
    scorer: Option<&'a Bound<'py, PyAny>>,
    reasoner: Option<&'a Bound<'py, PyAny>>,
    chat_model: Option<&'a Bound<'py, PyAny>>,
}

fn controller(s: &Settings) -> Box<dyn Controller + Send> {
    if s.velocity {
        Box::new(PurePursuit::default())
    } else {
        Box::new(DiscreteController::default())
    }
}

impl PyNavigator {
    fn build(s: &Settings, memory: Memory, models: &ModelArgs<'_, '_>) -> PyResult<Self> {
        let notes = models::Notes::default();
        let (models, look_for) = models_of(models, &notes)?;
        let nav = Navigator::with_memory(
            s.config.clone(),
            memory,
            models,
            controller(s),
            Box::new(LongHorizon::default()),
        )
        .map_err(|e| policy_err(&e))?;
        Ok(Self {
            nav: Mutex::new(nav),
            owner: AtomicU64::new(0),
            hfov_deg: s.hfov_deg,
            notes,
            look_for,
        })
    }

    /// The navigator, waited for with the interpreter's lock let go (another thread
    /// stepping may need it for its Python models), never while holding it. A call
    /// from the thread that holds the navigator, a model calling back into it from
    /// inside `step`, is a `RuntimeError`, not a hang.
    fn lock(&self, py: Python<'_>) -> PyResult<Held<'_>> {
        let me = thread_number();
        loop {
            match self.nav.try_lock() {
                Ok(guard) => {
                    self.owner.store(me, Ordering::Release);
                    return Ok(Held {
                        guard,
                        owner: &self.owner,
                    });
                }
                Err(std::sync::TryLockError::Poisoned(_)) => {
                    return Err(PyRuntimeError::new_err(
                        "the navigator failed in an earlier call",
                    ));
                }
                Err(std::sync::TryLockError::WouldBlock) => {
                    if self.owner.load(Ordering::Acquire) == me {
                        return Err(PyRuntimeError::new_err(
                            "the navigator was called from inside one of its own models (a model's \
                             detect, score, caption or complete called step, events or another \
                             navigator method): that call would wait for itself",
                        ));
                    }
                    py.detach(|| std::thread::sleep(std::time::Duration::from_micros(200)));
                }
            }
        }
    }
}

#[pymethods]
impl PyNavigator {
    #[new]
    #[pyo3(signature = (config=None, *, variant="ssmg-lhp", detector=None, captioner=None,
                        scorer=None, reasoner=None, chat_model=None, bounds=None))]
    #[allow(clippy::too_many_arguments)] // Python keyword arguments, one per model.
    fn new(
        config: Option<&Bound<'_, PyDict>>,
        variant: &str,
        detector: Option<&Bound<'_, PyAny>>,
        captioner: Option<&Bound<'_, PyAny>>,
        scorer: Option<&Bound<'_, PyAny>>,
        reasoner: Option<&Bound<'_, PyAny>>,
        chat_model: Option<&Bound<'_, PyAny>>,
        bounds: Option<(f64, f64, f64, f64)>,
    ) -> PyResult<Self> {
        let s = settings(config, variant)?;
        let extent = s.config.memory.occupancy.max_extent_m;
        let memory = Memory::new(
            grid_of(bounds, s.resolution_m, extent)?,
            s.config.memory.clone(),
        )
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let models = ModelArgs {
            detector,
            captioner,
            scorer,
            reasoner,
            chat_model,
        };
        Self::build(&s, memory, &models)
    }

    /// A navigator that starts from a saved memory (`memory.save(path)`).
    #[staticmethod]
    #[pyo3(signature = (path, config=None, *, variant="ssmg-lhp", detector=None,
                        captioner=None, scorer=None, reasoner=None, chat_model=None))]
    #[allow(clippy::too_many_arguments)] // As `Navigator(...)`, with the path.
    fn load(
        py: Python<'_>,
        path: std::path::PathBuf,
        config: Option<&Bound<'_, PyDict>>,
        variant: &str,
        detector: Option<&Bound<'_, PyAny>>,
        captioner: Option<&Bound<'_, PyAny>>,
        scorer: Option<&Bound<'_, PyAny>>,
        reasoner: Option<&Bound<'_, PyAny>>,
        chat_model: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let s = settings(config, variant)?;
        let memory = py
            .detach(|| Memory::load(&path))
            .map_err(|e| graph_err(&e))?;
        let models = ModelArgs {
            detector,
            captioner,
            scorer,
            reasoner,
            chat_model,
        };
        Self::build(&s, memory, &models)
    }

    /// Forgets everything (a new building, a new episode): an empty memory over `bounds`
    /// (as at construction). The models and the configuration stay.
    #[pyo3(signature = (bounds=None))]
    fn clear_memory(&self, py: Python<'_>, bounds: Option<(f64, f64, f64, f64)>) -> PyResult<()> {
        let mut nav = self.lock(py)?;
        let extent = nav.memory().occupancy().config().max_extent_m;
        let spec = grid_of(
            bounds,
            nav.memory().occupancy().spec().resolution_m(),
            extent,
        )?;
        let memory = Memory::new(spec, nav.config().memory.clone())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        *nav.memory_mut() = memory;
        Ok(())
    }

    /// Starts a subtask: a `Goal`, or a category string for an object goal.
    fn next_goal(&self, py: Python<'_>, goal: &Bound<'_, PyAny>) -> PyResult<()> {
        let goal = goal_of(goal)?;
        let mut nav = self.lock(py)?;
        if let Some((categories, fixed, _)) = &self.look_for {
            // The goal's category, the fixed ones, and those in memory (so that what
            // moved is seen again).
            let mut names = vec![goal.category.clone()];
            names.extend(fixed.iter().cloned());
            names.extend(
                nav.memory()
                    .objects()
                    .iter()
                    .map(|o| o.category().to_owned()),
            );
            let mut seen = std::collections::BTreeSet::new();
            names.retain(|n| seen.insert(n.clone()));
            categories.set(names);
        }
        nav.next_goal(goal).map_err(|e| policy_err(&e))
    }

    /// One step: colour `(H, W, 3) uint8`, depth `(H, W)` or `(H, W, 1) float32` metres,
    /// `world_from_camera` 4 x 4 (optical frame: z forward, x right, y down), and the
    /// base pose `(x_m, y_m, yaw_rad)`; `intrinsics` `(fx, fy, cx, cy)` in pixels, or
    /// the config's field of view. Returns the command.
    #[pyo3(signature = (rgb, depth, world_from_camera, base_pose, intrinsics=None))]
    fn step(
        &self,
        py: Python<'_>,
        rgb: &Bound<'_, PyAny>,
        depth: &Bound<'_, PyAny>,
        world_from_camera: &Bound<'_, PyAny>,
        base_pose: &Bound<'_, PyAny>,
        intrinsics: Option<(f32, f32, f32, f32)>,
    ) -> PyResult<PyCommand> {
        let rgb = convert::rgb(rgb, "rgb")?;
        let frame = convert::depth_frame(depth, world_from_camera, intrinsics, self.hfov_deg)?;
        let depth = frame.depth();
        if (rgb.width(), rgb.height()) != (depth.width(), depth.height()) {
            return Err(PyValueError::new_err(format!(
                "rgb is {} x {} pixels, depth {} x {}: they must agree",
                rgb.width(),
                rgb.height(),
                depth.width(),
                depth.height()
            )));
        }
        let base = convert::pose2(base_pose, "base_pose")?;
        let obs = DriverObservation::new(Observation { rgb, frame }, base);
        let mut guard = self.lock(py)?;
        let nav = &mut *guard;
        let out = py.detach(move || {
            nav.step(&obs).map(|o| {
                let r = o.end.map(|e| nav.result(e));
                (o, r)
            })
        });
        drop(guard);
        // Ctrl-C or sys.exit() inside a model stops the step's caller, as in Python.
        if let Some(e) = models::take_interrupt() {
            return Err(e);
        }
        let (out, result) = out.map_err(|e| policy_err(&e))?;
        Ok(PyCommand {
            inner: out.command,
            end: out.end,
            result,
        })
    }

    /// The events since the last call: dicts with `kind` (`stage`, `recovery`, `belief`,
    /// `verification`), `step`, a readable `detail`, and the kind's fields.
    fn events<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let events = self.lock(py)?.take_events();
        let out = PyList::empty(py);
        for e in &events {
            out.append(event_dict(py, e)?)?;
        }
        let refused = self
            .look_for
            .iter()
            .flat_map(|(_, _, r)| r.take())
            .map(|why| format!("box refused: {why}"));
        for note in self.notes.take().into_iter().chain(refused) {
            let d = PyDict::new(py);
            d.set_item("kind", "model")?;
            d.set_item("detail", note)?;
            out.append(d)?;
        }
        Ok(out)
    }

    /// The stage: `idle`, `retrieval`, `exploring`, `revisiting`, `waypoint`, `done`.
    #[getter]
    fn stage(&self, py: Python<'_>) -> PyResult<String> {
        Ok(stage_name(self.lock(py)?.stage()))
    }

    /// Steps of the current subtask.
    #[getter]
    fn steps(&self, py: Python<'_>) -> PyResult<u32> {
        Ok(self.lock(py)?.steps())
    }

    /// Questions put to the reasoner in the current subtask.
    #[getter]
    fn reasoner_calls(&self, py: Python<'_>) -> PyResult<u32> {
        Ok(self.lock(py)?.reasoner_calls())
    }

    /// The memory: maps, skeleton, objects; `save(path)`.
    #[getter]
    fn memory(slf: Bound<'_, Self>) -> PyMemory {
        PyMemory { nav: slf.unbind() }
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let nav = self.lock(py)?;
        Ok(format!(
            "Navigator(stage={}, steps={})",
            stage_name(nav.stage()),
            nav.steps()
        ))
    }
}

fn stage_name(stage: ssmg_policy::Stage) -> String {
    format!("{stage:?}").to_lowercase()
}

fn event_dict<'py>(py: Python<'py>, e: &NavEvent) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match e {
        NavEvent::Stage {
            step,
            from,
            to,
            reason,
            target,
        } => {
            d.set_item("kind", "stage")?;
            d.set_item("step", step)?;
            d.set_item("from", stage_name(*from))?;
            d.set_item("to", stage_name(*to))?;
            d.set_item("reason", reason.tag())?;
            d.set_item("target", target.map(|t| format!("{t:?}")))?;
            d.set_item(
                "detail",
                format!("{} -> {}: {reason}", stage_name(*from), stage_name(*to)),
            )?;
        }
        NavEvent::Recovery {
            step,
            kind,
            target,
            detail,
        } => {
            d.set_item("kind", "recovery")?;
            d.set_item("step", step)?;
            d.set_item("recovery", format!("{kind:?}"))?;
            d.set_item("target", target.map(|t| format!("{t:?}")))?;
            d.set_item("detail", detail.to_string())?;
        }
        NavEvent::Belief {
            step,
            floor,
            node,
            value,
            reason,
            source,
        } => {
            d.set_item("kind", "belief")?;
            d.set_item("step", step)?;
            d.set_item("floor", floor)?;
            d.set_item("node", node.0)?;
            d.set_item("value", value)?;
            let source = source.map_or_else(|| "value_map".to_owned(), |s| s.to_string());
            d.set_item("source", &source)?;
            d.set_item(
                "detail",
                format!("node {node}: {value:.2} ({source}) {reason}"),
            )?;
        }
        NavEvent::Verification {
            step,
            floor,
            object,
            is_target,
            confidence,
        } => {
            d.set_item("kind", "verification")?;
            d.set_item("step", step)?;
            d.set_item("floor", floor)?;
            d.set_item("object", object.0)?;
            d.set_item("is_target", is_target)?;
            d.set_item("confidence", confidence)?;
            let verdict = if *is_target { "is" } else { "is not" };
            d.set_item(
                "detail",
                format!("object {} {verdict} the target ({confidence:.2})", object.0),
            )?;
        }
    }
    Ok(d)
}

/// A navigator's memory: the occupancy, skeleton and objects it has built.
#[pyclass(name = "Memory", module = "ssmg", frozen)]
pub struct PyMemory {
    nav: Py<PyNavigator>,
}

impl PyMemory {
    fn with<R>(&self, py: Python<'_>, f: impl FnOnce(&Memory) -> R) -> PyResult<R> {
        let nav = self.nav.bind(py).borrow();
        let guard = nav.lock(py)?;
        Ok(f(guard.memory()))
    }
}

#[pymethods]
impl PyMemory {
    /// Writes the memory to a file (versioned, checked on load).
    fn save(&self, py: Python<'_>, path: std::path::PathBuf) -> PyResult<()> {
        self.with(py, |m| m.save(&path))?
            .map_err(|e| PyOSError::new_err(e.to_string()))
    }

    /// Skeleton nodes of the memory graph.
    #[getter]
    fn node_count(&self, py: Python<'_>) -> PyResult<usize> {
        self.with(py, |m| {
            m.skeleton()
                .map_or(0, ssmg_skeleton::SkeletonGraph::node_count)
        })
    }

    /// Objects in the object map: dicts with `id`, `category`, `x_m`, `y_m`.
    #[getter]
    fn objects<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let objects: Vec<(u32, String, f64, f64)> = self.with(py, |m| {
            m.objects()
                .iter()
                .map(|o| {
                    let c = o.centroid_xy();
                    (o.id().0, o.category().to_owned(), c.x, c.y)
                })
                .collect()
        })?;
        let out = PyList::empty(py);
        for (id, category, x, y) in objects {
            let d = PyDict::new(py);
            d.set_item("id", id)?;
            d.set_item("category", category)?;
            d.set_item("x_m", x)?;
            d.set_item("y_m", y)?;
            out.append(d)?;
        }
        Ok(out)
    }

    /// Cells of the occupancy grid that are free, occupied, unknown.
    #[getter]
    fn cell_counts(&self, py: Python<'_>) -> PyResult<(usize, usize, usize)> {
        use ssmg_map::CellState;
        self.with(py, |m| {
            let states = m.occupancy().state_grid();
            let n = |s| states.data().iter().filter(|&&c| c == s).count();
            (
                n(CellState::Free),
                n(CellState::Occupied),
                n(CellState::Unknown),
            )
        })
    }
}
