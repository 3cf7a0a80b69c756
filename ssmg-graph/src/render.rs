//! Bird's-eye pictures: a crop around one node for a vision-language model, and the
//! whole map for people.

use image::{ImageFormat, Rgb, RgbImage};
use nalgebra::Point2;
use ssmg_map::{CellState, ObjectMap, OccupancyGrid};
use ssmg_skeleton::{NodeId, SkeletonGraph};

use crate::font;
use crate::ssmg::{NodeRole, Ssmg};
use crate::{GraphError, digest};

const UNKNOWN: Rgb<u8> = Rgb([96, 96, 96]);
const FREE: Rgb<u8> = Rgb([236, 236, 236]);
const OCCUPIED: Rgb<u8> = Rgb([24, 24, 24]);
const SKELETON: Rgb<u8> = Rgb([70, 130, 230]);
const JUNCTION: Rgb<u8> = Rgb([235, 140, 20]);
const ENDPOINT: Rgb<u8> = Rgb([30, 160, 60]);
const OBJECT: Rgb<u8> = Rgb([220, 30, 30]);
const OTHER_OBJECT: Rgb<u8> = Rgb([150, 120, 170]);
const INK: Rgb<u8> = Rgb([0, 0, 0]);
const PAPER: Rgb<u8> = Rgb([255, 255, 255]);

/// Size and extent of a node picture.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PictureConfig {
    /// Side of the square picture in pixels (64 to 4096).
    pub size_px: u32,
    /// Half the side of the cropped square, in metres.
    pub crop_radius_m: f64,
}

impl Default for PictureConfig {
    fn default() -> Self {
        Self {
            size_px: 512,
            crop_radius_m: 4.0,
        }
    }
}

impl PictureConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), GraphError> {
        let rules = [
            ("size_px", (64..=4096).contains(&self.size_px), "64 to 4096"),
            (
                "crop_radius_m",
                self.crop_radius_m.is_finite() && self.crop_radius_m > 0.0,
                "finite and above 0",
            ),
        ];
        match rules.into_iter().find(|r| !r.1) {
            Some((field, _, rule)) => Err(GraphError::InvalidConfig(format!(
                "PictureConfig::{field} must be {rule}"
            ))),
            None => Ok(()),
        }
    }
}

/// The layers a picture is drawn from. [`crate::Memory::scene`] gives one for a
/// memory; build one by hand to draw maps kept elsewhere.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    /// The occupancy grid (background).
    pub occupancy: &'a OccupancyGrid,
    /// The skeleton, when there is one.
    pub skeleton: Option<&'a SkeletonGraph>,
    /// The memory graph.
    pub graph: &'a Ssmg,
    /// The objects the graph refers to.
    pub objects: &'a ObjectMap,
}

/// A world-to-pixel mapping: pixel (0, 0) is the top-left corner.
#[derive(Debug, Clone, Copy)]
struct View {
    min: Point2<f64>,
    max_y: f64,
    m_per_px: f64,
}

impl View {
    fn to_px(self, p: Point2<f64>) -> (f64, f64) {
        (
            (p.x - self.min.x) / self.m_per_px,
            (self.max_y - p.y) / self.m_per_px,
        )
    }
    fn to_world(self, px: u32, py: u32) -> Point2<f64> {
        Point2::new(
            self.min.x + (f64::from(px) + 0.5) * self.m_per_px,
            self.max_y - (f64::from(py) + 0.5) * self.m_per_px,
        )
    }
}

struct Canvas {
    img: RgbImage,
}

impl Canvas {
    fn put(&mut self, x: i64, y: i64, c: Rgb<u8>) {
        if x >= 0 && y >= 0 && x < i64::from(self.img.width()) && y < i64::from(self.img.height()) {
            self.img.put_pixel(x as u32, y as u32, c);
        }
    }

