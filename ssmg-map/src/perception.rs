//! The perception seams: what the maps need from models, as traits the caller
//! implements (a Grounding-DINO + `MobileSAM` service, a BLIP-2 scorer, a captioner, or
//! the simulated models of `ssmg-sim`).

use crate::{DepthFrame, Detection, MapError, PixelBox, RgbImage};

/// One RGB-D observation: the colour image and the posed depth frame.
#[derive(Debug, Clone)]
pub struct Observation {
    /// Colour image, the size of the depth image.
    pub rgb: RgbImage,
    /// Depth, intrinsics and camera pose.
    pub frame: DepthFrame,
}

/// The sentence the value map scores an image against for a target (VLFM's prompt).
pub fn value_prompt(target: &str) -> String {
    format!("Seems like there is a {target} ahead.")
}

/// An open-vocabulary object detector with instance masks.
///
/// Implement it for your detection service. Return an empty list, not an error, when
/// nothing is seen; errors are for failures of the service itself.
pub trait Detector {
    /// Detections (box, score, category, mask) in one observation.
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError>;

    /// Detections of the listed categories only.
    fn detect_categories(
        &mut self,
        observation: &Observation,
        categories: &[&str],
    ) -> Result<Vec<Detection>, MapError> {
        let mut all = self.detect(observation)?;
        all.retain(|d| categories.contains(&d.category.as_str()));
        Ok(all)
    }
}

/// An image-text relevance model (BLIP-2 image-text matching in the method).
///
/// Implement it for your scoring service. Scores must be finite; the value map rejects
/// others.
pub trait RelevanceScorer {
    /// How well the observation's image matches `text`.
    fn score(&mut self, observation: &Observation, text: &str) -> Result<f32, MapError>;

    /// The score against the value-map prompt for `target` ([`value_prompt`]).
    fn score_target(&mut self, observation: &Observation, target: &str) -> Result<f32, MapError> {
        self.score(observation, &value_prompt(target))
    }
}

/// An image captioner.
///
/// Implement it for your captioning model; override [`Captioner::caption_region`] if
/// the model can caption a crop.
pub trait Captioner {
    /// A caption of the whole observation.
    fn caption(&mut self, observation: &Observation) -> Result<String, MapError>;

    /// A caption of one region (defaults to the whole observation's caption).
    fn caption_region(
        &mut self,
        observation: &Observation,
        region: &PixelBox,
    ) -> Result<String, MapError> {
        let _ = region;
        self.caption(observation)
    }
}

/// The detector of a robot without one: nothing is ever seen. With it the navigator
/// explores, and object goals end by their step budget.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoDetector;

impl Detector for NoDetector {
    fn detect(&mut self, _: &Observation) -> Result<Vec<Detection>, MapError> {
        Ok(Vec::new())
    }
}

/// The scorer of a robot without one: the same relevance (0.5) everywhere, so the
/// value map stays flat and frontiers are ordered by distance alone.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UniformScorer;

impl RelevanceScorer for UniformScorer {
    fn score(&mut self, _: &Observation, _: &str) -> Result<f32, MapError> {
        Ok(0.5)
    }
}

/// The captioner of a robot without one: every caption is empty.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoCaptioner;

impl Captioner for NoCaptioner {
    fn caption(&mut self, _: &Observation) -> Result<String, MapError> {
        Ok(String::new())
    }
}

impl<T: Detector + ?Sized> Detector for &mut T {
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError> {
        (**self).detect(observation)
    }
}
impl<T: Detector + ?Sized> Detector for Box<T> {
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError> {
        (**self).detect(observation)
    }
}
impl<T: RelevanceScorer + ?Sized> RelevanceScorer for &mut T {
    fn score(&mut self, observation: &Observation, text: &str) -> Result<f32, MapError> {
        (**self).score(observation, text)
    }
}
impl<T: RelevanceScorer + ?Sized> RelevanceScorer for Box<T> {
    fn score(&mut self, observation: &Observation, text: &str) -> Result<f32, MapError> {
        (**self).score(observation, text)
    }
}
impl<T: Captioner + ?Sized> Captioner for &mut T {
    fn caption(&mut self, observation: &Observation) -> Result<String, MapError> {
        (**self).caption(observation)
    }
    fn caption_region(
        &mut self,
        observation: &Observation,
        region: &PixelBox,
    ) -> Result<String, MapError> {
        (**self).caption_region(observation, region)
    }
}
impl<T: Captioner + ?Sized> Captioner for Box<T> {
    fn caption(&mut self, observation: &Observation) -> Result<String, MapError> {
        (**self).caption(observation)
    }
    fn caption_region(
        &mut self,
        observation: &Observation,
        region: &PixelBox,
    ) -> Result<String, MapError> {
        (**self).caption_region(observation, region)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DepthImage, InstanceMask, PinholeIntrinsics};

    struct Fixed(Vec<Detection>);
    impl Detector for Fixed {
        fn detect(&mut self, _: &Observation) -> Result<Vec<Detection>, MapError> {
            Ok(self.0.clone())
        }
    }
    struct Echo;
    impl RelevanceScorer for Echo {
        fn score(&mut self, _: &Observation, text: &str) -> Result<f32, MapError> {
            Ok(text.len() as f32)
        }
    }

    fn obs() -> Observation {
        let k = PinholeIntrinsics::from_hfov(2, 2, 1.0).unwrap();
        Observation {
            rgb: RgbImage::new(2, 2, vec![0; 12]).unwrap(),
            frame: DepthFrame::new(
                DepthImage::new(2, 2, vec![1.0; 4]).unwrap(),
                k,
                nalgebra::Isometry3::identity(),
            )
            .unwrap(),
        }
    }

    fn det(cat: &str) -> Detection {
        Detection {
            bbox: PixelBox {
                u_min: 0,
                v_min: 0,
                u_max: 1,
                v_max: 1,
            },
            score: 0.5,
            category: cat.into(),
            mask: InstanceMask::new(2, 2, vec![true, false, false, false]).unwrap(),
        }
    }

    #[test]
    fn provided_helpers_and_forwarding_impls() {
        let mut d = Fixed(vec![det("cup"), det("towel")]);
        let got = d.detect_categories(&obs(), &["towel"]).unwrap();
        assert_eq!(got, vec![det("towel")]);
        let mut boxed: Box<dyn Detector> = Box::new(Fixed(vec![det("cup")]));
        assert_eq!(boxed.detect(&obs()).unwrap().len(), 1);
        let mut s = Echo;
        let by_ref: &mut dyn RelevanceScorer = &mut s;
        let n = by_ref.score_target(&obs(), "towel").unwrap();
        assert!((n - value_prompt("towel").len() as f32).abs() < f32::EPSILON);
        assert_eq!(value_prompt("towel"), "Seems like there is a towel ahead.");
    }
}
