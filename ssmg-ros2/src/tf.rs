//! A transform buffer: static transforms (`/tf_static`) and timed ones (`/tf`), looked
//! up through the tree as chains of parent-from-child transforms.
//!
//! A timed link between two transforms that bracket the stamp asked for, each within
//! a tolerance of it, is interpolated (position linearly, rotation by slerp, as tf2
//! does); otherwise the transform nearest the stamp is taken, within the tolerance. A
//! frame with no parent, a chain that loops, or a link with no transform near the
//! stamp is an error naming the frame. [`TfBuffer::settled`] says whether a later
//! transform could still change a lookup, for a caller that can wait for it.

use std::collections::{BTreeMap, HashMap};

use nalgebra::Isometry3;

use crate::Ros2Error;
use crate::convert::isometry_of;
use crate::msg::TransformStamped;

/// Longest chain followed: deeper trees are loops or mistakes.
const MAX_DEPTH: usize = 64;
/// Timed transforms kept per child frame (the oldest are dropped).
const HISTORY: usize = 2048;
/// Most frames the buffer knows: a robot has tens to hundreds.
pub const MAX_FRAMES: usize = 10_000;

#[derive(Debug, Clone)]
struct Link {
    parent: String,
    // Stamp in nanoseconds -> parent from child. A static link has one entry at 0.
    at: BTreeMap<i64, Isometry3<f64>>,
    is_static: bool,
}

/// Transforms by child frame.
#[derive(Debug, Clone, Default)]
pub struct TfBuffer {
    links: HashMap<String, Link>,
}

fn nanos(t: &crate::msg::Time) -> i64 {
    i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)
}

impl TfBuffer {
    /// An empty buffer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a transform; a static one holds at every stamp. A transform that is not
    /// rigid (NaN, a zero quaternion) or names no frames is refused.
    pub fn insert(&mut self, t: &TransformStamped, is_static: bool) -> Result<(), Ros2Error> {
        let (parent, child) = (
            t.header.frame_id.trim_start_matches('/'),
            t.child_frame_id.trim_start_matches('/'),
        );
        let bad = |why: String| Ros2Error::Transform {
            target: parent.to_owned(),
            source_frame: child.to_owned(),
            why,
        };
        if parent.is_empty() || child.is_empty() || parent == child {
            return Err(bad("a transform needs two different frame names".into()));
        }
        let iso = isometry_of(&t.transform).map_err(bad)?;
        if !self.links.contains_key(child) && self.links.len() >= MAX_FRAMES {
            return Err(bad(format!("more than {MAX_FRAMES} frames")));
        }
        let link = self.links.entry(child.to_owned()).or_insert_with(|| Link {
            parent: parent.to_owned(),
            at: BTreeMap::new(),
            is_static,
        });
        // A frame re-parented (or switching between static and timed) starts afresh.
        if link.parent != parent || link.is_static != is_static {
            *link = Link {
                parent: parent.to_owned(),
                at: BTreeMap::new(),
                is_static,
            };
        }
        let key = if is_static { 0 } else { nanos(&t.header.stamp) };
        link.at.insert(key, iso);
        while link.at.len() > HISTORY {
            link.at.pop_first();
        }
        Ok(())
    }

    /// The transform of one link at a stamp, within `tolerance_ns`.
    fn link_at(
        &self,
        child: &str,
        stamp_ns: i64,
        tolerance_ns: i64,
    ) -> Result<(&str, Isometry3<f64>), String> {
        let link = self
            .links
            .get(child)
            .ok_or_else(|| format!("frame {child:?} has no parent"))?;
        if link.is_static {
            let iso = link
                .at
                .values()
                .next()
                .copied()
                .ok_or("an empty static link")?;
            return Ok((&link.parent, iso));
        }
        let after = link.at.range(stamp_ns..).next();
        let before = link.at.range(..stamp_ns).next_back();
        let near = |s: i64| (s - stamp_ns).abs() <= tolerance_ns;
        if let (Some((&ta, a)), Some((&tb, b))) = (after, before)
            && ta != stamp_ns
            && near(ta)
            && near(tb)
        {
            // Bracketed: interpolate between the two.
            let w = (stamp_ns - tb) as f64 / (ta - tb) as f64;
            let t = b.translation.vector.lerp(&a.translation.vector, w);
            let r = b
                .rotation
                .try_slerp(&a.rotation, w, 1e-9)
                .unwrap_or(if w < 0.5 { b.rotation } else { a.rotation });
            return Ok((&link.parent, Isometry3::from_parts(t.into(), r)));
        }
        let best = [after, before]
            .into_iter()
            .flatten()
            .min_by_key(|(s, _)| (**s - stamp_ns).abs())
            .ok_or_else(|| format!("no transform for {child:?}"))?;
        let gap = (*best.0 - stamp_ns).abs();
        if gap > tolerance_ns {
            return Err(format!(
                "{child:?} -> {:?}: the nearest transform is {:.3} s away",
                link.parent,
                gap as f64 * 1e-9
            ));
        }
        Ok((&link.parent, *best.1))
    }

