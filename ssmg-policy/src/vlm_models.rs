//! The map's perception seams on a vision-language model: [`VlmScorer`] (the value
//! map's relevance), [`VlmCaptioner`] (captions of views and crops) and [`VlmDetector`]
//! (open-vocabulary boxes, masked from depth), each over an `ssmg_vlm`
//! [`VlmPerception`] and so over any OpenAI-compatible server.
//!
//! A model takes 0.5 to 5 s an image, so each asks about keyframes only
//! ([`Keyframes`]: a frame after the camera moved `min_move_m` or turned
//! `min_turn_rad`, or every `every_n_frames`) and answers other frames from what it
//! last learnt: the scorer with its last score for the same target, the captioner and
//! the detector with nothing (a box of an older frame would be masked on the wrong
//! depth). Occupancy is integrated every frame regardless: the navigator calls these
//! after the map update.

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use ssmg_map::{
    BoxMaskConfig, BoxMasker, Captioner, Detection, Detector, MapError, Observation, PixelBox,
    RelevanceScorer, RgbImage,
};
use ssmg_vlm::ChatModel;
use ssmg_vlm::perceive::VlmPerception;
use std::sync::{Arc, Mutex, PoisonError};

/// When a frame is a keyframe.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeyframeConfig {
    /// A frame after the camera moved this far since the last keyframe, metres.
    pub min_move_m: f64,
    /// A frame after the camera turned this far, radians.
    pub min_turn_rad: f64,
    /// At least every this many frames (1: every frame).
    pub every_n_frames: u32,
}

impl Default for KeyframeConfig {
    fn default() -> Self {
        Self {
            min_move_m: 0.5,
            min_turn_rad: 0.5,
            every_n_frames: 15,
        }
    }
}

impl KeyframeConfig {
    /// Checks that the distances are finite and not negative and the count at least 1.
    pub fn validate(&self) -> Result<(), MapError> {
        let ok = self.min_move_m.is_finite()
            && self.min_move_m >= 0.0
            && self.min_turn_rad.is_finite()
            && self.min_turn_rad >= 0.0
            && self.every_n_frames >= 1;
        if ok {
            Ok(())
        } else {
            Err(MapError::InvalidParameter {
                what: "keyframes",
                reason: format!(
                    "min_move_m {} and min_turn_rad {} must be finite and >= 0, every_n_frames {} >= 1",
                    self.min_move_m, self.min_turn_rad, self.every_n_frames
                ),
            })
        }
    }
}

/// Decides keyframes from the camera's poses, one call a frame.
#[derive(Debug, Clone)]
pub struct Keyframes {
    config: KeyframeConfig,
    last: Option<Isometry3<f64>>,
    since: u32,
}

impl Keyframes {
    /// Keyframes by `config` (checked).
    pub fn new(config: KeyframeConfig) -> Result<Self, MapError> {
        config.validate()?;
        Ok(Self {
            config,
            last: None,
            since: 0,
        })
    }

    /// Whether the frame with the camera at `world_from_camera` is a keyframe (the
    /// first always is).
    pub fn is_key(&mut self, world_from_camera: &Isometry3<f64>) -> bool {
        self.since += 1;
        let key = self.last.is_none_or(|last| {
            let moved = (world_from_camera.translation.vector - last.translation.vector).norm();
            let turned = last.rotation.angle_to(&world_from_camera.rotation);
            moved >= self.config.min_move_m
                || turned >= self.config.min_turn_rad
                || self.since >= self.config.every_n_frames
        });
        if key {
            self.last = Some(*world_from_camera);
            self.since = 0;
        }
        key
    }
}

fn failed(e: ssmg_vlm::VlmError) -> MapError {
    MapError::Perception(Box::new(e))
}

fn png_of(rgb: &RgbImage) -> Result<Vec<u8>, MapError> {
    ssmg_graph::rgb_png(rgb).map_err(|e| MapError::Perception(Box::new(e)))
}

