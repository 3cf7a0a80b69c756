//! Instance masks: a detection's pixel box and mask, and the erosion that keeps the
//! background's depth at a mask's edge out of the object.

use serde::{Deserialize, Serialize};

use crate::MapError;

/// A pixel rectangle, `min` inclusive and `max` exclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PixelBox {
    /// First column.
    pub u_min: usize,
    /// First row.
    pub v_min: usize,
    /// One past the last column.
    pub u_max: usize,
    /// One past the last row.
    pub v_max: usize,
}

impl PixelBox {
    /// The part of the box on an image of `width` x `height` pixels; `None` when
    /// nothing of it is.
    pub fn cut_to(self, width: usize, height: usize) -> Option<Self> {
        let b = Self {
            u_min: self.u_min.min(width),
            v_min: self.v_min.min(height),
            u_max: self.u_max.min(width),
            v_max: self.v_max.min(height),
        };
        (b.u_min < b.u_max && b.v_min < b.v_max).then_some(b)
    }

    /// The box with left, top, right and bottom edges `edges_px` (pixels, as a
    /// detector gives them) on an image of `width` x `height` pixels: cut to the image,
    /// its edges rounded outwards; `None` when nothing of it is on the image (or the
    /// edges are not finite).
    pub fn from_edges_px(edges_px: [f64; 4], width: usize, height: usize) -> Option<Self> {
        let [l, t, r, b] = edges_px;
        if !edges_px.iter().all(|e| e.is_finite()) {
            return None;
        }
        let (w, h) = (width as f64, height as f64);
        let (l, t) = (l.floor().clamp(0.0, w), t.floor().clamp(0.0, h));
        let (r, b) = (r.ceil().clamp(0.0, w), b.ceil().clamp(0.0, h));
        (l < r && t < b).then_some(Self {
            u_min: l as usize,
            v_min: t as usize,
            u_max: r as usize,
            v_max: b as usize,
        })
    }
}

/// A per-pixel instance mask of one detection, the size of the depth image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InstanceMask {
    width: usize,
    height: usize,
    bits: Vec<bool>,
}

impl InstanceMask {
    /// A mask from row-major bits; the length must be `width * height`.
    pub fn new(width: usize, height: usize, bits: Vec<bool>) -> Result<Self, MapError> {
        if bits.len() != width.saturating_mul(height) {
            return Err(MapError::SizeMismatch {
                what: "instance mask",
                expected: format!("{width} x {height}"),
                got: bits.len().to_string(),
            });
        }
        Ok(Self {
            width,
            height,
            bits,
        })
    }

    /// A mask filling a box (for detectors that give no mask).
    pub fn from_box(width: usize, height: usize, b: PixelBox) -> Self {
        let mut bits = vec![false; width * height];
        for v in b.v_min..b.v_max.min(height) {
            for u in b.u_min..b.u_max.min(width) {
                bits[v * width + u] = true;
            }
        }
        Self {
            width,
            height,
            bits,
        }
    }

    /// Width in pixels.
    pub const fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    pub const fn height(&self) -> usize {
        self.height
    }
    /// Row-major bits.
    pub fn bits(&self) -> &[bool] {
        &self.bits
    }
    /// Number of set pixels.
    pub fn count(&self) -> usize {
        self.bits.iter().filter(|&&b| b).count()
    }
}

/// The bounding window of a mask's set pixels, `None` if there are none.
pub(super) fn mask_window(mask: &InstanceMask) -> Option<PixelBox> {
    let mut b: Option<PixelBox> = None;
    for v in 0..mask.height {
        let row = &mask.bits[v * mask.width..(v + 1) * mask.width];
        // A branch-free fold vectorises; most rows of a mask are empty.
        if !row.iter().fold(false, |a, &b| a | b) {
            continue;
        }
        let (Some(first), Some(last)) = (row.iter().position(|&x| x), row.iter().rposition(|&x| x))
        else {
            continue;
        };
        b = Some(match b {
            None => PixelBox {
                u_min: first,
                v_min: v,
                u_max: last + 1,
                v_max: v + 1,
            },
            Some(p) => PixelBox {
                u_min: p.u_min.min(first),
                v_min: p.v_min,
                u_max: p.u_max.max(last + 1),
                v_max: v + 1,
            },
        });
    }
    b
}

/// Erosion by a (2r+1)^2 square, separably, inside `window` (pixels outside the mask or
/// the image count as background). Returns bits for the window only, row-major.
pub(super) fn erode(mask: &InstanceMask, window: PixelBox, r: usize) -> Vec<bool> {
    let (ww, wh) = (window.u_max - window.u_min, window.v_max - window.v_min);
    let w = mask.width;
    let at = |u: usize, v: usize| mask.bits[v * w + u];
    if r == 0 {
        return (0..ww * wh)
            .map(|i| at(window.u_min + i % ww, window.v_min + i / ww))
            .collect();
    }
    let mut rows = vec![false; ww * wh];
    for y in 0..wh {
        let v = window.v_min + y;
        for x in 0..ww {
            let u = window.u_min + x;
            rows[y * ww + x] = match u.checked_sub(r) {
                Some(a) if u + r < w => mask.bits[v * w + a..=v * w + u + r].iter().all(|&b| b),
                _ => false,
            };
        }
    }
    let mut out = vec![false; ww * wh];
    for y in 0..wh {
        let v = window.v_min + y;
        if v < r || v + r >= mask.height {
            continue;
        }
        for x in 0..ww {
            // Rows outside the window are background in `rows`' terms only if they
            // are outside the mask, which the window bounds guarantee.
            out[y * ww + x] = (v - r..=v + r).all(|vv| {
                vv >= window.v_min && vv < window.v_max && rows[(vv - window.v_min) * ww + x]
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_are_cut_to_the_image_and_edges_rounded_outwards() {
        let b = |u_min, v_min, u_max, v_max| PixelBox {
            u_min,
            v_min,
            u_max,
            v_max,
        };
        assert_eq!(b(5, 5, 700, 20).cut_to(640, 480), Some(b(5, 5, 640, 20)));
        assert_eq!(b(650, 5, 700, 20).cut_to(640, 480), None);
        assert_eq!(b(5, 5, 5, 20).cut_to(640, 480), None);
        assert_eq!(
            PixelBox::from_edges_px([-10.5, 5.2, 30.1, 500.0], 640, 480),
            Some(b(0, 5, 31, 480))
        );
        assert_eq!(
            PixelBox::from_edges_px([700.0, 5.0, 800.0, 10.0], 640, 480),
            None
        );
        assert_eq!(
            PixelBox::from_edges_px([f64::NAN, 5.0, 8.0, 10.0], 640, 480),
            None
        );
    }

    #[test]
    fn erosion_shrinks_a_box_by_r() {
        let mask = InstanceMask::from_box(
            20,
            20,
            PixelBox {
                u_min: 5,
                v_min: 5,
                u_max: 15,
                v_max: 15,
            },
        );
        let w = mask_window(&mask).unwrap();
        let e = erode(&mask, w, 2);
        assert_eq!(e.iter().filter(|&&b| b).count(), 36);
    }
}
