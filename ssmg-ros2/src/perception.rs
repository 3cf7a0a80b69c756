//! The node's perception settings: the robot's detector over its topic, and the
//! models a vision-language server answers for (reasoner, relevance, captions).

use serde::{Deserialize, Serialize};
use ssmg_policy::vlm_models::KeyframeConfig;
use ssmg_vlm::perceive::BoxFormat;

use crate::Ros2Error;
use crate::detections::DetectorConfig;

/// The perception models of a navigator on the node. A detector, scorer and captioner
/// can also be Rust trait objects (plug yours in through the library); here the
/// detector is the robot's own over its topic, and the reasoner, the scorer and the
/// captioner can be an OpenAI-compatible chat server.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// The reasoner's server; none: the navigator has no reasoner.
    pub reasoner: Option<ReasonerServer>,
    /// The detector: the robot's own, publishing `vision_msgs/Detection2DArray`
    /// (`{topic: /detections, labels, min_score, wait_s}`), or the model server's
    /// open-vocabulary boxes on keyframes (`{vlm: {categories: [...]}}`); none: nothing
    /// is detected (object goals end by their budget).
    pub detector: Option<DetectorChoice>,
    /// The value map's relevance of a view to the goal: `none` (even everywhere: the
    /// value map then only says what was seen) or `vlm` (the model server, on
    /// keyframes).
    pub scorer: ModelChoice,
    /// Captions of the objects detected: `none` or `vlm` (on keyframes).
    pub captioner: ModelChoice,
    /// The server the `vlm` choices ask, and how.
    pub vlm: VlmModels,
}

/// Where the navigator's detections come from.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum DetectorChoice {
    /// The robot's own detector, over its topic.
    Topic(DetectorConfig),
    /// The model server's boxes (`perception.vlm`'s server, box format and keyframes).
    Vlm {
        /// What it looks for.
        vlm: VlmDetectorConfig,
    },
}

/// The model server as a detector.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VlmDetectorConfig {
    /// Categories always looked for, besides the goal's and those already in memory.
    pub categories: Vec<String>,
}

impl<'de> Deserialize<'de> for DetectorChoice {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // One map with every key of both forms, so that an unknown key is named (an
        // untagged enum says only that no form matched).
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Either {
            vlm: Option<VlmDetectorConfig>,
            topic: Option<String>,
            #[serde(default)]
            labels: Option<std::path::PathBuf>,
            min_score: Option<f64>,
            wait_s: Option<f64>,
        }
        let e = Either::deserialize(d)?;
        let topical =
            e.topic.is_some() || e.labels.is_some() || e.min_score.is_some() || e.wait_s.is_some();
        match e.vlm {
            Some(_) if topical => Err(serde::de::Error::custom(
                "a detector is either the robot's (topic, labels, min_score, wait_s) or the model server's (vlm), not both",
            )),
            Some(vlm) => Ok(Self::Vlm { vlm }),
            None => {
                let d = DetectorConfig::default();
                Ok(Self::Topic(DetectorConfig {
                    topic: e.topic.unwrap_or(d.topic),
                    labels: e.labels,
                    min_score: e.min_score.unwrap_or(d.min_score),
                    wait_s: e.wait_s.unwrap_or(d.wait_s),
                }))
            }
        }
    }
}

/// Whether a model is there, and which.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelChoice {
    /// No model.
    #[default]
    None,
    /// The vision-language server of `perception.vlm`.
    Vlm,
}

/// How the `vlm` perception choices ask their server.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VlmModels {
    /// The server; none: the reasoner's (`perception.reasoner`).
    pub server: Option<ReasonerServer>,
    /// How the model writes boxes (`pixels_xyxy`, `norm1000_xyxy`, `norm1000_yxyx`).
    pub box_format: BoxFormat,
    /// Which frames it is asked about (a model takes seconds an image).
    pub keyframes: KeyframeConfig,
}

/// An OpenAI-compatible chat server.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReasonerServer {
    /// Base URL, up to and including `/v1`.
    pub base_url: String,
    /// Model name.
    pub model: String,
    /// Environment variable holding the API key.
    #[serde(default)]
    pub api_key_env: Option<String>,
    /// Seconds to wait for one answer, 1 to 600.
    #[serde(default = "default_timeout_s")]
    pub timeout_s: u64,
}

const fn default_timeout_s() -> u64 {
    60
}

