//! ROS `map_server` maps: a YAML file of metadata and a PGM image (binary P5 or ASCII
//! P2), read and written with the semantics of ROS 1 `map_server` and ROS 2
//! `nav2_map_server` (thresholds compared strictly; image row 0 is the top, so rows
//! are flipped; `mode` trinary, scale or raw; scale values as nav2 computes them).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::read::{read_at_most, read_capped, read_text_capped};
use crate::{CellState, Grid, GridSpec, MAX_GRID_CELLS, MapError};

/// How pixel values become occupancy values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RosMapMode {
    /// Occupied, free or unknown (the default).
    Trinary,
    /// Occupied, free, or a value 0..100 scaled between the thresholds.
    Scale,
    /// The pixel value is the occupancy value; above 100 is unknown.
    Raw,
}

/// The metadata of a map file.
#[derive(Debug, Clone, PartialEq)]
pub struct RosMapMeta {
    /// The image file, resolved against the YAML's folder.
    pub image: PathBuf,
    /// Metres per pixel.
    pub resolution_m: f64,
    /// Pose of the lower-left pixel: x, y (metres), yaw (radians, must be 0).
    pub origin: [f64; 3],
    /// Whether white means occupied.
    pub negate: bool,
    /// Occupancy probability above which a pixel is occupied.
    pub occupied_thresh: f64,
    /// Occupancy probability below which a pixel is free.
    pub free_thresh: f64,
    /// The pixel interpretation.
    pub mode: RosMapMode,
}

/// A loaded map: ROS occupancy values per cell (-1 unknown, 0 free ... 100 occupied),
/// with row 0 at the bottom (world +y up).
#[derive(Debug, Clone, PartialEq)]
pub struct RosMap {
    /// The file's metadata.
    pub meta: RosMapMeta,
    /// ROS occupancy values.
    pub values: Grid<i8>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Negate {
    Int(i64),
    Bool(bool),
}

#[derive(Deserialize)]
struct RawYaml {
    image: String,
    resolution: f64,
    origin: Vec<f64>,
    negate: Option<Negate>,
    occupied_thresh: f64,
    free_thresh: f64,
    mode: Option<String>,
}

impl RosMap {
    /// Loads a map from its YAML file.
    pub fn load(yaml_path: impl AsRef<Path>) -> Result<Self, MapError> {
        let yaml_path = yaml_path.as_ref();
        let text = read_text_capped(yaml_path, MAX_YAML_BYTES)?;
        let meta = parse_yaml(&text, yaml_path)?;
        // The header says how large the image can be; the read stops there.
        let head = read_at_most(&meta.image, PGM_HEADER_BYTES)?;
        let limit = Pgm::byte_limit(&head).map_err(|p| MapError::map_file(&meta.image, p))?;
        let bytes = read_capped(&meta.image, limit)?;
        let pgm = Pgm::parse(&bytes).map_err(|p| MapError::map_file(&meta.image, p))?;
        Self::from_pgm(meta, &pgm)
    }

    /// A map from its YAML text and its image's bytes, already read (`yaml_path` names
    /// the YAML file in errors and anchors a relative `image:`, which is not opened).
    pub fn from_parts(yaml: &str, yaml_path: &Path, image: &[u8]) -> Result<Self, MapError> {
        let meta = parse_yaml(yaml, yaml_path)?;
        let pgm = Pgm::parse(image).map_err(|p| MapError::map_file(&meta.image, p))?;
        Self::from_pgm(meta, &pgm)
    }

