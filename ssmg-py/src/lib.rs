//! Python bindings of SSMG-Nav: the native module `ssmg._ssmg` behind the Python
//! package `ssmg` (built by maturin from this crate's `pyproject.toml`).
//!
//! What Python gets, and when to use which:
//! - `ssmg.Navigator`: the whole method. Feed it numpy RGB-D frames and poses; plug in
//!   models written in Python (any object with `detect`, `score`, `caption`, or a chat
//!   model's `complete`), native ones (`ssmg.VlmReasoner`, the simulator's), or none (a
//!   null model: the navigator then explores frontiers and trusts the detector).
//! - `ssmg.skeleton`, `ssmg.plan`, `ssmg.OccupancyGrid`, `ssmg.load_ros_map`: single
//!   stages, for callers who want one piece of the method in their own pipeline.
//! - `ssmg.sim`: the gridworld, its camera, base, simulated models and episodes, and the
//!   runner `ssmg eval` uses, so that Python code is testable without Habitat.
//! - `ssmg.habitat.SsmgAgent` (pure Python, in the package): Habitat's agent interface.
//!
//! The core crates know nothing of Python: every conversion, check and exception
//! mapping lives here. Rust work runs with the GIL released; a Python model re-acquires
//! it for its own call. A wrong array dtype is a `TypeError`, a wrong shape a
//! `ValueError`, each naming the argument and the expected shape; a Python model's
//! exception becomes the navigator's `PerceptionFailed` or `ReasonerFailed` event with
//! the exception's type and message.
//!
//! The Rust side can be used on its own to check shapes before calling in:
//!
//! ```
//! use _ssmg::convert::Layout;
//! assert_eq!(Layout::Depth.size_of(&[480, 640, 1]), Ok((480, 640)));
//! assert!(Layout::Rgb.size_of(&[480, 640]).is_err());
//! ```

// pyo3 extracts Python arguments into owned values (`PathBuf`, `Vec<String>`): a
// pyfunction cannot take them by reference.
#![allow(clippy::needless_pass_by_value)]

pub mod convert;
pub mod models;
pub mod navigator;
#[cfg(feature = "sim")]
pub mod sim;
pub mod tools;

use pyo3::prelude::*;

/// The OpenAI-compatible reasoner (vLLM, llama.cpp, Ollama, hosted endpoints), as a
/// native model for `ssmg.Navigator(reasoner=...)`. The key is read from the
/// environment variable named `api_key_env`, never passed in. `batch_size` nodes or
/// candidates share one question (1: one each).
#[pyfunction]
#[pyo3(signature = (base_url, model, *, api_key_env=None, timeout_s=60.0, batch_size=1))]
fn vlm_reasoner(
    base_url: String,
    model: String,
    api_key_env: Option<String>,
    timeout_s: f64,
    batch_size: usize,
) -> PyResult<models::NativeModel> {
    use pyo3::exceptions::PyValueError;
    let client = openai_client(base_url, model, api_key_env, timeout_s)?;
    let reasoner = ssmg_vlm::VlmReasoner::new(
        client,
        ssmg_vlm::ReasonerConfig {
            batch_size,
            ..ssmg_vlm::ReasonerConfig::default()
        },
    )
    .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(models::NativeModel::new(models::Native::Reasoner(
        Box::new(reasoner),
    )))
}

/// The client of an OpenAI-compatible server, `timeout_s` checked.
fn openai_client(
    base_url: String,
    model: String,
    api_key_env: Option<String>,
    timeout_s: f64,
) -> PyResult<ssmg_vlm::OpenAiClient> {
    use pyo3::exceptions::PyValueError;
    if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s <= 3600.0) {
        return Err(PyValueError::new_err(format!(
            "timeout_s {timeout_s} is not above 0 and at most 3600"
        )));
    }
    ssmg_vlm::OpenAiClient::new(ssmg_vlm::OpenAiConfig {
        base_url,
        model,
        api_key_env,
        timeout: std::time::Duration::from_secs_f64(timeout_s),
        ..ssmg_vlm::OpenAiConfig::default()
    })
    .map_err(|e| PyValueError::new_err(e.to_string()))
}

