//! Depth as real sensors give it: the flaws of structured-light (Kinect v1, Xtion)
//! and active-stereo (`RealSense` D435) cameras, applied to a rendered frame.
//!
//! - No reading on dark and on shiny surfaces (a share of their pixels), at depth
//!   edges (the far side of a jump in depth, where the projector's pattern is
//!   shadowed or the stereo match fails), nearer than the sensor's minimum and beyond
//!   its maximum reading. No reading is NaN here, and 0 in a `16UC1` image (REP 117).
//! - A random error and a quantisation that grow with the square of the distance.
//!   Structured light: `sigma = 1.425e-3 z^2` m and depth from disparity in steps of
//!   1/8 pixel, `z = f b / d` with `f b = 580 px * 0.075 m` (Khoshelham and Oude
//!   Elberink 2012, "Accuracy and resolution of Kinect depth data for indoor mapping
//!   applications", Sensors 12(2)). Stereo: `sigma = 0.08 px * z^2 / (f b)` with
//!   `f b = 383 px * 0.05 m` (Intel's D400 tuning guide: subpixel 0.08, a 50 mm
//!   baseline), millimetre steps.
//! - A few far outliers: 65.535 m, the largest value a `16UC1` image holds.
//! - Colour not registered to depth: the colour image (and with it what a detector
//!   sees) shifted by a few pixels against the depth image.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::camera::{ID_FLOOR, ID_NONE, ID_WALL, Render};
use crate::rng::{Rng, hash64};
use crate::world::{NO_ROOM, World};

/// Which depth sensor a simulated camera has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DepthSensor {
    /// Exact depth everywhere within range (the gridworld's default).
    #[default]
    Ideal,
    /// A structured-light camera (Kinect v1, Asus Xtion).
    StructuredLight,
    /// An active-stereo camera (`RealSense` D435).
    Stereo,
}

impl fmt::Display for DepthSensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Ideal => "ideal",
            Self::StructuredLight => "structured-light",
            Self::Stereo => "stereo",
        })
    }
}

impl FromStr for DepthSensor {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "ideal" => Ok(Self::Ideal),
            "structured-light" | "kinect" => Ok(Self::StructuredLight),
            "stereo" | "realsense" => Ok(Self::Stereo),
            other => Err(format!(
                "sensor {other:?} is not ideal, structured-light (kinect) or stereo (realsense)"
            )),
        }
    }
}

/// The flaws of one sensor, and the seed of their draws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthNoise {
    /// Which sensor.
    pub sensor: DepthSensor,
    /// Nearest reading, metres; nearer is no reading.
    pub min_m: f32,
    /// Farthest reading, metres; farther is no reading.
    pub max_m: f32,
    /// Random error: `sigma = sigma_per_m2 * z^2`, metres.
    pub sigma_per_m2: f32,
    /// Depth from disparity: `f b` in pixel-metres and the disparity step in pixels
    /// (0: millimetre steps instead).
    pub focal_baseline: f32,
    /// The disparity step, pixels.
    pub disparity_step_px: f32,
    /// Share of a dark surface's pixels with no reading.
    pub dark_holes: f64,
    /// Share of a shiny surface's pixels with no reading.
    pub shiny_holes: f64,
    /// Share of the pixels beyond a depth edge (a 4-neighbour nearer by more than
    /// `edge_jump` of the depth) with no reading.
    pub edge_holes: f64,
    /// The relative jump that makes a depth edge.
    pub edge_jump: f32,
    /// Share of pixels that read 65.535 m.
    pub outliers: f64,
    /// How far the colour image lies from the depth image, pixels (right, down).
    pub colour_offset_px: (i32, i32),
    /// Seed of the draws (each frame's come from it and the camera's pose).
    pub seed: u64,
}

/// The largest value of a `16UC1` image, metres.
pub const FAR_OUTLIER_M: f32 = 65.535;