    fn from_pgm(meta: RosMapMeta, pgm: &Pgm) -> Result<Self, MapError> {
        let spec = GridSpec::new(
            meta.resolution_m,
            [meta.origin[0], meta.origin[1]],
            pgm.width,
            pgm.height,
        )
        .map_err(|e| MapError::map_file(&meta.image, e.to_string()))?;
        let maxval = f64::from(pgm.maxval);
        let mut values = vec![-1i8; spec.len()];
        for row in 0..pgm.height {
            let iy = pgm.height - 1 - row;
            for ix in 0..pgm.width {
                let px = pgm.samples[row * pgm.width + ix];
                let shade = f64::from(px) / maxval;
                let occ = if meta.negate { shade } else { 1.0 - shade };
                let v = match meta.mode {
                    RosMapMode::Raw => {
                        let raw = (shade * 255.0).round();
                        if (0.0..=100.0).contains(&raw) {
                            raw as i8
                        } else {
                            -1
                        }
                    }
                    _ if occ > meta.occupied_thresh => 100,
                    _ if occ < meta.free_thresh => 0,
                    RosMapMode::Trinary => -1,
                    RosMapMode::Scale => ((occ - meta.free_thresh)
                        / (meta.occupied_thresh - meta.free_thresh)
                        * 100.0)
                        .round()
                        .clamp(0.0, 100.0) as i8,
                };
                values[iy * pgm.width + ix] = v;
            }
        }
        Ok(Self {
            values: Grid::from_vec(spec, values)?,
            meta,
        })
    }

    /// The grid's geometry.
    pub const fn spec(&self) -> &GridSpec {
        self.values.spec()
    }

    /// Cell states: 0 is free, 100 occupied; unknown and in-between values (scale
    /// mode) are unknown, as a trinary reading would have it.
    pub fn states(&self) -> Grid<CellState> {
        let data = self
            .values
            .data()
            .iter()
            .map(|&v| match v {
                0 => CellState::Free,
                100 => CellState::Occupied,
                _ => CellState::Unknown,
            })
            .collect();
        Grid::from_vec(*self.spec(), data)
            .unwrap_or_else(|_| Grid::new(*self.spec(), CellState::Unknown))
    }

    /// Fractions of free, occupied and unknown cells (per [`Self::states`]).
    pub fn fractions(&self) -> [f64; 3] {
        let mut n = [0usize; 3];
        for s in self.states().data() {
            n[match s {
                CellState::Free => 0,
                CellState::Occupied => 1,
                CellState::Unknown => 2,
            }] += 1;
        }
        let total = self.spec().len() as f64;
        n.map(|c| c as f64 / total)
    }

    /// A map from cell states, for saving (trinary; image name from the YAML's stem).
    pub fn from_states(states: &Grid<CellState>) -> Self {
        let data = states
            .data()
            .iter()
            .map(|s| match s {
                CellState::Free => 0,
                CellState::Occupied => 100,
                CellState::Unknown => -1,
            })
            .collect();
        let spec = *states.spec();
        let o = spec.origin_xy();
        Self {
            meta: RosMapMeta {
                image: PathBuf::from("map.pgm"),
                resolution_m: spec.resolution_m(),
                origin: [o[0], o[1], 0.0],
                negate: false,
                occupied_thresh: 0.65,
                free_thresh: 0.196,
                mode: RosMapMode::Trinary,
            },
            values: Grid::from_vec(spec, data).unwrap_or_else(|_| Grid::new(spec, -1)),
        }
    }

