//! Detections from the robot's own detector: `vision_msgs/Detection2DArray` on a
//! topic, read into boxes ([`DetectionReader`]), paired with the frames by stamp
//! ([`crate::pair::FramePairer::detections`]), and handed to a navigator as an
//! [`ssmg_map::Detector`] ([`TopicDetector`]) that turns each box into an instance mask
//! from the frame's depth ([`ssmg_map::BoxMasker`]).
//!
//! A detector node must stamp each array with the stamp of the image it ran on (the
//! colour image; depth registered to it has the same or a stamp within
//! `topics.sync_tolerance_s`), and give boxes in that image's pixels. A class id is
//! the category's name (`chair`), or an index into a label file (`labels:`) for
//! detectors that publish class indices, as COCO-trained ones do (`56`).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use serde::{Deserialize, Serialize};
use ssmg_map::{BoxMaskConfig, BoxMasker, Detection, Detector, MapError, Observation, PixelBox};

use crate::Ros2Error;
use crate::msg::{Detection2D, Detection2DArray};

/// Most detections read from one array; the rest are refused with one reason.
pub const MAX_DETECTIONS: usize = 256;
/// Most classes a label file may name.
pub const MAX_LABELS: usize = 100_000;

/// Where detections come from and which are kept.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// The `vision_msgs/Detection2DArray` topic.
    pub topic: String,
    /// A label file for class ids that are indices: YAML (a list of names, a map of
    /// index to name, or either under `names:`, as Ultralytics writes them) or one name
    /// a line. `null`: class ids are category names.
    pub labels: Option<PathBuf>,
    /// Detections scoring below this are dropped (0 to 1).
    pub min_score: f64,
    /// A frame waits at most this long for its detections, then is integrated without
    /// objects and counted, seconds (0 to 10).
    pub wait_s: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            topic: "/detections".into(),
            labels: None,
            min_score: 0.3,
            wait_s: 0.2,
        }
    }
}

impl DetectorConfig {
    /// Checks the topic's name and the ranges.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        crate::names::check_topic("perception.detector.topic", &self.topic)?;
        if !(self.min_score.is_finite() && (0.0..=1.0).contains(&self.min_score)) {
            return Err(Ros2Error::Config(format!(
                "perception.detector.min_score {:?} is not between 0 and 1",
                self.min_score
            )));
        }
        if !(self.wait_s.is_finite() && (0.0..=10.0).contains(&self.wait_s)) {
            return Err(Ros2Error::Config(format!(
                "perception.detector.wait_s {:?} is not between 0 and 10 s",
                self.wait_s
            )));
        }
        Ok(())
    }
}

/// Class names by index, from a label file.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Labels {
    names: Vec<Option<String>>,
}

/// The YAML shapes a label file may have.
#[derive(Deserialize)]
#[serde(untagged)]
enum LabelYaml {
    List(Vec<String>),
    Map(std::collections::BTreeMap<usize, String>),
    Names { names: Box<LabelYaml> },
}

impl Labels {
    /// Reads a label file (a regular file of at most 4 MiB).
    pub fn load(path: &Path) -> Result<Self, Ros2Error> {
        let text = ssmg_map::read_text_capped(path, 4 << 20).map_err(|e| Ros2Error::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(e.to_string()),
        })?;
        Self::parse(&text).map_err(|why| Ros2Error::Config(format!("{}: {why}", path.display())))
    }

    /// Labels from a file's text: YAML if it is a list or map of names (perhaps under
    /// `names:`), else one name a line (blank lines and lines starting with `#` skipped).
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut names: Vec<Option<String>> = Vec::new();
        match serde_saphyr::from_str::<LabelYaml>(text) {
            Ok(yaml) => {
                let mut y = yaml;
                while let LabelYaml::Names { names: inner } = y {
                    y = *inner;
                }
                match y {
                    LabelYaml::List(v) => names = v.into_iter().map(Some).collect(),
                    LabelYaml::Map(m) => {
                        let Some((&last, _)) = m.last_key_value() else {
                            return Err("no labels".into());
                        };
                        if last >= MAX_LABELS {
                            return Err(format!("index {last} is past {MAX_LABELS} labels"));
                        }
                        names = vec![None; last + 1];
                        for (i, n) in m {
                            names[i] = Some(n);
                        }
                    }
                    LabelYaml::Names { .. } => {}
                }
            }
            Err(_) => {
                names = text
                    .lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty() && !l.starts_with('#'))
                    .map(|l| Some(l.to_owned()))
                    .collect();
            }
        }
        if names.len() > MAX_LABELS {
            return Err(format!("{} labels, more than {MAX_LABELS}", names.len()));
        }
        if let Some(bad) = names.iter().flatten().find(|n| n.trim().is_empty()) {
            return Err(format!("an empty label ({bad:?})"));
        }
        if names.iter().all(Option::is_none) {
            return Err("no labels".into());
        }
        Ok(Self { names })
    }

    /// The name of class `index`.
    pub fn get(&self, index: usize) -> Option<&str> {
        self.names.get(index).and_then(|n| n.as_deref())
    }

    /// How many indices the file covers.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether it names nothing (never, for labels that loaded).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}