/// A model server's perception (one image a question), keyframes and box format read.
fn vlm_perception(
    server: (String, String, Option<String>, f64),
    box_format: &str,
    keyframes: (f64, f64, u32),
) -> PyResult<(
    ssmg_vlm::perceive::VlmPerception<ssmg_vlm::OpenAiClient>,
    ssmg_policy::vlm_models::KeyframeConfig,
)> {
    use pyo3::exceptions::PyValueError;
    use ssmg_vlm::perceive::BoxFormat;
    let box_format = match box_format {
        "pixels_xyxy" => BoxFormat::PixelsXyxy,
        "norm1000_xyxy" => BoxFormat::Norm1000Xyxy,
        "norm1000_yxyx" => BoxFormat::Norm1000Yxyx,
        other => {
            return Err(PyValueError::new_err(format!(
                "box_format {other:?} is not pixels_xyxy, norm1000_xyxy or norm1000_yxyx"
            )));
        }
    };
    let (base_url, model, api_key_env, timeout_s) = server;
    let client = openai_client(base_url, model, api_key_env, timeout_s)?;
    let (min_move_m, min_turn_rad, every_n_frames) = keyframes;
    let keyframes = ssmg_policy::vlm_models::KeyframeConfig {
        min_move_m,
        min_turn_rad,
        every_n_frames,
    };
    keyframes
        .validate()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((
        ssmg_vlm::perceive::VlmPerception::new(
            client,
            ssmg_vlm::perceive::PerceptionConfig {
                box_format,
                ..ssmg_vlm::perceive::PerceptionConfig::default()
            },
        ),
        keyframes,
    ))
}

/// An OpenAI-compatible server as the detector, for `ssmg.Navigator(detector=...)`:
/// open-vocabulary boxes on keyframes (after the camera moved `min_move_m` or turned
/// `min_turn_rad`, or every `every_n_frames`), each masked from depth. It looks for the
/// goal's category, `categories`, and those already in memory, set as each goal
/// begins. `box_format`: `pixels_xyxy` (Qwen2.5-VL), `norm1000_xyxy` (Qwen2-VL),
/// `norm1000_yxyx` (Gemini).
#[pyfunction]
#[pyo3(signature = (base_url, model, *, api_key_env=None, timeout_s=60.0,
                    box_format="pixels_xyxy", categories=Vec::new(), min_move_m=0.5,
                    min_turn_rad=0.5, every_n_frames=15))]
#[allow(clippy::too_many_arguments)] // Python keyword arguments, each documented.
fn vlm_detector(
    base_url: String,
    model: String,
    api_key_env: Option<String>,
    timeout_s: f64,
    box_format: &str,
    categories: Vec<String>,
    min_move_m: f64,
    min_turn_rad: f64,
    every_n_frames: u32,
) -> PyResult<models::NativeModel> {
    use pyo3::exceptions::PyValueError;
    if categories.iter().any(|c| c.trim().is_empty()) {
        return Err(PyValueError::new_err("categories has an empty name"));
    }
    let (perception, keyframes) = vlm_perception(
        (base_url, model, api_key_env, timeout_s),
        box_format,
        (min_move_m, min_turn_rad, every_n_frames),
    )?;
    let looked_for = ssmg_policy::vlm_models::Categories::default();
    let detector = ssmg_policy::vlm_models::VlmDetector::new(
        perception,
        keyframes,
        looked_for.clone(),
        ssmg_map::BoxMaskConfig::default(),
    )
    .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let refusals = detector.refusals();
    Ok(models::NativeModel::new(models::Native::LookingDetector(
        Box::new(detector),
        (looked_for, categories, refusals),
    )))
}

/// An OpenAI-compatible server as the value map's scorer, for
/// `ssmg.Navigator(scorer=...)`: how relevant a keyframe is to the goal, 0 to 1, read
/// strictly (other frames take its last answer for the same goal).
#[pyfunction]
#[pyo3(signature = (base_url, model, *, api_key_env=None, timeout_s=60.0, min_move_m=0.5,
                    min_turn_rad=0.5, every_n_frames=15))]
fn vlm_scorer(
    base_url: String,
    model: String,
    api_key_env: Option<String>,
    timeout_s: f64,
    min_move_m: f64,
    min_turn_rad: f64,
    every_n_frames: u32,
) -> PyResult<models::NativeModel> {
    let (perception, keyframes) = vlm_perception(
        (base_url, model, api_key_env, timeout_s),
        "pixels_xyxy",
        (min_move_m, min_turn_rad, every_n_frames),
    )?;
    let scorer = ssmg_policy::vlm_models::VlmScorer::new(perception, keyframes)
        .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    Ok(models::NativeModel::new(models::Native::Scorer(Box::new(
        scorer,
    ))))
}