    /// Writes `<yaml_path>` and a PGM beside it with the same stem, each atomically
    /// (temporary file, then rename). Trinary maps are written as `map_saver` writes them
    /// (254 free, 0 occupied, 205 unknown); maps with in-between values are written in
    /// raw mode so no value is lost.
    pub fn save(&self, yaml_path: impl AsRef<Path>) -> Result<(), MapError> {
        let yaml_path = yaml_path.as_ref();
        let stem = yaml_path
            .file_stem()
            .ok_or_else(|| MapError::map_file(yaml_path, "no file name"))?;
        let pgm_name = PathBuf::from(stem).with_extension("pgm");
        let pgm_path = yaml_path.with_file_name(&pgm_name);
        let trinary = self.values.data().iter().all(|v| matches!(v, -1 | 0 | 100));
        let spec = self.spec();
        let (w, h) = (spec.width(), spec.height());
        let mut bytes = format!("P5\n# written by ssmg-map\n{w} {h}\n255\n").into_bytes();
        for row in 0..h {
            let iy = h - 1 - row;
            for &v in &self.values.data()[iy * w..(iy + 1) * w] {
                bytes.push(if trinary {
                    match v {
                        0 => 254,
                        100 => 0,
                        _ => 205,
                    }
                } else if v < 0 {
                    255
                } else {
                    v as u8
                });
            }
        }
        let o = spec.origin_xy();
        let yaml = format!(
            "image: {}\nmode: {}\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
            pgm_name.display(),
            if trinary { "trinary" } else { "raw" },
            spec.resolution_m(),
            o[0],
            o[1]
        );
        write_atomic(&pgm_path, &bytes)?;
        write_atomic(yaml_path, yaml.as_bytes())
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MapError> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let io = |source| MapError::Io {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

fn parse_yaml(text: &str, yaml_path: &Path) -> Result<RosMapMeta, MapError> {
    let bad = |p: String| MapError::map_file(yaml_path, p);
    let raw: RawYaml = serde_saphyr::from_str(text).map_err(|e| bad(format!("bad YAML: {e}")))?;
    let [x, y, yaw] = raw.origin[..] else {
        return Err(bad(format!(
            "origin has {} elements, needs 3",
            raw.origin.len()
        )));
    };
    if !(x.is_finite() && y.is_finite() && yaw.is_finite()) {
        return Err(bad("origin is not finite".into()));
    }
    if yaw.abs() > 1e-9 {
        return Err(bad(format!(
            "origin yaw {yaw} is not supported (grids are axis-aligned)"
        )));
    }
    if !(raw.resolution.is_finite() && raw.resolution > 0.0) {
        return Err(bad(format!(
            "resolution {} is not positive",
            raw.resolution
        )));
    }
    for (name, t) in [
        ("occupied_thresh", raw.occupied_thresh),
        ("free_thresh", raw.free_thresh),
    ] {
        if !(0.0..=1.0).contains(&t) {
            return Err(bad(format!("{name} {t} is not in [0, 1]")));
        }
    }
    if raw.free_thresh > raw.occupied_thresh {
        return Err(bad("free_thresh is above occupied_thresh".into()));
    }
    let negate = match raw.negate {
        None | Some(Negate::Int(0) | Negate::Bool(false)) => false,
        Some(Negate::Int(1) | Negate::Bool(true)) => true,
        Some(Negate::Int(n)) => return Err(bad(format!("negate {n} is not 0 or 1"))),
    };
    let mode = match raw.mode.as_deref().map(str::to_ascii_lowercase).as_deref() {
        None | Some("trinary") => RosMapMode::Trinary,
        Some("scale") => RosMapMode::Scale,
        Some("raw") => RosMapMode::Raw,
        Some(m) => return Err(bad(format!("unknown mode {m:?}"))),
    };
    if raw.image.trim().is_empty() {
        return Err(bad("image is empty".into()));
    }
    let image = Path::new(&raw.image);
    let image = if image.is_absolute() {
        image.to_path_buf()
    } else {
        yaml_path.parent().unwrap_or(Path::new(".")).join(image)
    };
    Ok(RosMapMeta {
        image,
        resolution_m: raw.resolution,
        origin: [x, y, yaw],
        negate,
        occupied_thresh: raw.occupied_thresh,
        free_thresh: raw.free_thresh,
        mode,
    })
}

/// A decoded greyscale Netpbm image (P2 or P5), rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pgm {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Largest sample value (1 to 65535).
    pub maxval: u16,
    /// Samples, row-major, row 0 at the top.
    pub samples: Vec<u16>,
}

/// A map's YAML file is a few lines.
const MAX_YAML_BYTES: u64 = 1 << 20;

/// A PGM header (magic, width, height, maxval, comments) fits in this many bytes.
const PGM_HEADER_BYTES: u64 = 4096;

impl Pgm {
    /// The most bytes a PGM whose file begins with `head` can hold: its header, its
    /// raster (binary: exactly `width x height` samples; plain: up to six characters a
    /// sample), and [`PGM_HEADER_BYTES`] to spare for trailing whitespace and comments.
    pub fn byte_limit(head: &[u8]) -> Result<u64, String> {
        let (binary, width, height, maxval, pos) = Self::header(head)?;
        let n = width * height;
        let per_sample: u64 = match (binary, maxval > 255) {
            (true, false) => 1,
            (true, true) => 2,
            (false, _) => 6,
        };
        Ok(pos as u64 + n * per_sample + PGM_HEADER_BYTES)
    }

    /// The header: whether the raster is binary, the width, the height (their product
    /// within [`MAX_GRID_CELLS`]), the maxval, and where the header's last number ends.
    fn header(bytes: &[u8]) -> Result<(bool, u64, u64, u64, usize), String> {
        let mut pos = 0usize;
        let magic = bytes.get(0..2).ok_or("file too short for a PGM header")?;
        let binary = match magic {
            b"P5" => true,
            b"P2" => false,
            _ => {
                return Err(format!(
                    "not a greyscale PGM (magic {:?})",
                    String::from_utf8_lossy(magic)
                ));
            }
        };
        pos += 2;
        let mut header = [0u64; 3];
        for (slot, name) in header.iter_mut().zip(["width", "height", "maxval"]) {
            *slot = next_number(bytes, &mut pos)
                .ok_or_else(|| format!("truncated or malformed header: no {name}"))?;
        }
        let [width, height, maxval] = header;
        if width == 0 || height == 0 {
            return Err(format!("image is {width} x {height}"));
        }
        if width
            .checked_mul(height)
            .is_none_or(|n| n > MAX_GRID_CELLS as u64)
        {
            return Err(format!(
                "image of {width} x {height} pixels exceeds the limit of {MAX_GRID_CELLS}"
            ));
        }
        if maxval == 0 || maxval > 65535 {
            return Err(format!("maxval {maxval} is not in 1..=65535"));
        }
        Ok((binary, width, height, maxval, pos))
    }

    /// Decodes a PGM; the error says what is wrong.
    pub fn parse(bytes: &[u8]) -> Result<Self, String> {
        let (binary, width, height, maxval, mut pos) = Self::header(bytes)?;
        let n = (width * height) as usize;
        let mut samples = Vec::with_capacity(n);
        if binary {
            // Exactly one whitespace byte separates the header from the raster.
            if !bytes.get(pos).is_some_and(u8::is_ascii_whitespace) {
                return Err("truncated: no pixel data after the header".into());
            }
            pos += 1;
            let bps = if maxval > 255 { 2 } else { 1 };
            let need = n * bps;
            let raster = &bytes[pos.min(bytes.len())..];
            if raster.len() < need {
                return Err(format!(
                    "truncated: {need} bytes of pixel data expected, {} found",
                    raster.len()
                ));
            }
            if bps == 1 {
                samples.extend(raster[..n].iter().map(|&b| u16::from(b)));
            } else {
                samples.extend(
                    raster[..need]
                        .chunks_exact(2)
                        .map(|c| u16::from_be_bytes([c[0], c[1]])),
                );
            }
        } else {
            for i in 0..n {
                let v = next_number(bytes, &mut pos)
                    .ok_or_else(|| format!("truncated: {n} samples expected, {i} found"))?;
                samples.push(v.min(65535) as u16);
            }
        }
        if let Some(v) = samples.iter().find(|&&v| u64::from(v) > maxval) {
            return Err(format!("sample {v} exceeds maxval {maxval}"));
        }
        Ok(Self {
            width: width as usize,
            height: height as usize,
            maxval: maxval as u16,
            samples,
        })
    }
}

/// The next decimal number, skipping whitespace and `#` comments (to end of line).
fn next_number(bytes: &[u8], pos: &mut usize) -> Option<u64> {
    loop {
        match bytes.get(*pos)? {
            b'#' => {
                while *bytes.get(*pos)? != b'\n' {
                    *pos += 1;
                }
            }
            b if b.is_ascii_whitespace() => *pos += 1,
            _ => break,
        }
    }
    let start = *pos;
    while bytes.get(*pos).is_some_and(u8::is_ascii_digit) {
        *pos += 1;
    }
    if *pos == start {
        return None;
    }
    std::str::from_utf8(&bytes[start..*pos]).ok()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(mode: RosMapMode, free: f64) -> RosMapMeta {
        RosMapMeta {
            image: "x.pgm".into(),
            resolution_m: 1.0,
            origin: [0.0, 0.0, 0.0],
            negate: false,
            occupied_thresh: 0.65,
            free_thresh: free,
            mode,
        }
    }

    #[test]
    fn gray_205_is_unknown_at_0196_and_free_at_025() {
        let pgm = Pgm::parse(b"P5\n1 1\n255\n\xcd").unwrap();
        let m = RosMap::from_pgm(meta(RosMapMode::Trinary, 0.196), &pgm).unwrap();
        assert_eq!(m.values.data(), &[-1]);
        let m = RosMap::from_pgm(meta(RosMapMode::Trinary, 0.25), &pgm).unwrap();
        assert_eq!(m.values.data(), &[0]);
    }

    #[test]
    fn rows_are_flipped() {
        // Top row black (occupied), bottom row white (free).
        let pgm = Pgm::parse(b"P2 2 2 255\n0 0\n255 255\n").unwrap();
        let m = RosMap::from_pgm(meta(RosMapMode::Trinary, 0.196), &pgm).unwrap();
        assert_eq!(m.values.data(), &[0, 0, 100, 100]);
    }

    #[test]
    fn scale_and_raw_modes() {
        let pgm = Pgm::parse(b"P2 3 1 255 128 0 255").unwrap();
        let m = RosMap::from_pgm(meta(RosMapMode::Scale, 0.196), &pgm).unwrap();
        // occ = 127/255 = 0.498 -> rint((0.498 - 0.196) / 0.454 * 100) = 67
        assert_eq!(m.values.data(), &[67, 100, 0]);
        let pgm = Pgm::parse(b"P2 3 1 255 50 101 0").unwrap();
        let m = RosMap::from_pgm(meta(RosMapMode::Raw, 0.196), &pgm).unwrap();
        assert_eq!(m.values.data(), &[50, -1, 0]);
    }

    #[test]
    fn header_comments_and_sixteen_bit() {
        let p = Pgm::parse(b"P5 # c\n# more\n2 1 # w h\n65535\n\x00\x01\xff\xff").unwrap();
        assert_eq!(p.samples, vec![1, 65535]);
    }

    #[test]
    fn malformed_headers_are_errors() {
        for bad in [
            &b""[..],
            b"P6\n1 1\n255\n\x00",
            b"P5\n1",
            b"P5\n0 3\n255\n",
            b"P5\n100000 100000\n255\n",
            b"P5\n2 2\n255\n\x00\x00",
            b"P5\n2 2\n0\n\x00\x00\x00\x00",
            b"P2 2 1 10 3",
            b"P2 1 1 10 11",
        ] {
            assert!(
                Pgm::parse(bad).is_err(),
                "{:?}",
                String::from_utf8_lossy(bad)
            );
        }
    }

    #[test]
    fn yaml_errors_name_the_problem() {
        let p = Path::new("m.yaml");
        let e = parse_yaml("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", p).unwrap_err();
        assert!(e.to_string().contains("origin has 2 elements"), "{e}");
        let e = parse_yaml("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", p).unwrap_err();
        assert!(e.to_string().contains("m.yaml"), "{e}");
        assert!(parse_yaml("resolution: [", p).is_err());
        let ok = parse_yaml("image: m.pgm\nresolution: 0.05\norigin: [1, 2, 0]\nnegate: true\noccupied_thresh: 0.65\nfree_thresh: 0.2\nmap_type: occupancy\n", Path::new("/a/b/m.yaml")).unwrap();
        assert!(ok.negate);
        assert_eq!(ok.image, Path::new("/a/b/m.pgm"));
    }
}