/// One detection read off an array: its category, score and box in the image's
/// pixels (not yet cut to an image).
#[derive(Debug, Clone, PartialEq)]
pub struct BoxDetection {
    /// The category.
    pub category: String,
    /// The detector's score, 0 to 1.
    pub score: f32,
    /// Left, top, right and bottom edges, pixels (`left < right`, `top < bottom`).
    pub edges_px: [f64; 4],
}

impl BoxDetection {
    /// The box on an image of `width` x `height` pixels: cut to the image, its edges
    /// rounded outwards; `None` when nothing of it is on the image.
    pub fn on_image(&self, width: usize, height: usize) -> Option<PixelBox> {
        PixelBox::from_edges_px(self.edges_px, width, height)
    }
}

/// What one array gave: the detections kept, and why the others were refused.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReadDetections {
    /// The detections kept.
    pub boxes: Vec<BoxDetection>,
    /// Detections scoring below `min_score` (dropped, not refused).
    pub below_score: usize,
    /// A reason for each refused detection (at most one for those past
    /// [`MAX_DETECTIONS`]).
    pub refused: Vec<String>,
}

/// Reads detection arrays into boxes: the best-scoring hypothesis of each detection,
/// its class id looked up, boxes checked.
#[derive(Debug, Clone, Default)]
pub struct DetectionReader {
    labels: Option<Labels>,
    min_score: f64,
}

impl DetectionReader {
    /// A reader with `labels` for class indices, dropping scores below `min_score`.
    pub const fn new(labels: Option<Labels>, min_score: f64) -> Self {
        Self { labels, min_score }
    }

    /// A reader for `config` (its label file read now).
    pub fn of(config: &DetectorConfig) -> Result<Self, Ros2Error> {
        config.validate()?;
        let labels = config.labels.as_deref().map(Labels::load).transpose()?;
        Ok(Self::new(labels, config.min_score))
    }

    /// The detections of `array`.
    pub fn read(&self, array: &Detection2DArray) -> ReadDetections {
        let mut out = ReadDetections::default();
        for (i, d) in array.detections.iter().enumerate() {
            if i == MAX_DETECTIONS {
                out.refused.push(format!(
                    "{} detections past the {MAX_DETECTIONS} read",
                    array.detections.len() - MAX_DETECTIONS
                ));
                break;
            }
            match self.one(d) {
                Ok(Some(b)) => out.boxes.push(b),
                Ok(None) => out.below_score += 1,
                Err(why) => out.refused.push(format!("detection {i}: {why}")),
            }
        }
        out
    }

    fn one(&self, d: &Detection2D) -> Result<Option<BoxDetection>, String> {
        let best = d
            .results
            .iter()
            .map(|r| &r.hypothesis)
            .filter(|h| h.score.is_finite())
            .max_by(|a, b| a.score.total_cmp(&b.score))
            .ok_or_else(|| {
                if d.results.is_empty() {
                    "no class hypothesis".to_owned()
                } else {
                    "no finite score".to_owned()
                }
            })?;
        if !(0.0..=1.0).contains(&best.score) {
            return Err(format!("score {} is not between 0 and 1", best.score));
        }
        if best.score < self.min_score {
            return Ok(None);
        }
        let id = best.class_id.trim();
        let category = match (&self.labels, id.parse::<usize>()) {
            (Some(labels), Ok(i)) => labels
                .get(i)
                .ok_or_else(|| {
                    format!(
                        "class id {i} is not in the label file ({} labels)",
                        labels.len()
                    )
                })?
                .to_owned(),
            _ if id.is_empty() => return Err("an empty class id".into()),
            _ => id.to_owned(),
        };
        let b = &d.bbox;
        let (cx, cy, theta) = (b.center.position.x, b.center.position.y, b.center.theta);
        let (sx, sy) = (b.size_x, b.size_y);
        if ![cx, cy, theta, sx, sy].iter().all(|v| v.is_finite()) {
            return Err("a box that is not finite".into());
        }
        if sx <= 0.0 || sy <= 0.0 {
            return Err(format!("a degenerate box ({sx} x {sy} pixels)"));
        }
        // A rotated box is read as the upright box around it.
        let (c, s) = (theta.cos().abs(), theta.sin().abs());
        let (hw, hh) = (f64::midpoint(sx * c, sy * s), f64::midpoint(sx * s, sy * c));
        let edges_px = [cx - hw, cy - hh, cx + hw, cy + hh];
        if edges_px.iter().any(|e| e.abs() > 1e6) {
            return Err(format!(
                "a box {sx} x {sy} at ({cx}, {cy}) far off any image"
            ));
        }
        Ok(Some(BoxDetection {
            category,
            score: best.score as f32,
            edges_px,
        }))
    }
}