/// An OpenAI-compatible server as the captioner, for `ssmg.Navigator(captioner=...)`:
/// a sentence for each detected object's crop, on keyframes.
#[pyfunction]
#[pyo3(signature = (base_url, model, *, api_key_env=None, timeout_s=60.0, min_move_m=0.5,
                    min_turn_rad=0.5, every_n_frames=15))]
fn vlm_captioner(
    base_url: String,
    model: String,
    api_key_env: Option<String>,
    timeout_s: f64,
    min_move_m: f64,
    min_turn_rad: f64,
    every_n_frames: u32,
) -> PyResult<models::NativeModel> {
    let (perception, keyframes) = vlm_perception(
        (base_url, model, api_key_env, timeout_s),
        "pixels_xyxy",
        (min_move_m, min_turn_rad, every_n_frames),
    )?;
    let captioner = ssmg_policy::vlm_models::VlmCaptioner::new(perception, keyframes)
        .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    Ok(models::NativeModel::new(models::Native::Captioner(
        Box::new(captioner),
    )))
}

/// The pose of a camera's optical frame (z forward, x right, y down) on a ground robot
/// at `(x_m, y_m)` heading `yaw_rad`, `height_m` up, tilted down by `pitch_rad`: a 4 x 4
/// array, the `world_from_camera` that `Navigator.step` takes.
#[pyfunction]
#[pyo3(signature = (x_m, y_m, yaw_rad, height_m, pitch_rad=0.0))]
fn world_from_camera_on_base(
    py: Python<'_>,
    x_m: f64,
    y_m: f64,
    yaw_rad: f64,
    height_m: f64,
    pitch_rad: f64,
) -> PyResult<Bound<'_, PyAny>> {
    let pose = ssmg_map::world_from_camera_on_base([x_m, y_m], yaw_rad, height_m, pitch_rad);
    convert::pose_array(py, &pose)
}

/// The native module.
#[pymodule]
fn _ssmg(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<navigator::PyNavigator>()?;
    m.add_class::<navigator::PyGoal>()?;
    m.add_class::<navigator::PyCommand>()?;
    m.add_class::<navigator::PyMemory>()?;
    m.add_class::<models::PyObservation>()?;
    m.add_class::<models::NativeModel>()?;
    m.add_class::<tools::PySkeleton>()?;
    m.add_class::<tools::PyNode>()?;
    m.add_class::<tools::PyEdge>()?;
    m.add_class::<tools::PyNodes>()?;
    m.add_class::<tools::PyEdges>()?;
    m.add_class::<tools::PyOccupancyGrid>()?;
    m.add_class::<tools::PyRosMap>()?;
    m.add_function(wrap_pyfunction!(tools::skeleton, m)?)?;
    m.add_function(wrap_pyfunction!(tools::plan, m)?)?;
    m.add_function(wrap_pyfunction!(tools::load_ros_map, m)?)?;
    m.add_function(wrap_pyfunction!(vlm_reasoner, m)?)?;
    m.add_function(wrap_pyfunction!(vlm_detector, m)?)?;
    m.add_function(wrap_pyfunction!(vlm_scorer, m)?)?;
    m.add_function(wrap_pyfunction!(vlm_captioner, m)?)?;
    m.add_function(wrap_pyfunction!(world_from_camera_on_base, m)?)?;

    #[cfg(feature = "sim")]
    add_sim(m)?;
    Ok(())
}

/// `ssmg.sim`, the gridworld.
#[cfg(feature = "sim")]
fn add_sim(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let sim = PyModule::new(m.py(), "sim")?;
    sim.add_class::<sim::PyWorld>()?;
    sim.add_class::<sim::PyCamera>()?;
    sim.add_class::<sim::PyBase>()?;
    sim.add_class::<sim::PyFrame>()?;
    sim.add_class::<sim::PyEpisode>()?;
    sim.add_class::<sim::PyTaskGoal>()?;
    sim.add_function(wrap_pyfunction!(sim::episode_seed, &sim)?)?;
    sim.add_function(wrap_pyfunction!(sim::generate_episodes, &sim)?)?;
    sim.add_function(wrap_pyfunction!(sim::load_episodes, &sim)?)?;
    sim.add_function(wrap_pyfunction!(sim::run_episode, &sim)?)?;
    m.add_submodule(&sim)?;
    Ok(())
}
