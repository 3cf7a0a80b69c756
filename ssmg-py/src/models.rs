//! Models written in Python, and models built in Rust, behind the navigator's seams.
//!
//! Any Python object with `detect(obs)`, `score(obs, text)`, `caption(obs)` or a chat
//! model's `complete(messages)` becomes the Rust trait object; an exception it raises,
//! or an answer of the wrong kind, becomes the seam's error (the navigator then reports
//! `PerceptionFailed` or `ReasonerFailed` with the exception's type and message and goes
//! on). `KeyboardInterrupt` and `SystemExit` are not model failures: no model is
//! called after one, and the navigator's `step` raises it once the step is over. A
//! model left out is a null model. Native models (the simulator's, the
//! OpenAI-compatible client) are [`NativeModel`]s, handed over to the navigator whole.

use std::sync::{Arc, Mutex};

use pyo3::exceptions::{PyKeyboardInterrupt, PySystemExit, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
use ssmg_map::{
    Captioner, Detection, Detector, InstanceMask, MapError, Observation, PixelBox, RelevanceScorer,
};
use ssmg_vlm::{ChatModel, ChatRequest, ChatResponse, NoReasoner, Part, Reasoner, Role, VlmError};

use crate::convert::{depth_array, pose_array, rgb_array};

/// A `KeyboardInterrupt` or `SystemExit` a model raised, waiting for the step that
/// called it to end (Python delivers them to the main thread, so one slot serves).
static INTERRUPT: Mutex<Option<PyErr>> = Mutex::new(None);

/// The interrupt a model raised since the last call, if any.
pub fn take_interrupt() -> Option<PyErr> {
    INTERRUPT.lock().ok().and_then(|mut slot| slot.take())
}

fn interrupted() -> bool {
    INTERRUPT.lock().is_ok_and(|slot| slot.is_some())
}

/// What a model's exception becomes: its description, and an interrupt kept for the
/// step's caller.
fn failure(py: Python<'_>, err: PyErr) -> String {
    let text = describe(py, &err);
    if (err.is_instance_of::<PyKeyboardInterrupt>(py) || err.is_instance_of::<PySystemExit>(py))
        && let Ok(mut slot) = INTERRUPT.lock()
    {
        slot.get_or_insert(err);
    }
    text
}

/// What the Python models of one navigator noticed for its events (a detector's list
/// cut to [`MAX_DETECTIONS`]).
#[derive(Debug, Clone, Default)]
pub struct Notes(Arc<Mutex<Vec<String>>>);

impl Notes {
    fn push(&self, note: String) {
        if let Ok(mut v) = self.0.lock()
            && v.len() < 1000
        {
            v.push(note);
        }
    }

    /// The notes since the last call.
    pub fn take(&self) -> Vec<String> {
        self.0
            .lock()
            .map(|mut v| std::mem::take(&mut *v))
            .unwrap_or_default()
    }
}

/// Most detections taken from one `detect()` call: the rest are dropped, with a note.
pub const MAX_DETECTIONS: usize = 256;

/// `ValueError: boom (detector.py, line 12)`: what a Python exception says, where it
/// was raised.
pub fn describe(py: Python<'_>, err: &PyErr) -> String {
    let kind = err
        .get_type(py)
        .name()
        .map_or_else(|_| "Exception".to_owned(), |n| n.to_string());
    let message = err.value(py).to_string();
    let place = err
        .traceback(py)
        .and_then(|tb| tb.format().ok())
        .and_then(|text| {
            text.lines()
                .rev()
                .find(|l| l.trim_start().starts_with("File "))
                .map(|l| l.trim().trim_start_matches("File ").to_owned())
        });
    match place {
        Some(p) => format!("{kind}: {message} (at {p})"),
        None => format!("{kind}: {message}"),
    }
}

/// A Python model's failure, as the map crate's perception error.
#[derive(Debug)]
struct ModelFailure(String);

impl std::fmt::Display for ModelFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ModelFailure {}

fn perception(text: impl Into<String>) -> MapError {
    MapError::Perception(Box::new(ModelFailure(text.into())))
}

/// The observation a Python model is shown: `rgb (H, W, 3) uint8`, `depth (H, W)
/// float32` metres, `world_from_camera` 4 x 4, `intrinsics` (fx, fy, cx, cy).
#[pyclass(name = "Observation", module = "ssmg", frozen)]
pub struct PyObservation {
    inner: Observation,
}

impl PyObservation {
    /// Wraps a copy of an observation.
    pub fn new(inner: Observation) -> Self {
        Self { inner }
    }
}

#[pymethods]
impl PyObservation {
    /// The colour image, `(H, W, 3) uint8`.
    #[getter]
    fn rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        rgb_array(py, &self.inner.rgb)
    }

    /// Depth along the optical axis, metres, `(H, W) float32`.
    #[getter]
    fn depth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        depth_array(py, self.inner.frame.depth())
    }

    /// The camera's pose in the world, a 4 x 4 array.
    #[getter]
    fn world_from_camera<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        pose_array(py, self.inner.frame.world_from_camera())
    }

    /// `(fx, fy, cx, cy)` in pixels.
    #[getter]
    fn intrinsics(&self) -> (f32, f32, f32, f32) {
        let k = self.inner.frame.intrinsics();
        (k.fx(), k.fy(), k.cx(), k.cy())
    }

    fn __repr__(&self) -> String {
        format!(
            "Observation({} x {})",
            self.inner.rgb.width(),
            self.inner.rgb.height()
        )
    }
}

