//! Test helpers (feature `testing`): an analytic renderer of scenes made of boxes on a
//! floor, giving exact depth and instance-id images for any camera pose.

use glam::Vec3;
use nalgebra::Isometry3;

use crate::{DepthImage, PinholeIntrinsics};

/// An axis-aligned box with an instance id (0 is reserved for the floor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneBox {
    /// Lowest corner, metres.
    pub min: Vec3,
    /// Highest corner, metres.
    pub max: Vec3,
    /// Instance id.
    pub id: u32,
}

/// Boxes standing on the floor plane z = 0.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BoxScene {
    /// The boxes.
    pub boxes: Vec<SceneBox>,
}

impl BoxScene {
    /// A closed rectangular room `[0, size_x] x [0, size_y]` (inner faces), walls of
    /// `thickness_m` and `height_m`, ids 1 to 4.
    pub fn room(size_x: f32, size_y: f32, height_m: f32, thickness_m: f32) -> Self {
        let t = thickness_m;
        let b = |min: [f32; 3], max: [f32; 3], id| SceneBox {
            min: Vec3::from(min),
            max: Vec3::from(max),
            id,
        };
        Self {
            boxes: vec![
                b([-t, -t, 0.0], [size_x + t, 0.0, height_m], 1),
                b([-t, size_y, 0.0], [size_x + t, size_y + t, height_m], 2),
                b([-t, 0.0, 0.0], [0.0, size_y, height_m], 3),
                b([size_x, 0.0, 0.0], [size_x + t, size_y, height_m], 4),
            ],
        }
    }

    /// Adds a box.
    #[must_use]
    pub fn with_box(mut self, min: Vec3, max: Vec3, id: u32) -> Self {
        self.boxes.push(SceneBox { min, max, id });
        self
    }

    /// The nearest hit of a ray `origin + s * dir` (s > 0): the ray parameter and the
    /// id. The floor z = 0 is id 0.
    pub fn cast(&self, origin: Vec3, dir: Vec3) -> Option<(f32, u32)> {
        let mut best: Option<(f32, u32)> = None;
        if dir.z < 0.0 && origin.z > 0.0 {
            best = Some((-origin.z / dir.z, 0));
        }
        for b in &self.boxes {
            let inv = dir.recip();
            let t0 = (b.min - origin) * inv;
            let t1 = (b.max - origin) * inv;
            let near = t0.min(t1).max_element();
            let far = t0.max(t1).min_element();
            if near <= far && far > 0.0 {
                let s = if near > 0.0 { near } else { far };
                if best.is_none_or(|(bs, _)| s < bs) {
                    best = Some((s, b.id));
                }
            }
        }
        best
    }

    /// Renders a depth image (z distance; infinity where nothing is hit) and an
    /// instance-id image (`u32::MAX` where nothing is hit).
    pub fn render(
        &self,
        intrinsics: &PinholeIntrinsics,
        world_from_camera: &Isometry3<f64>,
    ) -> (DepthImage, Vec<u32>) {
        let (w, h) = (intrinsics.width(), intrinsics.height());
        let [c0, c1, c2, origin] = crate::camera::pose_columns_f32(world_from_camera);
        let mut depth = vec![f32::INFINITY; w * h];
        let mut ids = vec![u32::MAX; w * h];
        for v in 0..h {
            for u in 0..w {
                // With the ray direction R * (xn, yn, 1), the ray parameter is the depth.
                let dir = c0 * intrinsics.normalized_x(u) + c1 * intrinsics.normalized_y(v) + c2;
                if let Some((s, id)) = self.cast(origin, dir) {
                    depth[v * w + u] = s;
                    ids[v * w + u] = id;
                }
            }
        }
        let image = DepthImage::new(w, h, depth).unwrap_or_else(|_| unreachable_image());
        (image, ids)
    }
}

#[cold]
fn unreachable_image() -> DepthImage {
    // `render` always builds width x height values; this only satisfies the types.
    DepthImage::new(1, 1, vec![f32::INFINITY]).unwrap_or_else(|_| unreachable_image())
}

/// The folder of real floorplans: `$SSMG_FLOORPLANS` if set (a relative value is taken
/// from the workspace root), else `../shared/floorplans` beside the workspace. `None`,
/// after one line on stderr, when the folder is absent (a fresh clone without the data).
///
/// # Panics
///
/// When the folder is absent and `CI` is set: there a test that needs the data and
/// does not find it has not run, and must not pass as if it had.
pub fn floorplans_dir() -> Option<std::path::PathBuf> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = match std::env::var_os("SSMG_FLOORPLANS") {
        Some(v) => root.join(v),
        None => root.join("../shared/floorplans"),
    };
    if dir.is_dir() {
        Some(dir)
    } else if std::env::var_os("CI").is_some() {
        panic!(
            "floorplans not found at {} and CI is set: this test needs them (set SSMG_FLOORPLANS)",
            dir.display()
        );
    } else {
        eprintln!(
            "floorplans not found at {}: skipping the tests on real maps (set SSMG_FLOORPLANS)",
            dir.display()
        );
        None
    }
}