/// The part of `rgb` inside `b` (cut to the image).
fn crop(rgb: &RgbImage, b: &PixelBox) -> Option<RgbImage> {
    let w = rgb.width();
    let b = b.cut_to(w, rgb.height())?;
    let (u0, v0, u1, v1) = (b.u_min, b.v_min, b.u_max, b.v_max);
    let mut data = Vec::with_capacity((u1 - u0) * (v1 - v0) * 3);
    for v in v0..v1 {
        data.extend_from_slice(&rgb.data()[(v * w + u0) * 3..(v * w + u1) * 3]);
    }
    RgbImage::new(u1 - u0, v1 - v0, data).ok()
}

/// The value map's relevance from a model, asked on keyframes; other frames take the
/// last score for the same target.
#[derive(Debug)]
pub struct VlmScorer<M> {
    perception: VlmPerception<M>,
    keyframes: Keyframes,
    last: Option<(String, f32)>,
}

impl<M: ChatModel> VlmScorer<M> {
    /// A scorer asking `perception` on the keyframes of `keyframes`.
    pub fn new(perception: VlmPerception<M>, keyframes: KeyframeConfig) -> Result<Self, MapError> {
        Ok(Self {
            perception,
            keyframes: Keyframes::new(keyframes)?,
            last: None,
        })
    }

    /// What was asked so far.
    pub const fn ledger(&self) -> &ssmg_vlm::perceive::PerceptionLedger {
        self.perception.ledger()
    }
}

impl<M: ChatModel> RelevanceScorer for VlmScorer<M> {
    fn score(&mut self, observation: &Observation, text: &str) -> Result<f32, MapError> {
        let key = self.keyframes.is_key(observation.frame.world_from_camera());
        if !key
            && let Some((t, s)) = &self.last
            && t == text
        {
            return Ok(*s);
        }
        let png = png_of(&observation.rgb)?;
        let s = self.perception.relevance(&png, text).map_err(failed)?;
        self.last = Some((text.to_owned(), s));
        Ok(s)
    }

    fn score_target(&mut self, observation: &Observation, target: &str) -> Result<f32, MapError> {
        // The model is asked about the target itself, not VLFM's sentence.
        self.score(observation, target)
    }
}

/// Captions from a model: of the whole view, and of a detection's crop; asked on
/// keyframes, empty on the others (the object is still placed, without a caption).
#[derive(Debug)]
pub struct VlmCaptioner<M> {
    perception: VlmPerception<M>,
    keyframes: Keyframes,
    /// The pose of the frame last judged, and whether it was a keyframe: a frame's
    /// crops are asked about together.
    frame: Option<(Isometry3<f64>, bool)>,
}

impl<M: ChatModel> VlmCaptioner<M> {
    /// A captioner asking `perception` on the keyframes of `keyframes`.
    pub fn new(perception: VlmPerception<M>, keyframes: KeyframeConfig) -> Result<Self, MapError> {
        Ok(Self {
            perception,
            keyframes: Keyframes::new(keyframes)?,
            frame: None,
        })
    }

    fn on_keyframe(&mut self, observation: &Observation) -> bool {
        let pose = *observation.frame.world_from_camera();
        match self.frame {
            Some((p, key)) if p == pose => key,
            _ => {
                let key = self.keyframes.is_key(&pose);
                self.frame = Some((pose, key));
                key
            }
        }
    }
}

impl<M: ChatModel> Captioner for VlmCaptioner<M> {
    fn caption(&mut self, observation: &Observation) -> Result<String, MapError> {
        if !self.on_keyframe(observation) {
            return Ok(String::new());
        }
        let png = png_of(&observation.rgb)?;
        self.perception.caption(&png).map_err(failed)
    }

    fn caption_region(
        &mut self,
        observation: &Observation,
        region: &PixelBox,
    ) -> Result<String, MapError> {
        if !self.on_keyframe(observation) {
            return Ok(String::new());
        }
        let Some(part) = crop(&observation.rgb, region) else {
            return Ok(String::new());
        };
        let png = png_of(&part)?;
        self.perception.caption(&png).map_err(failed)
    }
}

/// The categories a [`VlmDetector`] looks for; clones share them, so the owner of the
/// navigator sets them as goals change (the goal's category and those in memory).
#[derive(Debug, Clone, Default)]
pub struct Categories(Arc<Mutex<Vec<String>>>);

impl Categories {
    /// Looks for `names` from now on.
    pub fn set(&self, names: Vec<String>) {
        *self.0.lock().unwrap_or_else(PoisonError::into_inner) = names;
    }

