//! Library entry points that stand alone: the skeleton graph of a mask, visit orders,
//! an occupancy grid from depth frames, ROS map files.
//!
//! Grid arrays are indexed `[iy, ix]`: row `iy` grows along world +y (up), as the
//! crates store them, so `np.flipud` gives the picture a map file shows. A mask given
//! to [`skeleton`] is taken as it is: its rows are `iy`.

use numpy::{PyArray1, PyArrayMethods};
use std::sync::Arc;

use pyo3::exceptions::{PyIndexError, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::pyclass::PyClass;
use pyo3::pyclass_init::PyClassInitializer;
use pyo3::types::{PyDict, PyList, PySlice};
use ssmg_map::{CellState, Grid, GridSpec, OccupancyConfig, RosMap};
use ssmg_plan::PlanRequest;
use ssmg_skeleton::{NodeKind, SkeletonConfig, SkeletonEdge, SkeletonGraph, Skeletonizer};

use crate::convert;

/// A `(H, W)` array from row-major grid data.
pub(crate) fn grid_array<'py, T: numpy::Element + Copy>(
    py: Python<'py>,
    spec: &GridSpec,
    data: Vec<T>,
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data)
        .reshape([spec.height(), spec.width()])?
        .into_any())
}

/// 0 unknown, 1 free, 2 occupied.
const fn state_code(s: CellState) -> i8 {
    match s {
        CellState::Unknown => 0,
        CellState::Free => 1,
        CellState::Occupied => 2,
    }
}

/// A skeleton node: `id`, `kind` (`endpoint`, `junction`, `cycle`, `isolated`), and the
/// pixel `row`, `col` nearest its centre.
#[pyclass(name = "SkeletonNode", module = "ssmg", frozen, get_all)]
#[derive(Clone, Copy)]
pub struct PyNode {
    id: u32,
    kind: &'static str,
    row: usize,
    col: usize,
}

#[pymethods]
impl PyNode {
    fn __repr__(&self) -> String {
        format!(
            "SkeletonNode(id={}, kind={:?}, row={}, col={})",
            self.id, self.kind, self.row, self.col
        )
    }
}

/// A skeleton edge between nodes `a` and `b`: its `length_m` and its `polyline`, an
/// `(N, 2)` array of `(row, col)` pixel coordinates from `a` to `b` (made on first
/// read: a large map has thousands of edges, most of which a caller never draws).
#[pyclass(name = "SkeletonEdge", module = "ssmg", frozen)]
pub struct PyEdge {
    graph: Arc<SkeletonGraph>,
    index: usize,
}

impl PyEdge {
    fn edge(&self) -> &SkeletonEdge {
        &self.graph.edges()[self.index]
    }
}

#[pymethods]
impl PyEdge {
    /// One end's node id.
    #[getter]
    fn a(&self) -> u32 {
        self.edge().a.0
    }

    /// The other end's node id (equal to `a` for a loop).
    #[getter]
    fn b(&self) -> u32 {
        self.edge().b.0
    }

    /// Length of the polyline, metres.
    #[getter]
    fn length_m(&self) -> f64 {
        self.edge().length_m
    }

    /// The polyline, `(N, 2)` float64 `(row, col)`.
    #[getter]
    fn polyline<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let res = self.graph.spec().resolution_m();
        let pixel = |v: f64| v / res - 0.5;
        let line = &self.edge().polyline_in_world;
        let flat: Vec<f64> = line.iter().flat_map(|p| [pixel(p.y), pixel(p.x)]).collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([line.len(), 2])?
            .into_any())
    }

    fn __repr__(&self) -> String {
        let e = self.edge();
        format!(
            "SkeletonEdge(a={}, b={}, length_m={:.3})",
            e.a.0, e.b.0, e.length_m
        )
    }
}

/// The positions a Python index (negative counts from the end) or slice selects in a
/// sequence of `len` items.
enum Selection {
    One(usize),
    Many(Vec<usize>),
}