    /// Whether a lookup between the two frames at `stamp` is settled: the chains of
    /// both reach a root, and every timed link on them has a transform at or after the
    /// stamp, so that transforms still to come (in stamp order) cannot change it.
    pub fn settled(&self, target: &str, source: &str, stamp: &crate::msg::Time) -> bool {
        let s = nanos(stamp);
        let up = |frame: &str| {
            let mut here = frame.trim_start_matches('/');
            for _ in 0..=MAX_DEPTH {
                let Some(link) = self.links.get(here) else {
                    return Some(here.to_owned());
                };
                if !link.is_static && link.at.range(s..).next().is_none() {
                    return None;
                }
                here = &link.parent;
            }
            None
        };
        matches!((up(source), up(target)), (Some(a), Some(b)) if a == b)
    }

    /// The chain from `frame` to its root: `(ancestor, ancestor_from_frame)` pairs.
    fn to_root(
        &self,
        frame: &str,
        stamp_ns: i64,
        tol: i64,
    ) -> Result<Vec<(String, Isometry3<f64>)>, String> {
        let mut out = vec![(frame.to_owned(), Isometry3::identity())];
        let mut here = frame.to_owned();
        let mut acc = Isometry3::identity();
        while self.links.contains_key(&here) {
            if out.len() > MAX_DEPTH {
                return Err(format!("the chain from {frame:?} loops"));
            }
            let (parent, parent_from_here) = self.link_at(&here, stamp_ns, tol)?;
            if out.iter().any(|(f, _)| f == parent) {
                return Err(format!("the chain from {frame:?} loops at {parent:?}"));
            }
            acc = parent_from_here * acc;
            here = parent.to_owned();
            out.push((here.clone(), acc));
        }
        // `acc` maps frame into each ancestor; store ancestor -> ancestor_from_frame.
        Ok(out)
    }

