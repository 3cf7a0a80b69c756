//! What comes in: transforms, the detector's arrays, and the depth images paired with
//! their colour, camera info and pose, integrated (map mode) or kept for a driver
//! (drive mode); every message that cannot be used is an event, never a stop.

use std::time::Instant;

use crate::Ros2Error;
use crate::detections::FrameDetections;
use crate::msg::Time;
use crate::pair::{Paired, Skip, SkipReason, memory_around};
use crate::replay::Topics;

use super::{Mode, NodeEvent, READY_FRAMES, RosNode, take_all};

impl RosNode {
    /// Takes the waiting `/tf_static` and `/tf` messages into the buffer.
    pub(super) fn take_transforms(&mut self, topics: &Topics) -> usize {
        let streams = [
            (take_all(&self.tf_static), true, &topics.tf_static),
            (take_all(&self.tf), false, &topics.tf),
        ];
        let odometry = self.odometry.as_ref().map(take_all).unwrap_or_default();
        let mut taken = odometry.len();
        for (msgs, is_static, topic) in streams {
            taken += msgs.len();
            for m in msgs {
                match m {
                    Ok(m) => {
                        for t in &m.transforms {
                            if let Err(e) = self.pairer.transform(t, is_static) {
                                self.bad_transform(topic, &e);
                            }
                        }
                    }
                    Err(why) => self.undecodable(topic, why),
                }
            }
        }
        for m in odometry {
            match m {
                Ok(m) => {
                    if let Err(e) = self.pairer.odometry(&m) {
                        self.bad_transform(&topics.odometry, &e);
                    }
                }
                Err(why) => self.undecodable(&topics.odometry, why),
            }
        }
        taken
    }

    /// Takes the waiting detection arrays into the pairer; refused detections are
    /// events.
    pub(super) fn take_detections(&mut self) -> usize {
        let Some((sub, reader)) = &self.detections else {
            return 0;
        };
        let msgs = take_all(sub);
        let taken = msgs.len();
        let mut read = Vec::with_capacity(taken);
        for m in msgs {
            read.push(m.map(|a| (reader.read(&a), a.header.stamp)));
        }
        let topic = self
            .config
            .perception
            .detector_topic()
            .map(|d| d.topic.clone())
            .unwrap_or_default();
        for r in read {
            match r {
                Ok((got, stamp)) => {
                    let d = &mut self.stats.detections;
                    d.arrays += 1;
                    d.boxes += got.boxes.len() as u64;
                    d.refused += got.refused.len() as u64;
                    d.below_score += got.below_score as u64;
                    for why in got.refused {
                        self.refused(&topic, &stamp, why);
                    }
                    if let Some(old) = self.pairer.detections(&stamp, got.boxes) {
                        self.stats.detections.unmatched += 1;
                        self.refused(
                            &topic,
                            &old,
                            "no depth image was paired with this array's stamp (does the detector stamp its arrays with the colour image's stamp?)".into(),
                        );
                    }
                }
                Err(why) => self.undecodable(&topic, why),
            }
        }
        taken
    }

    pub(super) fn bad_transform(&mut self, topic: &str, e: &Ros2Error) {
        self.event(NodeEvent::BadTransform {
            why: format!("{topic}: {e}"),
        });
    }

    pub(super) fn undecodable(&mut self, topic: &str, why: String) {
        self.stats.undecodable += 1;
        self.event(NodeEvent::Undecodable {
            topic: topic.to_owned(),
            why,
        });
    }

    pub(super) fn refused(&mut self, topic: &str, stamp: &Time, why: String) {
        self.event(NodeEvent::Refused {
            topic: topic.to_owned(),
            stamp_s: stamp.seconds(),
            why,
        });
    }

    pub(super) fn skipped(&mut self, skip: Skip) {
        self.stats.skipped += 1;
        self.event(NodeEvent::Skipped {
            topic: self.config.topics.depth.clone(),
            skip,
        });
    }

    /// Integrates (map mode) or hands on (drive mode) what the pairer decided.
    /// Never fails: a frame the map cannot take is skipped with its reason.
    pub(super) fn integrate_paired(&mut self, clock_s: f64) {
        let mut paired = std::mem::take(&mut self.paired);
        self.pairer.poll(clock_s, &mut paired);
        for p in paired.drain(..) {
            let frame = match p {
                Paired::Frame(f) => *f,
                Paired::Skipped(s) => {
                    self.skipped(s);
                    continue;
                }
            };
            if frame.detections == FrameDetections::Missing {
                self.stats.detections.frames_without += 1;
            }
            if self.mode == Mode::Drive {
                self.ready.push_back(frame);
                if self.ready.len() > READY_FRAMES {
                    self.ready.pop_front();
                }
                self.stats.frames += 1;
                continue;
            }
            if self.memory_untouched {
                // The empty memory the node began with is remade around the first
                // frame's camera: its extent is measured from there.
                let old = self.memory.occupancy().spec();
                let side = old.width().max(old.height());
                let config = self.memory.config().clone();
                let depth = &self.config.depth;
                let fixed = &self.config.topics.fixed_frame;
                match memory_around(&frame, old.resolution_m(), side, config, depth, fixed) {
                    Ok(m) => {
                        self.memory = m;
                        self.memory_untouched = false;
                    }
                    Err(skip) => {
                        self.skipped(skip);
                        continue;
                    }
                }
            }
            match self.memory.occupancy_mut().integrate(&frame.frame) {
                Ok(_) => {
                    self.stats.frames += 1;
                    self.since_refresh += 1;
                }
                Err(e) => self.skipped(Skip {
                    stamp: frame.stamp,
                    reason: SkipReason::Refused { why: e.to_string() },
                }),
            }
        }
        self.paired = paired;
    }

    pub(super) fn check_stale(&mut self, now: Instant) {
        let names = [
            &self.config.topics.color,
            &self.config.topics.depth,
            &self.config.topics.camera_info,
        ];
        let since = self.started;
        let mut stale = Vec::new();
        for (live, name) in self.live.iter_mut().zip(names) {
            let last = live.last.unwrap_or(since);
            if !live.reported && now.duration_since(last).as_secs_f64() >= self.config.stale_after_s
            {
                live.reported = true;
                stale.push(name.clone());
            }
        }
        for topic in stale {
            self.event(NodeEvent::Stale { topic });
        }
    }
}