impl Selection {
    fn of(key: &Bound<'_, PyAny>, len: usize) -> PyResult<Self> {
        if let Ok(slice) = key.cast::<PySlice>() {
            let ix = slice.indices(isize::try_from(len).unwrap_or(isize::MAX))?;
            // `indices` clamps start and step to the sequence, so every pick is in range.
            let picks = (0..ix.slicelength)
                .map(|k| ix.start + k as isize * ix.step)
                .filter_map(|i| usize::try_from(i).ok())
                .collect();
            return Ok(Self::Many(picks));
        }
        let i: isize = key
            .extract()
            .map_err(|_| PyTypeError::new_err("indices must be integers or slices"))?;
        let k = if i < 0 {
            i.checked_add_unsigned(len)
        } else {
            Some(i)
        };
        k.and_then(|k| usize::try_from(k).ok())
            .filter(|&k| k < len)
            .map(Self::One)
            .ok_or_else(|| PyIndexError::new_err(format!("index {i} out of range for {len} items")))
    }

    /// An item, or a list of items, made by `make`.
    fn items<T>(self, py: Python<'_>, make: impl Fn(usize) -> T) -> PyResult<Py<PyAny>>
    where
        T: Into<PyClassInitializer<T>> + PyClass,
    {
        match self {
            Self::One(k) => Ok(Py::new(py, make(k))?.into_any()),
            Self::Many(ks) => {
                let list = PyList::empty(py);
                for k in ks {
                    list.append(Py::new(py, make(k))?)?;
                }
                Ok(list.into_any().unbind())
            }
        }
    }
}

/// The nodes of a [`PySkeleton`]: a read-only sequence whose items are made when read,
/// so that a skeleton of thousands of nodes costs no Python objects until it is used.
#[pyclass(name = "SkeletonNodes", module = "ssmg", frozen, sequence)]
pub struct PyNodes(Arc<[PyNode]>);

#[pymethods]
impl PyNodes {
    fn __len__(&self) -> usize {
        self.0.len()
    }

    fn __getitem__(&self, py: Python<'_>, key: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        Selection::of(key, self.0.len())?.items(py, |k| self.0[k])
    }

    fn __iter__(&self) -> SkeletonIter {
        SkeletonIter {
            items: Items::Nodes(self.0.clone()),
            next: 0,
        }
    }

    fn __repr__(&self) -> String {
        format!("SkeletonNodes({} nodes)", self.0.len())
    }
}

/// The edges of a [`PySkeleton`], made when read, as [`PyNodes`].
#[pyclass(name = "SkeletonEdges", module = "ssmg", frozen, sequence)]
pub struct PyEdges(Arc<SkeletonGraph>);

#[pymethods]
impl PyEdges {
    fn __len__(&self) -> usize {
        self.0.edges().len()
    }

    fn __getitem__(&self, py: Python<'_>, key: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        Selection::of(key, self.0.edges().len())?.items(py, |index| PyEdge {
            graph: self.0.clone(),
            index,
        })
    }

    fn __iter__(&self) -> SkeletonIter {
        SkeletonIter {
            items: Items::Edges(self.0.clone()),
            next: 0,
        }
    }

    fn __repr__(&self) -> String {
        format!("SkeletonEdges({} edges)", self.0.edges().len())
    }
}

enum Items {
    Nodes(Arc<[PyNode]>),
    Edges(Arc<SkeletonGraph>),
}

/// The iterator of [`PyNodes`] and [`PyEdges`].
#[pyclass(name = "SkeletonIter", module = "ssmg")]
pub struct SkeletonIter {
    items: Items,
    next: usize,
}

#[pymethods]
impl SkeletonIter {
    const fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__(&mut self, py: Python<'_>) -> PyResult<Option<Py<PyAny>>> {
        let k = self.next;
        let item = match &self.items {
            Items::Nodes(rows) => match rows.get(k) {
                Some(n) => Py::new(py, *n)?.into_any(),
                None => return Ok(None),
            },
            Items::Edges(g) if k < g.edges().len() => Py::new(
                py,
                PyEdge {
                    graph: g.clone(),
                    index: k,
                },
            )?
            .into_any(),
            Items::Edges(_) => return Ok(None),
        };
        self.next += 1;
        Ok(Some(item))
    }
}

/// The skeleton graph of a mask: `nodes` and `edges` (read-only sequences), and
/// `mask` (the skeleton pixels, a bool array of the input's shape).
#[pyclass(name = "Skeleton", module = "ssmg", frozen, get_all)]
pub struct PySkeleton {
    nodes: Py<PyNodes>,
    edges: Py<PyEdges>,
    mask: Py<PyAny>,
}

#[pymethods]
impl PySkeleton {
    fn __repr__(&self) -> String {
        format!(
            "Skeleton({} nodes, {} edges)",
            self.nodes.get().0.len(),
            self.edges.get().0.edges().len()
        )
    }
}