/// Calls `method` on a Python model with the observation (and more arguments).
fn call_with_observation<'py>(
    py: Python<'py>,
    model: &Py<PyAny>,
    method: &str,
    observation: &Observation,
    extra: Option<&str>,
) -> Result<Bound<'py, PyAny>, MapError> {
    if interrupted() {
        return Err(perception("not called: interrupted"));
    }
    let obs = Py::new(py, PyObservation::new(observation.clone()))
        .map_err(|e| perception(failure(py, e)))?;
    let answer = match extra {
        Some(text) => model.call_method1(py, method, (obs, text)),
        None => model.call_method1(py, method, (obs,)),
    };
    answer
        .map(|a| a.into_bound(py))
        .map_err(|e| perception(failure(py, e)))
}

/// A detector written in Python: `detect(obs) -> list[Detection]` (or dicts with the
/// same keys); at most [`MAX_DETECTIONS`] of a list are taken.
pub struct PyDetector(pub Py<PyAny>, pub Notes);

impl Detector for PyDetector {
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError> {
        Python::attach(|py| {
            let answer = call_with_observation(py, &self.0, "detect", observation, None)?;
            let (w, h) = (observation.rgb.width(), observation.rgb.height());
            let list = answer.cast::<PyList>().map_err(|_| {
                perception(format!(
                    "detect() returned {}, not a list of detections",
                    type_name(&answer)
                ))
            })?;
            if list.len() > MAX_DETECTIONS {
                self.1.push(format!(
                    "detect() returned {} detections; the first {MAX_DETECTIONS} were taken",
                    list.len()
                ));
            }
            list.iter()
                .take(MAX_DETECTIONS)
                .enumerate()
                .map(|(i, item)| {
                    detection(&item, w, h)
                        .map_err(|why| perception(format!("detection {i}: {why}")))
                })
                .collect()
        })
    }
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "?".to_owned(), |n| n.to_string())
}

/// A field of a detection: an attribute of a `Detection`, or a key of a dict.
fn field<'py>(item: &Bound<'py, PyAny>, name: &str) -> Option<Bound<'py, PyAny>> {
    if let Ok(d) = item.cast::<PyDict>() {
        d.get_item(name).ok().flatten().filter(|v| !v.is_none())
    } else {
        item.getattr(name).ok().filter(|v| !v.is_none())
    }
}

/// One detection from Python, checked against the image size.
fn detection(item: &Bound<'_, PyAny>, w: usize, h: usize) -> Result<Detection, String> {
    let category: String = field(item, "category")
        .ok_or("no category")?
        .extract()
        .map_err(|_| "category is not a str")?;
    let score: f32 = field(item, "score")
        .ok_or("no score")?
        .extract()
        .map_err(|_| "score is not a number")?;
    if !(0.0..=1.0).contains(&score) {
        return Err(format!("score {score} is not in [0, 1]"));
    }
    let (u0, v0, u1, v1): (i64, i64, i64, i64) = field(item, "box")
        .ok_or("no box")?
        .extract()
        .map_err(|_| "box is not (u_min, v_min, u_max, v_max) in pixels")?;
    let inside = |a: i64, b: i64, n: usize| 0 <= a && a < b && b <= n as i64;
    if !(inside(u0, u1, w) && inside(v0, v1, h)) {
        return Err(format!(
            "box ({u0}, {v0}, {u1}, {v1}) is empty or outside the {w} x {h} image"
        ));
    }
    let bbox = PixelBox {
        u_min: u0 as usize,
        v_min: v0 as usize,
        u_max: u1 as usize,
        v_max: v1 as usize,
    };
    let mask = match field(item, "mask") {
        None => InstanceMask::from_box(w, h, bbox),
        Some(m) => {
            let (bits, (mh, mw)) = crate::convert::mask(&m, "mask").map_err(|e| e.to_string())?;
            if (mw, mh) != (w, h) {
                return Err(format!("mask is {mh} x {mw}, the image {h} x {w}"));
            }
            InstanceMask::new(w, h, bits).map_err(|e| e.to_string())?
        }
    };
    Ok(Detection {
        bbox,
        score,
        category,
        mask,
    })
}

