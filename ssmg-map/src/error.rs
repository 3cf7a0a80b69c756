use std::path::PathBuf;

/// Everything that can go wrong in `ssmg-map`.
///
/// Numerical outcomes that are not failures (an empty mask, a detection without valid
/// depth) are reported as status values such as [`crate::FuseOutcome`], not as errors.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    /// A constructor or function argument is outside its valid range.
    #[error("invalid {what}: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        what: &'static str,
        /// Why it was rejected.
        reason: String,
    },
    /// Two inputs that must agree in size do not (depth image against intrinsics, mask
    /// against depth image, data length against width x height).
    #[error("size mismatch for {what}: expected {expected}, got {got}")]
    SizeMismatch {
        /// What was compared.
        what: &'static str,
        /// The size that was required.
        expected: String,
        /// The size that was given.
        got: String,
    },
    /// A pose with NaN or infinite components, or a rotation that is not orthonormal.
    #[error("invalid pose: {0}")]
    InvalidPose(String),
    /// A grid would exceed [`crate::MAX_GRID_CELLS`] cells.
    #[error("grid of {width} x {height} cells exceeds the limit of {limit} cells")]
    GridTooLarge {
        /// Requested width in cells.
        width: usize,
        /// Requested height in cells.
        height: usize,
        /// The limit.
        limit: usize,
    },
    /// A frame taken outside the extent the grid may grow to
    /// ([`crate::OccupancyConfig::max_extent_m`] around where the grid began).
    #[error(
        "a frame at ({x_m:.1}, {y_m:.1}) m lies outside the map's extent of {extent_m} m around ({center_x_m:.1}, {center_y_m:.1}) m"
    )]
    OutsideExtent {
        /// Where the camera was, metres.
        x_m: f64,
        /// Where the camera was, metres.
        y_m: f64,
        /// The grid's centre when it began, metres.
        center_x_m: f64,
        /// The grid's centre when it began, metres.
        center_y_m: f64,
        /// The extent, metres from that centre (half a side).
        extent_m: f64,
    },
    /// Two grids that must share a lattice (same resolution, origins a whole number of
    /// cells apart) do not.
    #[error("grids are not aligned: {0}")]
    MisalignedGrids(String),
    /// A map file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A map file was read but its content is malformed, truncated or unsupported.
    #[error("{}: {problem}", path.display())]
    MapFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// A perception service (detector, scorer, captioner) failed.
    #[error("perception service failed: {0}")]
    Perception(#[source] Box<dyn std::error::Error + Send + Sync>),
}

impl MapError {
    pub(crate) fn invalid(what: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidParameter {
            what,
            reason: reason.into(),
        }
    }

    pub(crate) fn map_file(path: impl Into<PathBuf>, problem: impl Into<String>) -> Self {
        Self::MapFile {
            path: path.into(),
            problem: problem.into(),
        }
    }
}