    /// Looks for what a goal needs: its category, `fixed`, and the categories already
    /// in `memory` (so that what moved is seen again), each once, in that order. Call it
    /// as each goal begins.
    pub fn set_for_goal(&self, category: &str, fixed: &[String], memory: &ssmg_graph::Memory) {
        let mut names = vec![category.to_owned()];
        names.extend(fixed.iter().cloned());
        names.extend(memory.objects().iter().map(|o| o.category().to_owned()));
        let mut seen = std::collections::BTreeSet::new();
        names.retain(|n| seen.insert(n.clone()));
        self.set(names);
    }

    /// The names looked for.
    pub fn get(&self) -> Vec<String> {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
}

/// Why a model server's boxes were refused (outside the image, not asked for,
/// unreadable, no depth to mask them by), newest last; clones share, so that the owner
/// of the navigator can say them (the ROS node puts them on its status). At most
/// [`Refusals::KEPT`] reasons wait; all are counted.
#[derive(Debug, Clone, Default)]
pub struct Refusals(Arc<Mutex<(std::collections::VecDeque<String>, u64)>>);

impl Refusals {
    /// Reasons kept until taken.
    pub const KEPT: usize = 256;

    fn push(&self, why: String) {
        let mut g = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if g.0.len() == Self::KEPT {
            g.0.pop_front();
        }
        g.0.push_back(why);
        g.1 += 1;
    }

    /// The reasons since the last call, oldest first.
    pub fn take(&self) -> Vec<String> {
        let mut g = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        g.0.drain(..).collect()
    }

    /// Boxes refused so far.
    pub fn count(&self) -> u64 {
        self.0.lock().unwrap_or_else(PoisonError::into_inner).1
    }
}

/// Open-vocabulary detection from a model: boxes of the [`Categories`] on keyframes,
/// each masked from depth ([`BoxMasker`]); nothing on other frames. Boxes the model
/// gets wrong (outside the image, not asked for, unreadable) are refused and counted in
/// [`Self::ledger`]; an answer that cannot be read at all is an error the navigator
/// reports.
#[derive(Debug)]
pub struct VlmDetector<M> {
    perception: VlmPerception<M>,
    keyframes: Keyframes,
    categories: Categories,
    masker: BoxMasker,
    refusals: Refusals,
}

impl<M: ChatModel> VlmDetector<M> {
    /// A detector asking `perception` for `categories` on keyframes, masking boxes by
    /// `masks`.
    pub fn new(
        perception: VlmPerception<M>,
        keyframes: KeyframeConfig,
        categories: Categories,
        masks: BoxMaskConfig,
    ) -> Result<Self, MapError> {
        Ok(Self {
            perception,
            keyframes: Keyframes::new(keyframes)?,
            categories,
            masker: BoxMasker::new(masks)?,
            refusals: Refusals::default(),
        })
    }

    /// What was asked so far.
    pub const fn ledger(&self) -> &ssmg_vlm::perceive::PerceptionLedger {
        self.perception.ledger()
    }