/// A frame's detections, as the pairer decided them.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum FrameDetections {
    /// No detection stream is read.
    #[default]
    NotRead,
    /// No array for the frame's stamp arrived within the wait: integrated without
    /// objects.
    Missing,
    /// The array of the frame's stamp (perhaps empty: nothing seen).
    Boxes(Vec<BoxDetection>),
}

/// A navigator's [`Detector`] over the detections of the frame it is given: the
/// driver sets them ([`Self::set`]) as it hands the frame over, and each box becomes
/// a mask from the frame's depth. Clones share the detections.
#[derive(Debug, Clone)]
pub struct TopicDetector {
    current: Arc<Mutex<Vec<BoxDetection>>>,
    masker: BoxMasker,
}

impl TopicDetector {
    /// A detector masking boxes by `config`.
    pub fn new(config: BoxMaskConfig) -> Result<Self, Ros2Error> {
        Ok(Self {
            current: Arc::default(),
            masker: BoxMasker::new(config)?,
        })
    }

    /// The detections of the frame about to be stepped on (none for a frame whose
    /// detections did not arrive).
    pub fn set(&self, boxes: Vec<BoxDetection>) {
        *self.current.lock().unwrap_or_else(PoisonError::into_inner) = boxes;
    }
}

impl Detector for TopicDetector {
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError> {
        let boxes = self
            .current
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        let depth = observation.frame.depth();
        let (w, h) = (depth.width(), depth.height());
        // A box off the image, or with no reading above the floor, has nothing to place.
        Ok(boxes
            .into_iter()
            .filter_map(|b| {
                let bbox = b.on_image(w, h)?;
                self.masker
                    .detection(&observation.frame, bbox, b.score, b.category)
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{
        BoundingBox2D, Header, ObjectHypothesis, ObjectHypothesisWithPose, Point2D, VisionPose2D,
    };

    fn det(class: &str, score: f64, c: (f64, f64), size: (f64, f64)) -> Detection2D {
        Detection2D {
            header: Header::default(),
            results: vec![ObjectHypothesisWithPose {
                hypothesis: ObjectHypothesis {
                    class_id: class.into(),
                    score,
                },
                pose: crate::msg::PoseWithCovariance::default(),
            }],
            bbox: BoundingBox2D {
                center: VisionPose2D {
                    position: Point2D { x: c.0, y: c.1 },
                    theta: 0.0,
                },
                size_x: size.0,
                size_y: size.1,
            },
            id: String::new(),
        }
    }

    fn array(detections: Vec<Detection2D>) -> Detection2DArray {
        Detection2DArray {
            header: Header::default(),
            detections,
        }
    }

    #[test]
    fn label_files_of_every_shape_name_the_same_classes() {
        for text in [
            "person\nbicycle\n\n# a comment\ncar\n",
            "[person, bicycle, car]",
            "names: [person, bicycle, car]",
            "names:\n  0: person\n  1: bicycle\n  2: car\n",
            "0: person\n1: bicycle\n2: car\n",
        ] {
            let l = Labels::parse(text).unwrap_or_else(|e| panic!("{text:?}: {e}"));
            assert_eq!(
                (l.get(0), l.get(1), l.get(2), l.get(3)),
                (Some("person"), Some("bicycle"), Some("car"), None),
                "{text:?}"
            );
        }
        let sparse = Labels::parse("names: {0: person, 56: chair}").unwrap();
        assert_eq!((sparse.get(56), sparse.get(3)), (Some("chair"), None));
        for bad in ["", "# nothing\n", "names: {999999999: x}", "[person, '  ']"] {
            assert!(Labels::parse(bad).is_err(), "{bad:?}");
        }
        let e = Labels::load(Path::new("/nonexistent/labels.txt")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/labels.txt"), "{e}");
    }

    #[test]
    fn an_array_gives_its_good_boxes_and_a_reason_for_each_bad_one() {
        let labels = Labels::parse("names: {0: person, 56: chair}").unwrap();
        let reader = DetectionReader::new(Some(labels), 0.3);
        let mut rotated = det("chair", 0.9, (100.0, 50.0), (40.0, 20.0));
        rotated.bbox.center.theta = std::f64::consts::FRAC_PI_2;
        let mut no_hypothesis = det("chair", 0.9, (1.0, 1.0), (2.0, 2.0));
        no_hypothesis.results.clear();
        let read = reader.read(&array(vec![
            det("56", 0.8, (320.0, 240.0), (64.0, 48.0)),
            det("sofa", 0.7, (10.0, 10.0), (4.0, 4.0)),
            det("0", 0.1, (10.0, 10.0), (4.0, 4.0)),
            det("57", 0.9, (10.0, 10.0), (4.0, 4.0)),
            det("chair", 0.9, (f64::NAN, 10.0), (4.0, 4.0)),
            det("chair", 0.9, (10.0, 10.0), (0.0, 4.0)),
            det("chair", 7.0, (10.0, 10.0), (4.0, 4.0)),
            det("", 0.9, (10.0, 10.0), (4.0, 4.0)),
            no_hypothesis,
            rotated,
        ]));
        let names: Vec<&str> = read.boxes.iter().map(|b| b.category.as_str()).collect();
        assert_eq!(names, ["chair", "sofa", "chair"]);
        let e = read.boxes[0].edges_px;
        assert!(
            e.iter()
                .zip([288.0, 216.0, 352.0, 264.0])
                .all(|(a, b)| (a - b).abs() < 1e-9),
            "{e:?}"
        );
        // A quarter turn swaps the sides.
        let e = read.boxes[2].edges_px;
        assert!((e[2] - e[0] - 20.0).abs() < 1e-9 && (e[3] - e[1] - 40.0).abs() < 1e-9);
        assert_eq!(read.below_score, 1);
        let why = read.refused.join("; ");
        for reason in [
            "class id 57 is not in the label file",
            "not finite",
            "degenerate",
            "score 7 is not between 0 and 1",
            "an empty class id",
            "no class hypothesis",
        ] {
            assert!(why.contains(reason), "{reason}: {why}");
        }
        assert_eq!(read.refused.len(), 6);
    }

    #[test]
    fn a_huge_array_is_read_up_to_the_cap_and_the_rest_refused_in_one_reason() {
        let reader = DetectionReader::new(None, 0.0);
        let many = vec![det("cup", 0.5, (5.0, 5.0), (2.0, 2.0)); 100_000];
        let read = reader.read(&array(many));
        assert_eq!(read.boxes.len(), MAX_DETECTIONS);
        assert_eq!(
            read.refused,
            [format!(
                "{} detections past the {MAX_DETECTIONS} read",
                100_000 - MAX_DETECTIONS
            )]
        );
    }

    #[test]
    fn boxes_are_cut_to_the_image_and_one_off_it_is_none() {
        let b = |edges_px| BoxDetection {
            category: "cup".into(),
            score: 0.5,
            edges_px,
        };
        assert_eq!(
            b([-10.5, 5.2, 30.1, 500.0]).on_image(640, 480),
            Some(PixelBox {
                u_min: 0,
                v_min: 5,
                u_max: 31,
                v_max: 480
            })
        );
        assert_eq!(b([700.0, 5.0, 800.0, 10.0]).on_image(640, 480), None);
        assert_eq!(b([-50.0, -50.0, -1.0, -1.0]).on_image(640, 480), None);
    }

    #[test]
    fn a_config_out_of_range_is_named() {
        assert!(DetectorConfig::default().validate().is_ok());
        for (c, want) in [
            (
                DetectorConfig {
                    min_score: 1.5,
                    ..DetectorConfig::default()
                },
                "min_score",
            ),
            (
                DetectorConfig {
                    wait_s: f64::NAN,
                    ..DetectorConfig::default()
                },
                "wait_s",
            ),
            (
                DetectorConfig {
                    topic: "no spaces".into(),
                    ..DetectorConfig::default()
                },
                "topic",
            ),
        ] {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
    }
}