    fn disc(&mut self, (cx, cy): (f64, f64), r: f64, c: Rgb<u8>) {
        let ri = r.ceil() as i64;
        let (x0, y0) = (cx.floor() as i64, cy.floor() as i64);
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (x, y) = (x0 + dx, y0 + dy);
                let (fx, fy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                if fx * fx + fy * fy <= r * r {
                    self.put(x, y, c);
                }
            }
        }
    }

    fn square(&mut self, (cx, cy): (f64, f64), half: f64, c: Rgb<u8>) {
        let h = half.round() as i64;
        let (x0, y0) = (cx.floor() as i64, cy.floor() as i64);
        for dy in -h..=h {
            for dx in -h..=h {
                self.put(x0 + dx, y0 + dy, c);
            }
        }
    }

    /// A square (or a disc) in `c` with a pixel of ink around it.
    fn outlined(&mut self, at: (f64, f64), r: f64, c: Rgb<u8>, square: bool) {
        if square {
            self.square(at, r + 1.0, INK);
            self.square(at, r, c);
        } else {
            self.disc(at, r + 1.0, INK);
            self.disc(at, r, c);
        }
    }

    fn ring(&mut self, (cx, cy): (f64, f64), r: f64, width: f64, c: Rgb<u8>) {
        let ri = (r + width).ceil() as i64;
        let (x0, y0) = (cx.floor() as i64, cy.floor() as i64);
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (x, y) = (x0 + dx, y0 + dy);
                let d = ((x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2)).sqrt();
                if (d - r).abs() <= width / 2.0 {
                    self.put(x, y, c);
                }
            }
        }
    }

    fn line(&mut self, a: (f64, f64), b: (f64, f64), width: f64, c: Rgb<u8>) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            self.disc(
                (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t),
                width / 2.0,
                c,
            );
        }
    }

    /// Where [`Self::label`] puts a label's paper: `(left, top, right, bottom)` pixels.
    fn label_rect(&self, (x, y): (f64, f64), text: &str, scale: u32) -> (i64, i64, i64, i64) {
        let (w, h) = (font::text_width(text) * scale, font::GLYPH_H * scale);
        let pad = scale as i64;
        let (iw, ih) = (i64::from(self.img.width()), i64::from(self.img.height()));
        let left = (x.round() as i64).clamp(pad, (iw - i64::from(w) - pad).max(pad));
        let top = (y.round() as i64 - i64::from(h)).clamp(pad, (ih - i64::from(h) - pad).max(pad));
        (
            left - pad,
            top - pad,
            left + i64::from(w) + pad,
            top + i64::from(h) + pad,
        )
    }

    /// A label on white paper with its lower-left corner near `(x, y)`, kept inside the
    /// picture.
    fn label(&mut self, at: (f64, f64), text: &str, scale: u32, fg: Rgb<u8>) {
        // The paper's rectangle is the text's grown by the pad.
        let (left, top, _, _) = self.label_rect(at, text, scale);
        let pad = i64::from(scale);
        self.text((left + pad, top + pad), text, scale, fg);
    }

    /// `text` on white paper, its top-left corner at `(left, top)`; what falls outside
    /// the picture is cut.
    fn text(&mut self, (left, top): (i64, i64), text: &str, scale: u32, fg: Rgb<u8>) {
        let (w, h) = (font::text_width(text) * scale, font::GLYPH_H * scale);
        let pad = scale as i64;
        for py in top - pad..top + i64::from(h) + pad {
            for px in left - pad..left + i64::from(w) + pad {
                self.put(px, py, PAPER);
            }
        }
        for (k, ch) in text.chars().enumerate() {
            let gx = left + (k as u32 * font::ADVANCE * scale) as i64;
            for fy in 0..font::GLYPH_H {
                for fx in 0..font::GLYPH_W {
                    if font::ink(ch, fx, fy) {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.put(
                                    gx + i64::from(fx * scale + sx),
                                    top + i64::from(fy * scale + sy),
                                    fg,
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    fn png(&self) -> Result<Vec<u8>, GraphError> {
        let mut out = std::io::Cursor::new(Vec::new());
        self.img
            .write_to(&mut out, ImageFormat::Png)
            .map_err(|e| GraphError::Picture(e.to_string()))?;
        Ok(out.into_inner())
    }
}

/// How a [`LegendEntry`] is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum LegendSymbol {
    /// A square (a node, a map layer's swatch).
    Square,
    /// A disc (an endpoint, an object).
    Disc,
    /// A short thick line (a trajectory).
    Line,
}

/// One entry of a [`Legend`]: a symbol in a colour, and its name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LegendEntry {
    /// The name written beside the symbol (the picture font's characters: ASCII
    /// letters, digits and a little punctuation).
    pub name: String,
    /// The symbol's colour, RGB.
    pub colour: [u8; 3],
    /// The symbol's shape.
    pub symbol: LegendSymbol,
}

impl LegendEntry {
    /// An entry named `name`.
    pub fn new(name: impl Into<String>, colour: [u8; 3], symbol: LegendSymbol) -> Self {
        Self {
            name: name.into(),
            colour,
            symbol,
        }
    }
}

/// A legend for a map picture: each entry's symbol and name on a line, then a scale
/// bar of a round length. The map pictures of this crate draw one beside the map; use
/// it for pictures drawn elsewhere (the simulator's episode pictures do) so that every
/// picture reads the same way.
///
/// ```
/// use ssmg_graph::{Legend, LegendEntry, LegendSymbol};
/// let legend = Legend::new(vec![LegendEntry::new("wall", [20, 20, 20], LegendSymbol::Square)], 1, 4.0);
/// let (w, h) = legend.size_px();
/// let mut img = image::RgbImage::new(w, h);
/// legend.draw(&mut img, (0, 0), 0.05);
/// assert!(img.pixels().any(|p| p.0 == [20, 20, 20]));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Legend {
    entries: Vec<LegendEntry>,
    scale: u32,
    mark: f64,
}

impl Legend {
    /// A legend of `entries`, text `scale` times the font's 7-pixel glyphs (1 to 4),
    /// symbols `mark_px` across half their width (1 to 16), both clamped to those ranges.
    pub fn new(entries: Vec<LegendEntry>, scale: u32, mark_px: f64) -> Self {
        let mark = if mark_px.is_finite() {
            mark_px.clamp(1.0, 16.0)
        } else {
            4.0
        };
        Self {
            entries,
            scale: scale.clamp(1, 4),
            mark,
        }
    }

    /// Width and height of the legend, pixels.
    pub fn size_px(&self) -> (u32, u32) {
        let scale = self.scale;
        let line = (font::GLYPH_H + 4) * scale;
        let longest = self
            .entries
            .iter()
            .map(|e| font::text_width(&e.name))
            .chain([font::text_width("occupied")])
            .max()
            .unwrap_or(0);
        let w = longest * scale + (3.0 * self.mark) as u32 + 14 * scale;
        (w, line * (self.entries.len() as u32 + 3))
    }

    /// Draws the legend on `img` with its top-left corner at `top_left`, its scale bar
    /// for a picture of `m_per_px` metres a pixel. What falls outside `img` is cut.
    pub fn draw(&self, img: &mut RgbImage, top_left: (u32, u32), m_per_px: f64) {
        let mut c = Canvas {
            img: std::mem::take(img),
        };
        self.draw_on(
            &mut c,
            (i64::from(top_left.0), i64::from(top_left.1)),
            m_per_px,
        );
        *img = c.img;
    }

    fn draw_on(&self, c: &mut Canvas, (x0, y0): (i64, i64), m_per_px: f64) {
        let (scale, mark) = (self.scale, self.mark);
        let line = f64::from((font::GLYPH_H + 4) * scale);
        let (w, _) = self.size_px();
        let (x0, y0) = (
            x0 as f64 + f64::from(2 * scale),
            y0 as f64 + f64::from(2 * scale),
        );
        for (k, e) in self.entries.iter().enumerate() {
            let cy = y0 + line * (k as f64 + 0.5);
            let at = (x0 + mark + f64::from(2 * scale), cy);
            let colour = Rgb(e.colour);
            match e.symbol {
                LegendSymbol::Disc => c.outlined(at, mark, colour, false),
                LegendSymbol::Square => c.outlined(at, mark, colour, true),
                LegendSymbol::Line => {
                    c.line(
                        (at.0 - mark, cy),
                        (at.0 + mark, cy),
                        (mark / 2.0).max(2.0),
                        colour,
                    );
                }
            }
            let tx = at.0 + mark + f64::from(4 * scale);
            let top =
                cy + f64::from(font::GLYPH_H * scale) / 2.0 - f64::from(font::GLYPH_H * scale);
            c.text((tx.round() as i64, top.round() as i64), &e.name, scale, INK);
        }
        if !(m_per_px.is_finite() && m_per_px > 0.0) {
            return;
        }
        // The longest round length that fits the legend's width.
        let room = f64::from(w) - f64::from(6 * scale);
        let bar_m = [0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0]
            .into_iter()
            .rev()
            .find(|m| m / m_per_px <= room)
            .unwrap_or(0.1);
        let by = y0 + line * (self.entries.len() as f64 + 0.5);
        c.line(
            (x0, by),
            (x0 + bar_m / m_per_px, by),
            f64::from(2 * scale),
            INK,
        );
        let text = if bar_m < 1.0 {
            format!("{} cm", (bar_m * 100.0).round())
        } else {
            format!("{bar_m} m")
        };
        let top = by + line - f64::from(font::GLYPH_H * scale);
        c.text((x0.round() as i64, top.round() as i64), &text, scale, INK);
    }
}

/// The entries of this crate's map pictures.
fn map_legend() -> Vec<LegendEntry> {
    use LegendSymbol::{Disc, Square};
    [
        ("junction", JUNCTION, Square),
        ("endpoint", ENDPOINT, Disc),
        ("object", OBJECT, Disc),
        ("skeleton", SKELETON, Square),
        ("free", FREE, Square),
        ("occupied", OCCUPIED, Square),
        ("unknown", UNKNOWN, Square),
    ]
    .into_iter()
    .map(|(name, colour, symbol)| LegendEntry::new(name, colour.0, symbol))
    .collect()
}

/// A node's label on pictures: `J` or `E` and its id.
pub fn node_label(role: NodeRole, id: NodeId) -> String {
    match role {
        NodeRole::Junction => format!("J{}", id.0),
        NodeRole::Endpoint => format!("E{}", id.0),
    }
}

impl Scene<'_> {
    fn background(&self, view: View, w: u32, h: u32) -> Canvas {
        let spec = *self.occupancy.spec();
        let o = spec.origin_xy();
        // The view is axis-aligned: a pixel's column fixes its cell column and its row
        // the cell row, so the world-to-cell conversion runs per column and per row,
        // not per pixel (this picture is drawn for every node the reasoner is asked
        // about). Each axis is `GridSpec::cell_of`'s own arithmetic.
        let cols: Vec<Option<i64>> = (0..w)
            .map(|px| {
                let x = view.to_world(px, 0).x;
                spec.signed_cell_of(Point2::new(x, o[1])).map(|(ix, _)| ix)
            })
            .collect();
        let rows: Vec<Option<i64>> = (0..h)
            .map(|py| {
                let y = view.to_world(0, py).y;
                spec.signed_cell_of(Point2::new(o[0], y)).map(|(_, iy)| iy)
            })
            .collect();
        let skeleton = self
            .skeleton
            .filter(|s| s.spec() == &spec)
            .map(SkeletonGraph::skeleton);
        let colour_of = |cell: ssmg_map::Cell| {
            if skeleton.and_then(|s| s.get(cell)) == Some(&true) {
                return SKELETON;
            }
            match self.occupancy.state(cell) {
                Some(CellState::Free) => FREE,
                Some(CellState::Occupied) => OCCUPIED,
                _ => UNKNOWN,
            }
        };
        let inside = |v: &[Option<i64>], n: usize| -> Vec<Option<usize>> {
            v.iter()
                .map(|i| i.and_then(|i| usize::try_from(i).ok()).filter(|&i| i < n))
                .collect()
        };
        let (cols, rows) = (inside(&cols, spec.width()), inside(&rows, spec.height()));
        let span = |v: &[Option<usize>]| {
            let mut it = v.iter().flatten();
            let first = it.next().copied()?;
            Some(it.fold((first, first), |(lo, hi), &i| (lo.min(i), hi.max(i))))
        };
        // A node crop covers fewer cells than pixels: each cell's colour once, then a
        // lookup per pixel. (A whole large map scaled down is the other way round.)
        let table = span(&cols)
            .zip(span(&rows))
            .and_then(|((x0, x1), (y0, y1))| {
                let (nx, ny) = (x1 - x0 + 1, y1 - y0 + 1);
                (nx * ny <= (w as usize) * (h as usize)).then(|| {
                    let colours: Vec<Rgb<u8>> = (y0..=y1)
                        .flat_map(|iy| (x0..=x1).map(move |ix| ssmg_map::Cell::new(ix, iy)))
                        .map(colour_of)
                        .collect();
                    (x0, y0, nx, colours)
                })
            });
        let img = RgbImage::from_fn(w, h, |px, py| {
            let (Some(ix), Some(iy)) = (cols[px as usize], rows[py as usize]) else {
                return UNKNOWN;
            };
            match &table {
                Some((x0, y0, nx, colours)) => colours[(iy - y0) * nx + (ix - x0)],
                None => colour_of(ssmg_map::Cell::new(ix, iy)),
            }
        });
        Canvas { img }
    }

    fn draw_node_marker(&self, c: &mut Canvas, view: View, id: NodeId, r_px: f64) {
        let Some(n) = self.graph.node(id) else { return };
        let at = view.to_px(n.position_in_world);
        match n.role() {
            NodeRole::Junction => c.outlined(at, r_px, JUNCTION, true),
            NodeRole::Endpoint => c.outlined(at, r_px, ENDPOINT, false),
        }
    }

    /// A square picture centred on a node: map, skeleton, the node (large, with its
    /// radius as a ring and its links), other nodes (small), the node's objects as red
    /// dots labelled with their ids, other objects in view as small unlabelled dots.
    /// Junctions are orange squares, endpoints green discs.
    pub fn node_png(&self, id: NodeId, config: &PictureConfig) -> Result<Vec<u8>, GraphError> {
        config.validate()?;
        let node = self.graph.node(id).ok_or(GraphError::UnknownNode(id))?;
        let size = config.size_px;
        let r = config.crop_radius_m;
        let centre = node.position_in_world;
        let view = View {
            min: Point2::new(centre.x - r, centre.y - r),
            max_y: centre.y + r,
            m_per_px: 2.0 * r / f64::from(size),
        };
        let scale = (size / 256).max(1);
        let mark = f64::from(3 * scale);
        let mut c = self.background(view, size, size);
        let at = view.to_px(centre);
        let links: Vec<NodeId> = match node.role() {
            NodeRole::Endpoint => self.graph.linked_junctions(id).to_vec(),
            NodeRole::Junction => self.graph.linked_endpoints(id),
        };
        for l in links {
            if let Some(n) = self.graph.node(l) {
                c.line(
                    at,
                    view.to_px(n.position_in_world),
                    f64::from(scale),
                    JUNCTION,
                );
            }
        }
        if node.radius_m > 0.0 {
            c.ring(
                at,
                node.radius_m / view.m_per_px,
                f64::from(scale),
                JUNCTION,
            );
        }
        let in_view = |p: Point2<f64>| (p - centre).abs().max() <= r;
        for n in self
            .graph
            .nodes()
            .filter(|n| n.id != id && in_view(n.position_in_world))
        {
            self.draw_node_marker(&mut c, view, n.id, mark);
        }
        self.draw_node_marker(&mut c, view, id, 2.0 * mark);
        let own = &node.objects;
        for o in self.objects.iter() {
            let p = o.centroid_xy();
            if in_view(p) && !own.contains(&o.id()) {
                c.disc(view.to_px(p), mark * 0.7, OTHER_OBJECT);
            }
        }
        for &oid in own {
            let Some(o) = self.objects.get(oid) else {
                continue;
            };
            let p = view.to_px(o.centroid_xy());
            c.disc(p, mark + 1.0, INK);
            c.disc(p, mark, OBJECT);
            c.label(
                (p.0 + mark + 2.0, p.1 - mark),
                &oid.0.to_string(),
                scale * 2,
                INK,
            );
        }
        c.label(
            (
                at.0 + 2.0 * mark + 2.0,
                at.1 + 2.0 * mark + f64::from(14 * scale),
            ),
            &node_label(node.role(), id),
            scale * 2,
            INK,
        );
        c.png()
    }

    /// The map for people: what was seen (the observed cells, nodes and objects, with
    /// a 1 m margin), at most `max_side_px` pixels on its longer side and at most
    /// [`MAP_PX_PER_M`] pixels a metre (a small map is not blown up), every node marked
    /// (`J3`, `E5`) and every object's id at its centroid, symbols and labels sized to
    /// the map, a label left out where it would cover another, a legend and a scale
    /// bar in a corner.
    pub fn map_png(&self, max_side_px: u32) -> Result<Vec<u8>, GraphError> {
        if !(64..=8192).contains(&max_side_px) {
            return Err(GraphError::InvalidConfig(format!(
                "map picture side {max_side_px} px outside 64..=8192"
            )));
        }
        let (lo, hi) = self.seen_bounds();
        let (wm, hm) = (hi.x - lo.x, hi.y - lo.y);
        let m_per_px = (wm.max(hm) / f64::from(max_side_px)).max(1.0 / MAP_PX_PER_M);
        let (w, h) = (
            ((wm / m_per_px).round() as u32).clamp(1, max_side_px),
            ((hm / m_per_px).round() as u32).clamp(1, max_side_px),
        );
        let view = View {
            min: lo,
            max_y: hi.y,
            m_per_px,
        };
        // Symbols a tenth of a metre across and labels a quarter of a metre tall, as
        // far as pixels allow.
        let px_per_m = 1.0 / m_per_px;
        let mark = (0.12 * px_per_m).clamp(2.0, 10.0);
        let scale = ((0.25 * px_per_m) / f64::from(font::GLYPH_H))
            .round()
            .clamp(1.0, 4.0) as u32;
        // The legend in a strip to the right of the map, so that it covers none of it.
        let legend = Legend::new(map_legend(), scale, mark);
        let (lw, lh) = legend.size_px();
        let map = self.background(view, w, h);
        let mut c = Canvas {
            img: RgbImage::from_pixel(w + lw, h.max(lh), PAPER),
        };
        image::imageops::replace(&mut c.img, &map.img, 0, 0);
        legend.draw_on(&mut c, (i64::from(w), 0), m_per_px);
        for n in self.graph.nodes() {
            self.draw_node_marker(&mut c, view, n.id, mark);
        }
        for ob in self.objects.iter() {
            c.disc(view.to_px(ob.centroid_xy()), mark, OBJECT);
        }
        let mut placed = Labels::default();
        placed
            .taken
            .push((i64::from(w), 0, i64::from(w + lw), i64::from(lh)));
        for ob in self.objects.iter() {
            let p = view.to_px(ob.centroid_xy());
            placed.try_label(
                &mut c,
                (p.0 + mark + 1.0, p.1 - mark),
                &ob.id().0.to_string(),
                scale,
            );
        }
        for n in self.graph.nodes() {
            let p = view.to_px(n.position_in_world);
            placed.try_label(
                &mut c,
                (p.0 + mark + 1.0, p.1 + mark + f64::from(8 * scale)),
                &node_label(n.role(), n.id),
                scale,
            );
        }
        c.png()
    }

    /// The world box of what was seen: the observed cells, the nodes and the objects,
    /// with a 1 m margin, inside the grid (the whole grid when nothing was seen).
    fn seen_bounds(&self) -> (Point2<f64>, Point2<f64>) {
        let spec = *self.occupancy.spec();
        let o = spec.origin_xy();
        let (gx0, gy0) = (o[0], o[1]);
        let (gx1, gy1) = (
            gx0 + spec.width() as f64 * spec.resolution_m(),
            gy0 + spec.height() as f64 * spec.resolution_m(),
        );
        let mut points: Vec<Point2<f64>> = Vec::new();
        if let Some(r) = self.occupancy.observed_rect() {
            let res = spec.resolution_m();
            points.push(Point2::new(
                gx0 + r.min_ix as f64 * res,
                gy0 + r.min_iy as f64 * res,
            ));
            points.push(Point2::new(
                gx0 + (r.max_ix + 1) as f64 * res,
                gy0 + (r.max_iy + 1) as f64 * res,
            ));
        }
        points.extend(self.graph.nodes().map(|n| n.position_in_world));
        points.extend(
            self.objects
                .iter()
                .map(ssmg_map::ObjectInstance::centroid_xy),
        );
        if points.is_empty() {
            return (Point2::new(gx0, gy0), Point2::new(gx1, gy1));
        }
        let margin = 1.0;
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in &points {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        (
            Point2::new((lo.x - margin).max(gx0), (lo.y - margin).max(gy0)),
            Point2::new((hi.x + margin).min(gx1), (hi.y + margin).min(gy1)),
        )
    }
}

/// Most pixels a metre a map picture is drawn at (two a 5 cm cell).
pub const MAP_PX_PER_M: f64 = 40.0;

/// Rectangles already written on a picture: a label that would overlap one is left out.
#[derive(Debug, Default)]
struct Labels {
    taken: Vec<(i64, i64, i64, i64)>,
    /// Labels left out.
    skipped: usize,
}

impl Labels {
    fn try_label(&mut self, c: &mut Canvas, at: (f64, f64), text: &str, scale: u32) {
        let rect = c.label_rect(at, text, scale);
        let overlaps =
            |r: &(i64, i64, i64, i64)| rect.0 < r.2 && r.0 < rect.2 && rect.1 < r.3 && r.1 < rect.3;
        if self.taken.iter().any(overlaps) {
            self.skipped += 1;
            return;
        }
        c.label(at, text, scale, INK);
        self.taken.push(rect);
    }
}

/// A colour image as PNG (an image goal's picture, a saved view).
pub fn rgb_png(image: &ssmg_map::RgbImage) -> Result<Vec<u8>, GraphError> {
    use image::ImageEncoder;
    let mut png = Vec::new();
    let (w, h) = (
        u32::try_from(image.width()).map_err(|e| GraphError::Picture(e.to_string()))?,
        u32::try_from(image.height()).map_err(|e| GraphError::Picture(e.to_string()))?,
    );
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(image.data(), w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| GraphError::Picture(e.to_string()))?;
    Ok(png)
}

/// A digest of a PNG's decoded pixels and size (not of its bytes, so that another
/// encoder version gives the same digest for the same picture). For golden tests.
pub fn png_pixel_digest(png: &[u8]) -> Result<u64, GraphError> {
    let img = image::load_from_memory_with_format(png, ImageFormat::Png)
        .map_err(|e| GraphError::Picture(e.to_string()))?
        .to_rgb8();
    let mut bytes = Vec::with_capacity(img.as_raw().len() + 8);
    bytes.extend_from_slice(&img.width().to_le_bytes());
    bytes.extend_from_slice(&img.height().to_le_bytes());
    bytes.extend_from_slice(img.as_raw());
    Ok(digest::fnv1a64(&bytes))
}
