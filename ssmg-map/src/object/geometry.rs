//! Box geometry of objects: axis-aligned boxes and their overlap, and oriented boxes.

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// An axis-aligned box in the world frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb3 {
    /// Lowest corner.
    pub min: Vec3,
    /// Highest corner.
    pub max: Vec3,
}

impl Aabb3 {
    /// Volume in cubic metres.
    pub fn volume(&self) -> f32 {
        let e = (self.max - self.min).max(Vec3::ZERO);
        e.x * e.y * e.z
    }

    /// Intersection volume over the smaller box's volume, in [0, 1].
    pub fn overlap(&self, other: &Self) -> f32 {
        let e = (self.max.min(other.max) - self.min.max(other.min)).max(Vec3::ZERO);
        let vi = e.x * e.y * e.z;
        let smaller = self.volume().min(other.volume());
        if smaller <= 0.0 {
            0.0
        } else {
            (vi / smaller).min(1.0)
        }
    }

    /// The box of a set of voxels (keys in units of `voxel_m`), from the lowest
    /// voxel's corner to the far corner of the highest.
    pub(super) fn of_voxels<'a>(
        voxels: impl IntoIterator<Item = &'a [i32; 3]>,
        voxel_m: f32,
    ) -> Self {
        let mut lo = [i32::MAX; 3];
        let mut hi = [i32::MIN; 3];
        for k in voxels {
            for a in 0..3 {
                lo[a] = lo[a].min(k[a]);
                hi[a] = hi[a].max(k[a]);
            }
        }
        let corner = |k: [i32; 3]| Vec3::new(k[0] as f32, k[1] as f32, k[2] as f32) * voxel_m;
        Self {
            min: corner(lo),
            max: corner(hi) + voxel_m,
        }
    }
}

/// An oriented box from principal component analysis of an object's points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    /// Centre of the box.
    pub center: Vec3,
    /// Unit axes, largest spread first.
    pub axes: [Vec3; 3],
    /// Half extent along each axis.
    pub half_extents: Vec3,
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        #[test]
        fn box_overlap_is_the_shared_extent_over_the_smaller_volume(
            a in proptest::array::uniform6(-3.0f32..3.0),
            b in proptest::array::uniform6(-3.0f32..3.0),
        ) {
            let boxed = |v: [f32; 6]| Aabb3 {
                min: Vec3::new(v[0].min(v[1]), v[2].min(v[3]), v[4].min(v[5])),
                max: Vec3::new(v[0].max(v[1]), v[2].max(v[3]), v[4].max(v[5])),
            };
            let (p, q) = (boxed(a), boxed(b));
            // Axis by axis, the overlap of two intervals.
            let shared: f32 = (0..3)
                .map(|k| (p.max[k].min(q.max[k]) - p.min[k].max(q.min[k])).max(0.0))
                .product();
            let smaller = p.volume().min(q.volume());
            let expected = if smaller > 0.0 { (shared / smaller).min(1.0) } else { 0.0 };
            let got = p.overlap(&q);
            proptest::prop_assert!((got - expected).abs() < 1e-5, "{} {}", got, expected);
            proptest::prop_assert!((got - q.overlap(&p)).abs() < 1e-6);
            proptest::prop_assert!((0.0..=1.0).contains(&got));
            if p.volume() > 1e-6 {
                proptest::prop_assert!((p.overlap(&p) - 1.0).abs() < 1e-5);
            }
        }

    }
}