const fn kind_name(k: NodeKind) -> &'static str {
    match k {
        NodeKind::Endpoint => "endpoint",
        NodeKind::Junction => "junction",
        NodeKind::Cycle => "cycle",
        NodeKind::Isolated => "isolated",
    }
}

fn skeleton_to_python(py: Python<'_>, g: SkeletonGraph) -> PyResult<PySkeleton> {
    let spec = *g.spec();
    let res = spec.resolution_m();
    let pixel = |v: f64| v / res - 0.5;
    let nodes: Arc<[PyNode]> = g
        .nodes()
        .map(|n| {
            let p = n.position_in_world;
            PyNode {
                id: n.id.0,
                kind: kind_name(n.kind),
                row: pixel(p.y).round().max(0.0) as usize,
                col: pixel(p.x).round().max(0.0) as usize,
            }
        })
        .collect();
    let mask = grid_array(py, &spec, g.skeleton().data().to_vec())?.unbind();
    Ok(PySkeleton {
        nodes: Py::new(py, PyNodes(nodes))?,
        edges: Py::new(py, PyEdges(Arc::new(g)))?,
        mask,
    })
}

/// The skeleton (medial axis) of a free-space mask `(H, W) bool` as a graph; spurs
/// shorter than `min_spur_length_m` are pruned.
#[pyfunction]
#[pyo3(signature = (free, resolution_m=0.05, *, min_spur_length_m=0.5, erode_px=0))]
pub fn skeleton(
    py: Python<'_>,
    free: &Bound<'_, PyAny>,
    resolution_m: f64,
    min_spur_length_m: f64,
    erode_px: usize,
) -> PyResult<PySkeleton> {
    let (bits, (h, w)) = convert::mask(free, "free")?;
    let spec = GridSpec::new(resolution_m, [0.0, 0.0], w, h)
        .map_err(|e| PyValueError::new_err(format!("free: {e}")))?;
    let grid = Grid::from_vec(spec, bits).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let config = SkeletonConfig {
        min_spur_length_m,
        erode_px,
        ..SkeletonConfig::default()
    };
    let mut sk = Skeletonizer::new(config).map_err(|e| PyValueError::new_err(e.to_string()))?;
    py.detach(|| {
        sk.extract(&grid);
    });
    let graph = sk
        .into_graph()
        .ok_or_else(|| PyValueError::new_err("free: no skeleton was built"))?;
    skeleton_to_python(py, graph)
}

fn vector(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Option<Vec<f64>>> {
    obj.filter(|o| !o.is_none())
        .map(|o| convert::floats(o, name, "a list of floats"))
        .transpose()
}

/// The visit order that minimises the expected travel to the target: `dist` the
/// symmetric distances (metres), with one of `prob` (per node) or `belief` with `tau`
/// (a softmax). Returns a dict with `order`, `expected_cost`, `solver`, `status`, and
/// `fallback` when every probability but the start's is 0 (visited as if uniform).
#[pyfunction]
#[pyo3(signature = (dist, *, prob=None, belief=None, tau=None, start=0, solver="auto"))]
pub fn plan<'py>(
    py: Python<'py>,
    dist: &Bound<'py, PyAny>,
    prob: Option<&Bound<'py, PyAny>>,
    belief: Option<&Bound<'py, PyAny>>,
    tau: Option<f64>,
    start: usize,
    solver: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let req = PlanRequest {
        start,
        dist: convert::floats(dist, "dist", "a square matrix of floats")?,
        prob: vector(prob, "prob")?,
        belief: vector(belief, "belief")?,
        tau,
        solver: Some(solver.to_owned()),
    };
    let (problem, solver, uniform) = req
        .problem()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let sol = py
        .detach(|| solver.solve_default(&problem))
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let d = PyDict::new(py);
    d.set_item("order", sol.order)?;
    d.set_item("expected_cost", sol.expected_cost)?;
    d.set_item("solver", solver.name())?;
    d.set_item("status", format!("{:?}", sol.status).to_lowercase())?;
    if uniform {
        d.set_item("fallback", "uniform probabilities")?;
    }
    Ok(d)
}

/// An occupancy grid built from depth frames (log-odds ray casting), for callers who
/// want the map without the navigator.
#[pyclass(name = "OccupancyGrid", module = "ssmg")]
pub struct PyOccupancyGrid {
    grid: ssmg_map::OccupancyGrid,
    hfov_deg: f64,
}