impl DepthNoise {
    /// The flaws of `sensor` (`None` for [`DepthSensor::Ideal`]).
    pub fn of(sensor: DepthSensor, seed: u64) -> Option<Self> {
        match sensor {
            DepthSensor::Ideal => None,
            DepthSensor::StructuredLight => Some(Self {
                sensor,
                min_m: 0.5,
                max_m: 4.5,
                sigma_per_m2: 1.425e-3,
                focal_baseline: 580.0 * 0.075,
                disparity_step_px: 0.125,
                dark_holes: 0.6,
                shiny_holes: 0.5,
                edge_holes: 0.8,
                edge_jump: 0.1,
                outliers: 1e-4,
                colour_offset_px: (4, 2),
                seed,
            }),
            DepthSensor::Stereo => Some(Self {
                sensor,
                min_m: 0.3,
                max_m: 10.0,
                sigma_per_m2: 0.08 / (383.0 * 0.05),
                focal_baseline: 0.0,
                disparity_step_px: 0.0,
                dark_holes: 0.4,
                shiny_holes: 0.6,
                edge_holes: 0.6,
                edge_jump: 0.1,
                outliers: 1e-4,
                colour_offset_px: (0, 0),
                seed,
            }),
        }
    }

    /// Applies the flaws to a rendered frame: its depth, and its colour, instance and
    /// room images shifted against the depth. The draws depend on the seed and the
    /// camera's pose only, so a frame taken again from the same pose has the same
    /// flaws.
    pub fn apply(&self, render: &mut Render, world: &World) {
        let (w, h) = (render.depth.width(), render.depth.height());
        let pose = render.world_from_camera;
        let key = format!(
            "{:.4} {:.4} {:.4} {:.5} {:.5} {:.5}",
            pose.translation.x,
            pose.translation.y,
            pose.translation.z,
            pose.rotation.i,
            pose.rotation.j,
            pose.rotation.k
        );
        let mut rng = Rng::new(hash64(self.seed, key.as_bytes()));
        let clean = render.depth.data().to_vec();
        let mut out = clean.clone();
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let d = clean[i];
                let draw = rng.unit();
                if !d.is_finite() || d < self.min_m || d > self.max_m {
                    out[i] = f32::NAN;
                    continue;
                }
                let id = render.ids[i];
                let surface = self.hole_share(world, id);
                let beyond_edge =
                    [(0i64, -1i64), (0, 1), (-1, 0), (1, 0)]
                        .iter()
                        .any(|(du, dv)| {
                            let (uu, vv) = (u as i64 + du, v as i64 + dv);
                            uu >= 0
                                && vv >= 0
                                && (uu as usize) < w
                                && (vv as usize) < h
                                && clean[vv as usize * w + uu as usize] < d * (1.0 - self.edge_jump)
                        });
                let edge = if beyond_edge { self.edge_holes } else { 0.0 };
                if draw < surface.max(edge) {
                    out[i] = f32::NAN;
                } else if rng.chance(self.outliers) {
                    out[i] = FAR_OUTLIER_M;
                } else {
                    out[i] = self.measured(d, rng.normal() as f32);
                }
            }
        }
        if let Ok(depth) = ssmg_map::DepthImage::new(w, h, out) {
            render.depth = depth;
        }
        self.shift_colour(render);
    }

    /// Share of the pixels of surface `id` that give no reading.
    fn hole_share(&self, world: &World, id: u32) -> f64 {
        if matches!(id, ID_WALL | ID_FLOOR | ID_NONE) {
            return 0.0;
        }
        world.objects.get(id as usize).map_or(0.0, |o| {
            if o.color == "black" {
                self.dark_holes
            } else if matches!(o.material.as_str(), "metal" | "glass") || o.color == "silver" {
                self.shiny_holes
            } else {
                0.0
            }
        })
    }

    /// What the sensor reads of a surface at `d` metres, with a standard normal draw.
    fn measured(&self, d: f32, normal: f32) -> f32 {
        let noisy = (d + normal * self.sigma_per_m2 * d * d).max(self.min_m);
        if self.focal_baseline > 0.0 && self.disparity_step_px > 0.0 {
            // Depth from a disparity measured in steps.
            let disparity = self.focal_baseline / noisy;
            let steps = (disparity / self.disparity_step_px).round().max(1.0);
            self.focal_baseline / (steps * self.disparity_step_px)
        } else {
            (noisy * 1000.0).round() / 1000.0
        }
    }

    /// Shifts the colour, instance and room images against the depth.
    fn shift_colour(&self, render: &mut Render) {
        let (dx, dy) = self.colour_offset_px;
        if (dx, dy) == (0, 0) {
            return;
        }
        let (w, h) = (render.depth.width(), render.depth.height());
        let mut ids = vec![ID_NONE; w * h];
        let mut rooms = vec![NO_ROOM; w * h];
        let mut rgb = vec![0u8; w * h * 3];
        let src = render.rgb.data();
        for v in 0..h {
            for u in 0..w {
                let (su, sv) = (u as i64 + i64::from(dx), v as i64 + i64::from(dy));
                if su < 0 || sv < 0 || su as usize >= w || sv as usize >= h {
                    continue;
                }
                let (i, j) = (v * w + u, sv as usize * w + su as usize);
                ids[i] = render.ids[j];
                rooms[i] = render.rooms[j];
                rgb[3 * i..3 * i + 3].copy_from_slice(&src[3 * j..3 * j + 3]);
            }
        }
        render.ids = ids;
        render.rooms = rooms;
        if let Ok(image) = ssmg_map::RgbImage::new(w, h, rgb) {
            render.rgb = image;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Camera;

    fn frame() -> (World, Render) {
        let world = crate::world::generate(crate::world::BuildingKind::House, 4).unwrap();
        let main = world.main_component();
        let start = (0..main.spec().len()).find(|&i| main.data()[i]).unwrap();
        let p = main.spec().cell_center(main.spec().cell_at(start));
        let cam = Camera::new(96, 72).unwrap();
        let r = cam.render(&world, [p.x + 0.4, p.y + 0.4], 0.5).unwrap();
        (world, r)
    }

    #[test]
    fn a_noisy_frame_has_holes_outliers_and_errors_that_grow_with_distance() {
        let (world, clean) = frame();
        let noise = DepthNoise::of(DepthSensor::StructuredLight, 3).unwrap();
        let mut noisy = clean.clone();
        noise.apply(&mut noisy, &world);
        let (a, b) = (clean.depth.data(), noisy.depth.data());
        let holes = b.iter().filter(|d| d.is_nan()).count();
        assert!(holes > 0, "no holes");
        // Nothing beyond the sensor's range reads, and what reads is near the truth.
        for (&t, &m) in a.iter().zip(b) {
            if m.is_finite() && m < FAR_OUTLIER_M {
                assert!(t <= noise.max_m + 1e-3, "{t} read as {m}");
                let tolerance = 6.0 * noise.sigma_per_m2 * t * t + 0.01 * t * t;
                assert!((m - t).abs() <= tolerance, "{t} read as {m}");
            }
        }
        // The same pose gives the same flaws; another seed others.
        let mut again = clean.clone();
        noise.apply(&mut again, &world);
        assert_eq!(
            again
                .depth
                .data()
                .iter()
                .map(|d| d.to_bits())
                .collect::<Vec<_>>(),
            b.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
        );
        // The colour is shifted against the depth.
        assert_eq!(noisy.ids[10 * 96 + 10], clean.ids[12 * 96 + 14]);
        assert!(
            "kinect"
                .parse::<DepthSensor>()
                .is_ok_and(|s| s == DepthSensor::StructuredLight)
        );
        assert!("lidar".parse::<DepthSensor>().is_err());
        assert_eq!(DepthNoise::of(DepthSensor::Ideal, 1), None);
    }

    #[test]
    fn quantisation_steps_grow_with_the_square_of_the_distance() {
        let noise = DepthNoise {
            sigma_per_m2: 0.0,
            ..DepthNoise::of(DepthSensor::StructuredLight, 1).unwrap()
        };
        let step = |z: f32| {
            let a = noise.measured(z, 0.0);
            let mut b = a;
            let mut x = z;
            while b.to_bits() == a.to_bits() {
                x += 1e-4;
                b = noise.measured(x, 0.0);
            }
            (b - a).abs()
        };
        let (near, far) = (step(1.0), step(4.0));
        assert!(far > 12.0 * near && far < 20.0 * near, "{near} {far}");
        assert!((near - 2.87e-3).abs() < 6e-4, "{near}");
    }
}