impl ReasonerServer {
    fn validate(&self, key: &str) -> Result<(), Ros2Error> {
        if self.base_url.trim().is_empty() || self.model.trim().is_empty() {
            return Err(Ros2Error::Config(format!("{key} needs base_url and model")));
        }
        if !(1..=600).contains(&self.timeout_s) {
            return Err(Ros2Error::Config(format!(
                "{key}.timeout_s {} is not between 1 and 600",
                self.timeout_s
            )));
        }
        Ok(())
    }
}

impl PerceptionConfig {
    /// The server the `vlm` choices ask: `vlm.server`, else the reasoner's.
    #[must_use]
    pub fn vlm_server(&self) -> Option<&ReasonerServer> {
        self.vlm.server.as_ref().or(self.reasoner.as_ref())
    }

    /// Whether any choice asks the `vlm` server.
    #[must_use]
    pub fn uses_vlm(&self) -> bool {
        self.scorer == ModelChoice::Vlm
            || self.captioner == ModelChoice::Vlm
            || self.vlm_detector().is_some()
    }

    /// The robot's detector over its topic, when that is the detector.
    #[must_use]
    pub const fn detector_topic(&self) -> Option<&DetectorConfig> {
        match &self.detector {
            Some(DetectorChoice::Topic(d)) => Some(d),
            _ => None,
        }
    }

    /// The model server as the detector, when it is.
    #[must_use]
    pub const fn vlm_detector(&self) -> Option<&VlmDetectorConfig> {
        match &self.detector {
            Some(DetectorChoice::Vlm { vlm }) => Some(vlm),
            _ => None,
        }
    }

    /// Checks servers, keyframes and the detector; a `vlm` choice needs a server.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        if let Some(d) = self.detector_topic() {
            d.validate()?;
        }
        if let Some(r) = &self.reasoner {
            r.validate("perception.reasoner")?;
        }
        if let Some(r) = &self.vlm.server {
            r.validate("perception.vlm.server")?;
        }
        self.vlm
            .keyframes
            .validate()
            .map_err(|e| Ros2Error::Config(format!("perception.vlm.keyframes: {e}")))?;
        for (key, vlm) in [
            ("scorer", self.scorer == ModelChoice::Vlm),
            ("captioner", self.captioner == ModelChoice::Vlm),
            ("detector", self.vlm_detector().is_some()),
        ] {
            if vlm && self.vlm_server().is_none() {
                return Err(Ros2Error::Config(format!(
                    "perception.{key} is vlm, but neither perception.vlm.server nor perception.reasoner names a server"
                )));
            }
        }
        if let Some(v) = self.vlm_detector()
            && v.categories.iter().any(|c| c.trim().is_empty())
        {
            return Err(Ros2Error::Config(
                "perception.detector.vlm.categories has an empty name".into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn server() -> ReasonerServer {
        ReasonerServer {
            base_url: "http://127.0.0.1:11434/v1".into(),
            model: "qwen2.5vl".into(),
            api_key_env: None,
            timeout_s: 60,
        }
    }

    #[test]
    fn a_vlm_choice_asks_its_own_server_else_the_reasoners_and_needs_one() {
        let mut p = PerceptionConfig {
            scorer: ModelChoice::Vlm,
            ..PerceptionConfig::default()
        };
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("perception.scorer is vlm"), "{e}");
        p.reasoner = Some(server());
        assert!(p.validate().is_ok());
        assert_eq!(p.vlm_server(), p.reasoner.as_ref());
        let own = ReasonerServer {
            model: "other".into(),
            ..server()
        };
        p.vlm.server = Some(own.clone());
        assert_eq!(p.vlm_server(), Some(&own));
        p.vlm.server = Some(ReasonerServer {
            timeout_s: 0,
            ..own
        });
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("perception.vlm.server.timeout_s 0"), "{e}");
    }

    #[test]
    fn regression_bad_keyframes_and_unknown_choices_are_refused_with_their_key() {
        let mut p = PerceptionConfig::default();
        p.vlm.keyframes.every_n_frames = 0;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("perception.vlm.keyframes"), "{e}");
        for bad in [
            "scorer: clip\n",
            "captioner: 1\n",
            "vlm: {box_format: xywh}\n",
        ] {
            let r: Result<PerceptionConfig, _> = serde_saphyr::from_str(bad);
            assert!(r.is_err(), "{bad}");
        }
        let p: PerceptionConfig = serde_saphyr::from_str(
            "scorer: vlm\ncaptioner: none\nvlm: {box_format: norm1000_yxyx}\n",
        )
        .unwrap();
        assert_eq!(p.scorer, ModelChoice::Vlm);
        assert_eq!(p.vlm.box_format, BoxFormat::Norm1000Yxyx);
    }
}