/// A relevance scorer written in Python: `score(obs, text) -> float`.
pub struct PyScorer(pub Py<PyAny>);

impl RelevanceScorer for PyScorer {
    fn score(&mut self, observation: &Observation, text: &str) -> Result<f32, MapError> {
        Python::attach(|py| {
            let answer = call_with_observation(py, &self.0, "score", observation, Some(text))?;
            let v: f64 = answer.extract().map_err(|_| {
                perception(format!(
                    "score() returned {}, not a float",
                    type_name(&answer)
                ))
            })?;
            if v.is_finite() {
                Ok(v as f32)
            } else {
                Err(perception(format!("score() returned {v}")))
            }
        })
    }
}

/// A captioner written in Python: `caption(obs) -> str`.
pub struct PyCaptioner(pub Py<PyAny>);

impl Captioner for PyCaptioner {
    fn caption(&mut self, observation: &Observation) -> Result<String, MapError> {
        Python::attach(|py| {
            let answer = call_with_observation(py, &self.0, "caption", observation, None)?;
            answer.extract().map_err(|_| {
                perception(format!(
                    "caption() returned {}, not a str",
                    type_name(&answer)
                ))
            })
        })
    }
}

/// A chat model written in Python: `complete(messages) -> str`, each message a dict
/// `{"role": "system" | "user" | "assistant", "content": [parts]}`, each part
/// `{"type": "text", "text": str}` or `{"type": "image", "png": bytes}`.
pub struct PyChatModel(pub Py<PyAny>);

impl ChatModel for PyChatModel {
    fn complete(&mut self, request: &ChatRequest) -> Result<ChatResponse, VlmError> {
        Python::attach(|py| {
            if interrupted() {
                return Err(VlmError::Model("not called: interrupted".into()));
            }
            let messages =
                messages_to_python(py, request).map_err(|e| VlmError::Model(failure(py, e)))?;
            let answer = self
                .0
                .call_method1(py, "complete", (messages,))
                .map_err(|e| VlmError::Model(failure(py, e)))?;
            let text: String = answer.extract(py).map_err(|_| {
                VlmError::Model(format!(
                    "complete() returned {}, not a str",
                    type_name(answer.bind(py))
                ))
            })?;
            Ok(ChatResponse {
                text,
                usage: None,
                attempts: 1,
            })
        })
    }
}

fn messages_to_python<'py>(py: Python<'py>, request: &ChatRequest) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for m in &request.messages {
        let d = PyDict::new(py);
        d.set_item(
            "role",
            match m.role {
                Role::System => "system",
                Role::User => "user",
                Role::Assistant => "assistant",
            },
        )?;
        let parts = PyList::empty(py);
        for p in &m.parts {
            let pd = PyDict::new(py);
            match p {
                Part::Text(t) => {
                    pd.set_item("type", "text")?;
                    pd.set_item("text", t)?;
                }
                Part::ImagePng(png) => {
                    pd.set_item("type", "image")?;
                    pd.set_item("png", PyBytes::new(py, png))?;
                }
            }
            parts.append(pd)?;
        }
        d.set_item("content", parts)?;
        out.append(d)?;
    }
    Ok(out)
}

/// A model built in Rust, held for the navigator that will take it.
pub enum Native {
    /// A detector.
    Detector(Box<dyn Detector + Send>),
    /// An open-vocabulary detector, what it looks for (set as each goal begins) and the
    /// categories it always looks for.
    LookingDetector(Box<dyn Detector + Send>, LookFor),
    /// A scorer.
    Scorer(Box<dyn RelevanceScorer + Send>),
    /// A captioner.
    Captioner(Box<dyn Captioner + Send>),
    /// A reasoner.
    Reasoner(Box<dyn Reasoner + Send>),
}

impl Native {
    const fn role(&self) -> &'static str {
        match self {
            Self::Detector(_) | Self::LookingDetector(..) => "detector",
            Self::Scorer(_) => "scorer",
            Self::Captioner(_) => "captioner",
            Self::Reasoner(_) => "reasoner",
        }
    }
}

/// A model implemented in Rust (the simulator's models, the OpenAI-compatible
/// reasoner). A navigator takes it over when built with it: one model, one navigator.
#[pyclass(name = "NativeModel", module = "ssmg")]
pub struct NativeModel {
    slot: Mutex<Option<Native>>,
    role: &'static str,
}

impl NativeModel {
    /// Holds a model.
    pub fn new(model: Native) -> Self {
        Self {
            role: model.role(),
            slot: Mutex::new(Some(model)),
        }
    }
}

