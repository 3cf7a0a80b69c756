//! A camera carried by hand through a world: the six-degree-of-freedom poses of a
//! person walking through its free space at walking pace, looking about, the camera
//! tilted down and rolled a little and bobbing up and down, as handheld RGB-D
//! recordings are (the TUM RGB-D and `ScanNet` sequences).

use nalgebra::{Isometry3, Point2, UnitQuaternion, Vector3};
use ssmg_map::world_from_camera_on_base;

use crate::rng::Rng;
use crate::world::World;

/// How the hand moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandheldMotion {
    /// Walking speed, metres a second.
    pub speed_mps: f64,
    /// Frames a second.
    pub hz: f64,
    /// The camera's height, metres, and how far it bobs up and down.
    pub height_m: f64,
    /// How far it bobs, metres.
    pub bob_m: f64,
    /// How far the camera looks left and right of the way, radians.
    pub look_rad: f64,
    /// Mean downward pitch and its swing, radians.
    pub pitch_rad: f64,
    /// Swing of the pitch, radians.
    pub pitch_swing_rad: f64,
    /// Swing of the roll, radians.
    pub roll_rad: f64,
    /// The walker keeps this far from obstacles, metres.
    pub clearance_m: f64,
}

impl Default for HandheldMotion {
    /// A slow walk at 30 Hz: 1.35 m up bobbing 8 cm, looking 30 degrees about, pitched
    /// 15 degrees down swinging 10, rolled up to 8 degrees, 0.45 m off obstacles.
    fn default() -> Self {
        Self {
            speed_mps: 0.4,
            hz: 30.0,
            height_m: 1.35,
            bob_m: 0.08,
            look_rad: 30f64.to_radians(),
            pitch_rad: 15f64.to_radians(),
            pitch_swing_rad: 10f64.to_radians(),
            roll_rad: 8f64.to_radians(),
            clearance_m: 0.45,
        }
    }
}

/// `frames` poses (`world_from_camera`, the optical frame) of a camera carried through
/// the world's largest free area, from a seed; empty if the world has no place with
/// the clearance.
pub fn handheld_path(
    world: &World,
    motion: &HandheldMotion,
    frames: usize,
    seed: u64,
) -> Vec<Isometry3<f64>> {
    let clearance = ssmg_map::distance_transform_m(&world.obstacles());
    let main = world.main_component();
    let spec = *world.spec();
    let clear_at = |p: Point2<f64>| {
        spec.cell_of(p).is_some_and(|c| {
            main.get(c).copied().unwrap_or(false)
                && clearance
                    .get(c)
                    .is_some_and(|&d| f64::from(d) >= motion.clearance_m)
        })
    };
    let starts: Vec<Point2<f64>> = (0..spec.len())
        .map(|i| spec.cell_center(spec.cell_at(i)))
        .filter(|&p| clear_at(p))
        .collect();
    let mut rng = Rng::stream(seed, "handheld");
    let Some(&start) = starts.get(rng.below(starts.len())) else {
        return Vec::new();
    };
    let pi = std::f64::consts::PI;
    let (mut p, mut heading) = (start, rng.range(-pi, pi));
    let step = motion.speed_mps / motion.hz;
    let mut out = Vec::with_capacity(frames);
    for i in 0..frames {
        let t = i as f64 / motion.hz;
        heading += 0.05 * rng.normal();
        // Walk on; where the way is blocked, turn away until it is not.
        for _ in 0..24 {
            let next = p + Vector3::new(heading.cos(), heading.sin(), 0.0).xy() * step;
            if clear_at(next) {
                p = next;
                break;
            }
            heading += rng.range(1.0, 3.0) * if rng.chance(0.5) { 1.0 } else { -1.0 };
        }
        let yaw = heading + motion.look_rad * (0.7 * t).sin();
        let pitch = motion.pitch_rad + motion.pitch_swing_rad * (0.45 * t + 1.0).sin();
        let roll = motion.roll_rad * (0.9 * t + 2.0).sin() + 0.005 * rng.normal();
        let height = motion.height_m + motion.bob_m * (2.0 * t).sin();
        let upright = world_from_camera_on_base([p.x, p.y], yaw, height, pitch);
        out.push(upright * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_handheld_path_stays_in_free_space_and_moves_in_six_degrees() {
        let world = crate::world::generate(crate::world::BuildingKind::House, 4).unwrap();
        let motion = HandheldMotion::default();
        let path = handheld_path(&world, &motion, 300, 9);
        assert_eq!(path.len(), 300);
        let obstacles = world.obstacles();
        let (mut rolls, mut heights) = (Vec::new(), Vec::new());
        for w in path.windows(2) {
            let (a, b) = (w[0].translation.vector, w[1].translation.vector);
            assert!((b - a).xy().norm() <= motion.speed_mps / motion.hz + 1e-9);
            let c = world.spec().cell_of(Point2::new(b.x, b.y)).unwrap();
            assert!(!obstacles.get(c).copied().unwrap_or(true));
            heights.push(b.z);
            // The camera's x axis leaves the horizontal when it rolls.
            rolls.push((w[1].rotation * Vector3::x()).z.abs());
        }
        let span = |v: &[f64]| {
            v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
        };
        assert!(span(&heights) > 0.1, "{}", span(&heights));
        assert!(rolls.iter().copied().fold(0.0, f64::max) > 0.1);
        let moved = (path[299].translation.vector - path[0].translation.vector)
            .xy()
            .norm();
        assert!(moved > 0.5, "{moved}");
        assert_eq!(handheld_path(&world, &motion, 10, 9), path[..10].to_vec());
    }
}