    /// `target_from_source` at a stamp: the pose of `source` in `target`.
    pub fn lookup(
        &self,
        target: &str,
        source: &str,
        stamp: &crate::msg::Time,
        tolerance_s: f64,
    ) -> Result<Isometry3<f64>, Ros2Error> {
        let (target, source) = (
            target.trim_start_matches('/'),
            source.trim_start_matches('/'),
        );
        let err = |why: String| Ros2Error::Transform {
            target: target.to_owned(),
            source_frame: source.to_owned(),
            why,
        };
        let tol = (tolerance_s.max(0.0) * 1e9) as i64;
        let s = nanos(stamp);
        let up_source = self.to_root(source, s, tol).map_err(err)?;
        let up_target = self.to_root(target, s, tol).map_err(err)?;
        // The first ancestor of source that is also an ancestor of target.
        for (frame, anc_from_source) in &up_source {
            if let Some((_, anc_from_target)) = up_target.iter().find(|(f, _)| f == frame) {
                return Ok(anc_from_target.inverse() * anc_from_source);
            }
        }
        Err(err(format!(
            "{source:?} and {target:?} are not connected (roots {:?} and {:?})",
            up_source.last().map(|p| &p.0),
            up_target.last().map(|p| &p.0)
        )))
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::convert::transform_of;
    use crate::msg::{Header, Time};

    fn ts(parent: &str, child: &str, sec: i32, iso: Isometry3<f64>) -> TransformStamped {
        TransformStamped {
            header: Header {
                stamp: Time { sec, nanosec: 0 },
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: transform_of(&iso),
        }
    }

    fn at(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::new(
            nalgebra::Vector3::new(x, y, 0.0),
            nalgebra::Vector3::new(0.0, 0.0, yaw),
        )
    }

    #[test]
    fn a_chain_composes_and_the_nearest_stamp_is_taken() {
        let mut tf = TfBuffer::new();
        tf.insert(&ts("odom", "base_link", 10, at(1.0, 0.0, 0.0)), false)
            .unwrap();
        tf.insert(&ts("odom", "base_link", 11, at(2.0, 0.0, 0.0)), false)
            .unwrap();
        tf.insert(&ts("base_link", "camera", 0, at(0.5, 0.0, 0.0)), true)
            .unwrap();
        let t = Time {
            sec: 11,
            nanosec: 0,
        };
        let p = tf.lookup("odom", "camera", &t, 0.1).unwrap();
        assert!((p.translation.vector.x - 2.5).abs() < 1e-12);
        // The inverse direction.
        let q = tf.lookup("camera", "odom", &t, 0.1).unwrap();
        assert!((q.translation.vector.x + 2.5).abs() < 1e-12);
        // Too far from any stamp.
        let e = tf
            .lookup(
                "odom",
                "camera",
                &Time {
                    sec: 20,
                    nanosec: 0,
                },
                0.1,
            )
            .unwrap_err();
        assert!(e.to_string().contains("s away"), "{e}");
    }

    #[test]
    fn a_stamp_between_two_transforms_is_interpolated_and_settled_once_one_follows_it() {
        let mut tf = TfBuffer::new();
        tf.insert(&ts("base_link", "camera", 0, at(0.5, 0.0, 0.0)), true)
            .unwrap();
        tf.insert(&ts("odom", "base_link", 10, at(1.0, 0.0, 0.0)), false)
            .unwrap();
        let mid = Time {
            sec: 10,
            nanosec: 250_000_000,
        };
        assert!(!tf.settled("odom", "camera", &mid));
        tf.insert(&ts("odom", "base_link", 11, at(3.0, 0.0, 1.0)), false)
            .unwrap();
        assert!(tf.settled("odom", "camera", &mid));
        assert!(!tf.settled("map", "camera", &mid));
        let p = tf.lookup("odom", "base_link", &mid, 1.0).unwrap();
        assert!((p.translation.vector.x - 1.5).abs() < 1e-12);
        assert!((p.rotation.angle() - 0.25).abs() < 1e-9);
        // Only one side within the tolerance: the nearest is taken.
        let p = tf.lookup("odom", "base_link", &mid, 0.3).unwrap();
        assert!((p.translation.vector.x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn regression_a_flood_of_frame_names_is_bounded() {
        let mut tf = TfBuffer::new();
        for i in 0..MAX_FRAMES {
            tf.insert(&ts("odom", &format!("f{i}"), 1, at(0.0, 0.0, 0.0)), false)
                .unwrap();
        }
        let e = tf
            .insert(&ts("odom", "one_more", 1, at(0.0, 0.0, 0.0)), false)
            .unwrap_err();
        assert!(e.to_string().contains("more than 10000 frames"), "{e}");
        // A frame it knows still takes transforms.
        tf.insert(&ts("odom", "f7", 2, at(1.0, 0.0, 0.0)), false)
            .unwrap();
    }

    #[test]
    fn regression_a_missing_or_looping_chain_is_named_not_a_hang() {
        let mut tf = TfBuffer::new();
        tf.insert(&ts("a", "b", 0, at(1.0, 0.0, 0.0)), true)
            .unwrap();
        tf.insert(&ts("b", "c", 0, at(1.0, 0.0, 0.0)), true)
            .unwrap();
        tf.insert(&ts("c", "a", 0, at(1.0, 0.0, 0.0)), true)
            .unwrap();
        let e = tf.lookup("map", "b", &Time::default(), 1.0).unwrap_err();
        assert!(e.to_string().contains("loops"), "{e}");
        let mut tf = TfBuffer::new();
        tf.insert(&ts("odom", "base_link", 0, at(1.0, 0.0, 0.0)), true)
            .unwrap();
        let e = tf
            .lookup("odom", "camera", &Time::default(), 1.0)
            .unwrap_err();
        assert!(e.to_string().contains("not connected"), "{e}");
        assert!(
            tf.insert(&ts("x", "x", 0, at(0.0, 0.0, 0.0)), true)
                .is_err()
        );
    }

    proptest! {
        #[test]
        fn looking_up_there_and_back_is_the_identity(
            x in -10.0f64..10.0, y in -10.0f64..10.0, yaw in -3.0f64..3.0,
            cx in -1.0f64..1.0, cyaw in -3.0f64..3.0,
        ) {
            let mut tf = TfBuffer::new();
            tf.insert(&ts("odom", "base", 1, at(x, y, yaw)), false).unwrap();
            tf.insert(&ts("base", "cam", 0, at(cx, 0.0, cyaw)), true).unwrap();
            let t = Time { sec: 1, nanosec: 0 };
            let a = tf.lookup("odom", "cam", &t, 0.0).unwrap();
            let b = tf.lookup("cam", "odom", &t, 0.0).unwrap();
            let d = ((a * b).to_homogeneous() - Isometry3::<f64>::identity().to_homogeneous()).abs().max();
            prop_assert!(d < 1e-9);
        }
    }
}