#[pymethods]
impl NativeModel {
    /// `detector`, `scorer`, `captioner` or `reasoner`.
    #[getter]
    fn role(&self) -> &'static str {
        self.role
    }

    fn __repr__(&self) -> String {
        let taken = self.slot.lock().map_or(true, |s| s.is_none());
        format!(
            "NativeModel({}{})",
            self.role,
            if taken { ", in use by a navigator" } else { "" }
        )
    }
}

/// Takes the native model out of `obj` if it is one of this role.
fn take_native(obj: &Bound<'_, PyAny>, arg: &str) -> PyResult<Option<Native>> {
    let Ok(native) = obj.cast::<NativeModel>() else {
        return Ok(None);
    };
    let native = native.borrow();
    let mut slot = native
        .slot
        .lock()
        .map_err(|_| PyValueError::new_err(format!("{arg}: the model is poisoned")))?;
    match slot.take() {
        None => Err(PyValueError::new_err(format!(
            "{arg}: this {} is already in use by another navigator",
            native.role
        ))),
        Some(m) if m.role() == arg => Ok(Some(m)),
        Some(m) => {
            let role = m.role();
            *slot = Some(m);
            Err(PyTypeError::new_err(format!(
                "{arg}: got a native {role}, expected a {arg}"
            )))
        }
    }
}

/// Checks that `obj` has a callable `method`.
fn has_method(obj: &Bound<'_, PyAny>, arg: &str, method: &str) -> PyResult<()> {
    match obj.getattr(method) {
        Ok(m) if m.is_callable() => Ok(()),
        _ => Err(PyTypeError::new_err(format!(
            "{arg} must have a {method}() method (see ssmg.protocols), got {}",
            type_name(obj)
        ))),
    }
}

/// What an open-vocabulary detector looks for, the categories it always does, and
/// where it says why it refused a box.
pub type LookFor = (
    ssmg_policy::vlm_models::Categories,
    Vec<String>,
    ssmg_policy::vlm_models::Refusals,
);

/// The detector for an argument: none, native, or a Python object; and, for a native
/// open-vocabulary one, what it looks for.
pub fn detector(
    obj: Option<&Bound<'_, PyAny>>,
    notes: &Notes,
) -> PyResult<(Box<dyn Detector + Send>, Option<LookFor>)> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok((Box::new(ssmg_map::NoDetector), None));
    };
    match take_native(obj, "detector")? {
        Some(Native::Detector(d)) => return Ok((d, None)),
        Some(Native::LookingDetector(d, look)) => return Ok((d, Some(look))),
        _ => {}
    }
    has_method(obj, "detector", "detect")?;
    Ok((
        Box::new(PyDetector(obj.clone().unbind(), notes.clone())),
        None,
    ))
}

/// The scorer for an argument.
pub fn scorer(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Box<dyn RelevanceScorer + Send>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Box::new(ssmg_map::UniformScorer));
    };
    if let Some(Native::Scorer(s)) = take_native(obj, "scorer")? {
        return Ok(s);
    }
    has_method(obj, "scorer", "score")?;
    Ok(Box::new(PyScorer(obj.clone().unbind())))
}

/// The captioner for an argument.
pub fn captioner(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Box<dyn Captioner + Send>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Box::new(ssmg_map::NoCaptioner));
    };
    if let Some(Native::Captioner(c)) = take_native(obj, "captioner")? {
        return Ok(c);
    }
    has_method(obj, "captioner", "caption")?;
    Ok(Box::new(PyCaptioner(obj.clone().unbind())))
}

/// The reasoner for the `reasoner` and `chat_model` arguments (at most one).
pub fn reasoner(
    reasoner: Option<&Bound<'_, PyAny>>,
    chat_model: Option<&Bound<'_, PyAny>>,
) -> PyResult<Box<dyn Reasoner + Send>> {
    let reasoner = reasoner.filter(|o| !o.is_none());
    let chat_model = chat_model.filter(|o| !o.is_none());
    match (reasoner, chat_model) {
        (Some(_), Some(_)) => Err(PyValueError::new_err(
            "give reasoner or chat_model, not both",
        )),
        (None, None) => Ok(Box::new(NoReasoner)),
        (Some(r), None) => match take_native(r, "reasoner")? {
            Some(Native::Reasoner(r)) => Ok(r),
            _ => Err(PyTypeError::new_err(format!(
                "reasoner must be a native reasoner (ssmg.VlmReasoner, a simulator's), got {}; \
                 a Python model goes in as chat_model",
                type_name(r)
            ))),
        },
        (None, Some(c)) => {
            has_method(c, "chat_model", "complete")?;
            let r = ssmg_vlm::VlmReasoner::new(
                PyChatModel(c.clone().unbind()),
                ssmg_vlm::ReasonerConfig::default(),
            )
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
            Ok(Box::new(r))
        }
    }
}