#[pymethods]
impl PyOccupancyGrid {
    /// A grid over `bounds` `(x_min, y_min, x_max, y_max)` metres (default 50 m square
    /// around the origin) with cells of `resolution_m`.
    #[new]
    #[pyo3(signature = (bounds=None, resolution_m=0.05, hfov_deg=79.0))]
    fn new(
        bounds: Option<(f64, f64, f64, f64)>,
        resolution_m: f64,
        hfov_deg: f64,
    ) -> PyResult<Self> {
        if !(resolution_m.is_finite() && (0.01..=1.0).contains(&resolution_m)) {
            return Err(PyValueError::new_err(format!(
                "resolution_m {resolution_m} is not between 0.01 and 1"
            )));
        }
        let extent = OccupancyConfig::default().max_extent_m;
        let spec = crate::navigator::grid_of(bounds, resolution_m, extent)?;
        let grid = ssmg_map::OccupancyGrid::new(spec, OccupancyConfig::default())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self { grid, hfov_deg })
    }

    /// Adds one depth frame: `(H, W)` float32 metres, the camera's 4 x 4 pose, and
    /// `(fx, fy, cx, cy)` (or the field of view given at construction).
    #[pyo3(signature = (depth, world_from_camera, intrinsics=None))]
    fn integrate(
        &mut self,
        py: Python<'_>,
        depth: &Bound<'_, PyAny>,
        world_from_camera: &Bound<'_, PyAny>,
        intrinsics: Option<(f32, f32, f32, f32)>,
    ) -> PyResult<()> {
        let frame = convert::depth_frame(depth, world_from_camera, intrinsics, self.hfov_deg)?;
        let grid = &mut self.grid;
        py.detach(move || grid.integrate(&frame))
            .map(|_| ())
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Cell states `(H, W) int8`: 0 unknown, 1 free, 2 occupied; rows along +y.
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = self.grid.state_grid();
        grid_array(
            py,
            s.spec(),
            s.data().iter().map(|&c| state_code(c)).collect(),
        )
    }

    /// Where the robot may stand, `(H, W) bool`.
    #[getter]
    fn navigable<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m = self.grid.navigable_mask();
        grid_array(py, m.spec(), m.data().to_vec())
    }

    /// World position of the lower-left corner of cell (0, 0), metres.
    #[getter]
    fn origin_xy(&self) -> (f64, f64) {
        let o = self.grid.spec().origin_xy();
        (o[0], o[1])
    }

    /// Cell size, metres.
    #[getter]
    fn resolution_m(&self) -> f64 {
        self.grid.spec().resolution_m()
    }
}

/// A ROS `map_server` map (YAML + PGM/PNG): `states`, `free`, `resolution_m`,
/// `origin_xy`; arrays with rows along +y (the file's last row first).
#[pyclass(name = "RosMap", module = "ssmg", frozen)]
pub struct PyRosMap {
    states: Grid<CellState>,
}

#[pymethods]
impl PyRosMap {
    /// Cell states `(H, W) int8`: 0 unknown, 1 free, 2 occupied.
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = self.states.data().iter().map(|&c| state_code(c)).collect();
        grid_array(py, self.states.spec(), d)
    }

    /// Free cells, `(H, W) bool` (the input `ssmg.skeleton` takes).
    #[getter]
    fn free<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let d = self
            .states
            .data()
            .iter()
            .map(|&c| c == CellState::Free)
            .collect();
        grid_array(py, self.states.spec(), d)
    }

    /// Cell size, metres.
    #[getter]
    fn resolution_m(&self) -> f64 {
        self.states.spec().resolution_m()
    }

    /// World position of the lower-left corner of cell (0, 0), metres.
    #[getter]
    fn origin_xy(&self) -> (f64, f64) {
        let o = self.states.spec().origin_xy();
        (o[0], o[1])
    }
}

/// Loads a ROS map from its YAML file (size-limited reads; a bad file is a
/// `ValueError` naming the fault, a missing one an `OSError`).
#[pyfunction]
pub fn load_ros_map(py: Python<'_>, path: std::path::PathBuf) -> PyResult<PyRosMap> {
    let map = py.detach(|| RosMap::load(&path)).map_err(|e| match e {
        ssmg_map::MapError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    })?;
    Ok(PyRosMap {
        states: map.states(),
    })
}