    /// The handle its refused boxes' reasons go to.
    pub fn refusals(&self) -> Refusals {
        self.refusals.clone()
    }
}

impl<M: ChatModel> Detector for VlmDetector<M> {
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError> {
        if !self.keyframes.is_key(observation.frame.world_from_camera()) {
            return Ok(Vec::new());
        }
        let names = self.categories.get();
        if names.is_empty() {
            return Ok(Vec::new());
        }
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let rgb = &observation.rgb;
        let png = png_of(rgb)?;
        let (w, h) = (rgb.width(), rgb.height());
        let found = self
            .perception
            .detect(&png, w as u32, h as u32, &names)
            .map_err(failed)?;
        let depth = observation.frame.depth();
        let (sx, sy) = (
            depth.width() as f64 / w as f64,
            depth.height() as f64 / h as f64,
        );
        for why in found.refused {
            self.refusals.push(why);
        }
        // Colour and depth are registered; a depth image of another size is scaled.
        let mut kept = Vec::with_capacity(found.boxes.len());
        for b in found.boxes {
            let [l, t, r, bt] = b.edges_px;
            let edges = [l * sx, t * sy, r * sx, bt * sy];
            let masked =
                PixelBox::from_edges_px(edges, depth.width(), depth.height()).and_then(|bbox| {
                    self.masker
                        .detection(&observation.frame, bbox, b.score, b.label.clone())
                });
            match masked {
                Some(d) => kept.push(d),
                None => self.refusals.push(format!(
                    "{} box {:?}: no depth within range to mask it by",
                    b.label, b.edges_px
                )),
            }
        }
        Ok(kept)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ssmg_map::{DepthFrame, DepthImage, PinholeIntrinsics, world_from_camera_on_base};
    use ssmg_vlm::perceive::PerceptionConfig;
    use ssmg_vlm::{ChatRequest, ChatResponse, VlmError};

    /// Answers in turn, and counts the questions.
    struct Script {
        replies: Vec<Result<String, VlmError>>,
        asked: Arc<Mutex<u32>>,
    }

    impl ChatModel for Script {
        fn complete(&mut self, _: &ChatRequest) -> Result<ChatResponse, VlmError> {
            *self.asked.lock().unwrap() += 1;
            if self.replies.is_empty() {
                return Err(VlmError::Model("no more answers".into()));
            }
            self.replies.remove(0).map(|text| ChatResponse {
                text,
                usage: None,
                attempts: 1,
            })
        }
    }

    fn script(replies: &[&str]) -> (VlmPerception<Script>, Arc<Mutex<u32>>) {
        let asked = Arc::new(Mutex::new(0));
        let m = Script {
            replies: replies.iter().map(|r| Ok((*r).to_owned())).collect(),
            asked: asked.clone(),
        };
        (VlmPerception::new(m, PerceptionConfig::default()), asked)
    }

    /// A 64 x 48 view from `x` metres: a box 1 m ahead on its left half, a wall at 3 m.
    fn obs(x: f64, yaw: f64) -> Observation {
        let k = PinholeIntrinsics::from_hfov(64, 48, 1.2).unwrap();
        let depth: Vec<f32> = (0..64 * 48)
            .map(|i| if i % 64 < 32 && i / 64 < 30 { 1.0 } else { 3.0 })
            .collect();
        Observation {
            rgb: RgbImage::new(64, 48, vec![128; 64 * 48 * 3]).unwrap(),
            frame: DepthFrame::new(
                DepthImage::new(64, 48, depth).unwrap(),
                k,
                world_from_camera_on_base([x, 0.0], yaw, 1.0, 0.0),
            )
            .unwrap(),
        }
    }

    #[test]
    fn a_goal_looks_for_its_category_the_fixed_ones_and_memorys_each_once() {
        let spec = ssmg_map::GridSpec::new(0.05, [0.0, 0.0], 40, 40).unwrap();
        let memory = ssmg_graph::Memory::new(spec, ssmg_graph::MemoryConfig::default()).unwrap();
        let c = Categories::default();
        let clone = c.clone();
        c.set_for_goal("chair", &["mug".into(), "chair".into()], &memory);
        // Clones share: the detector reads what the owner set.
        assert_eq!(clone.get(), vec!["chair".to_owned(), "mug".to_owned()]);
        c.set_for_goal("bed", &[], &memory);
        assert_eq!(clone.get(), vec!["bed".to_owned()]);
    }

    #[test]
    fn keyframes_come_with_motion_turns_and_time() {
        let mut k = Keyframes::new(KeyframeConfig {
            min_move_m: 0.5,
            min_turn_rad: 0.5,
            every_n_frames: 4,
        })
        .unwrap();
        let at = |x: f64, yaw: f64| world_from_camera_on_base([x, 0.0], yaw, 1.0, 0.0);
        let got: Vec<bool> = [
            at(0.0, 0.0),
            at(0.2, 0.0),
            at(0.6, 0.0),
            at(0.6, 0.3),
            at(0.6, 0.6),
            at(0.6, 0.6),
            at(0.6, 0.6),
            at(0.6, 0.6),
            at(0.6, 0.6),
        ]
        .iter()
        .map(|p| k.is_key(p))
        .collect();
        assert_eq!(
            got,
            [true, false, true, false, true, false, false, false, true]
        );
        assert!(
            Keyframes::new(KeyframeConfig {
                every_n_frames: 0,
                ..KeyframeConfig::default()
            })
            .is_err()
        );
        assert!(
            Keyframes::new(KeyframeConfig {
                min_move_m: f64::NAN,
                ..KeyframeConfig::default()
            })
            .is_err()
        );
    }

    #[test]
    fn the_scorer_asks_on_keyframes_and_a_garbage_answer_is_an_error_not_a_score() {
        let (p, asked) = script(&["{\"relevance\": 0.7}", "high", "{\"relevance\": 0.2}"]);
        let mut s = VlmScorer::new(p, KeyframeConfig::default()).unwrap();
        assert_eq!(
            s.score_target(&obs(0.0, 0.0), "chair").unwrap().to_bits(),
            0.7f32.to_bits()
        );
        // Not a keyframe: the last score, no question.
        assert_eq!(
            s.score_target(&obs(0.1, 0.0), "chair").unwrap().to_bits(),
            0.7f32.to_bits()
        );
        assert_eq!(*asked.lock().unwrap(), 1);
        // Moved: asked; "high" is refused.
        assert!(s.score_target(&obs(1.0, 0.0), "chair").is_err());
        assert_eq!(
            s.score_target(&obs(2.0, 0.0), "chair").unwrap().to_bits(),
            0.2f32.to_bits()
        );
        assert_eq!((s.ledger().calls, s.ledger().failed), (3, 1));
    }

    #[test]
    fn the_detector_masks_the_models_boxes_and_refuses_the_bad_ones() {
        let (p, asked) = script(&[
            "[{\"bbox_2d\": [0, 0, 40, 40], \"label\": \"cabinet\"}, {\"bbox_2d\": [100, 0, 140, 40], \"label\": \"cabinet\"}]",
        ]);
        let categories = Categories::default();
        let mut d = VlmDetector::new(
            p,
            KeyframeConfig::default(),
            categories.clone(),
            BoxMaskConfig::default(),
        )
        .unwrap();
        // Nothing to look for: nothing asked.
        assert!(d.detect(&obs(0.0, 0.0)).unwrap().is_empty());
        assert_eq!(*asked.lock().unwrap(), 0);
        categories.set(vec!["cabinet".into()]);
        let found = d.detect(&obs(1.0, 0.0)).unwrap();
        assert_eq!(found.len(), 1);
        // The mask is the cabinet at 1 m, not the wall at 3 m behind it in the box.
        let f = obs(1.0, 0.0);
        let depth = f.frame.depth();
        for (i, _) in found[0].mask.bits().iter().enumerate().filter(|(_, m)| **m) {
            assert_eq!(depth.data()[i].to_bits(), 1f32.to_bits());
        }
        assert_eq!(d.ledger().refused_boxes, 1);
        // The refused box's reason reaches the owner's handle, once.
        let why = d.refusals().take();
        assert_eq!(why.len(), 1, "{why:?}");
        assert_eq!(d.refusals().count(), 1);
        assert!(d.refusals().take().is_empty());
        // Not a keyframe: nothing, and no question.
        assert!(d.detect(&obs(1.1, 0.0)).unwrap().is_empty());
        assert_eq!(*asked.lock().unwrap(), 1);
    }

    #[test]
    fn the_captioner_captions_a_crop_once_a_keyframe_and_nothing_between() {
        let (p, asked) = script(&["a grey cabinet", "a second crop"]);
        let mut c = VlmCaptioner::new(p, KeyframeConfig::default()).unwrap();
        let o = obs(0.0, 0.0);
        let b = PixelBox {
            u_min: 0,
            v_min: 0,
            u_max: 32,
            v_max: 30,
        };
        assert_eq!(c.caption_region(&o, &b).unwrap(), "a grey cabinet");
        // Another crop of the same keyframe is asked too.
        assert_eq!(c.caption_region(&o, &b).unwrap(), "a second crop");
        assert_eq!(c.caption_region(&obs(0.1, 0.0), &b).unwrap(), "");
        let off = PixelBox {
            u_min: 100,
            v_min: 0,
            u_max: 120,
            v_max: 10,
        };
        assert_eq!(c.caption_region(&obs(2.0, 0.0), &off).unwrap(), "");
        assert_eq!(*asked.lock().unwrap(), 2);
        assert_eq!(
            crop(&o.rgb, &b).map(|r| (r.width(), r.height())),
            Some((32, 30))
        );
    }
}
