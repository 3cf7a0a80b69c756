//! Perception from a vision-language model: a caption of a view, the relevance of a
//! view to a goal, and open-vocabulary boxes, asked of any [`ChatModel`] (an
//! OpenAI-compatible server through [`crate::OpenAiClient`]).
//!
//! Images go in as PNG bytes and answers come back as plain data, so that this crate
//! stays free of the map's types; `ssmg-policy` adapts them to the map's perception
//! seams. Answers are read strictly: a relevance must be a number from 0 to 1 (`7` and
//! `"high"` are errors, not clamped), and each box that does not parse, or lies outside
//! the image, is refused with its reason while the others are kept.
//!
//! Boxes come back in the convention of the model, which [`BoxFormat`] names: absolute
//! pixels `[x1, y1, x2, y2]` (Qwen2.5-VL's `bbox_2d`), the same normalised to 0..1000
//! (Qwen2-VL), or `[ymin, xmin, ymax, xmax]` normalised to 0..1000 (Gemini's `box_2d`).

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::{ChatModel, ChatRequest, Message, ParseError, Part, Role, VlmError};

/// How a model writes a box.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum BoxFormat {
    /// `[x1, y1, x2, y2]` in the image's pixels (Qwen2.5-VL).
    #[default]
    PixelsXyxy,
    /// `[x1, y1, x2, y2]` scaled to 0..1000 across the image (Qwen2-VL).
    Norm1000Xyxy,
    /// `[ymin, xmin, ymax, xmax]` scaled to 0..1000 (Gemini).
    Norm1000Yxyx,
}

impl BoxFormat {
    /// The box's left, top, right and bottom edges in pixels of a `width` x `height`
    /// image, from the four numbers as the model wrote them.
    pub fn to_pixels(self, v: [f64; 4], width: u32, height: u32) -> [f64; 4] {
        let (w, h) = (f64::from(width), f64::from(height));
        match self {
            Self::PixelsXyxy => v,
            Self::Norm1000Xyxy => [
                v[0] * w / 1000.0,
                v[1] * h / 1000.0,
                v[2] * w / 1000.0,
                v[3] * h / 1000.0,
            ],
            Self::Norm1000Yxyx => [
                v[1] * w / 1000.0,
                v[0] * h / 1000.0,
                v[3] * w / 1000.0,
                v[2] * h / 1000.0,
            ],
        }
    }

    fn example(self) -> &'static str {
        match self {
            Self::PixelsXyxy => {
                "{\"bbox_2d\": [x1, y1, x2, y2], \"label\": \"chair\"} with x and y in pixels"
            }
            Self::Norm1000Xyxy => {
                "{\"bbox_2d\": [x1, y1, x2, y2], \"label\": \"chair\"} with x and y from 0 to 1000 across the image"
            }
            Self::Norm1000Yxyx => {
                "{\"box_2d\": [ymin, xmin, ymax, xmax], \"label\": \"chair\"} with values from 0 to 1000 across the image"
            }
        }
    }
}

/// A box a model found: its label and edges in pixels, inside the image.
#[derive(Debug, Clone, PartialEq)]
pub struct VlmBox {
    /// The category, as the model named it (one of those asked for).
    pub label: String,
    /// The model's confidence when it gave one, else 1.
    pub score: f32,
    /// Left, top, right and bottom edges, pixels (`left < right`, `top < bottom`).
    pub edges_px: [f64; 4],
}

/// The boxes of one answer, and why the others were refused.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VlmBoxes {
    /// The boxes kept.
    pub boxes: Vec<VlmBox>,
    /// A reason for each box refused.
    pub refused: Vec<String>,
}

/// Most boxes read from one answer; the rest are refused with one reason.
pub const MAX_BOXES: usize = 64;

/// Reads the boxes of an answer: every JSON object in it with a `bbox_2d`, `box_2d` or
/// `bbox` of four numbers and a `label` among `categories` (case ignored), converted by
/// `format` to pixels of a `width` x `height` image. A box outside the image, of no
/// area, or not finite, and a label not asked for, are refused with a reason; a box
/// that reaches past the image's edge is cut to it. An answer with no box at all and
/// no empty list (`[]`) is an error.
pub fn parse_boxes(
    answer: &str,
    format: BoxFormat,
    width: u32,
    height: u32,
    categories: &[&str],
) -> Result<VlmBoxes, ParseError> {
    if answer.trim().is_empty() {
        return Err(ParseError::Empty);
    }
    let objects = crate::parse::objects(answer);
    let with_box: Vec<_> = objects
        .iter()
        .filter(|o| {
            ["bbox_2d", "box_2d", "bbox"]
                .iter()
                .any(|k| o.contains_key(*k))
        })
        .collect();
    if with_box.is_empty() {
        // "Nothing of those here" is an answer: an empty list, or an object saying none.
        let compact: String = answer.chars().filter(|c| !c.is_whitespace()).collect();
        if compact.contains("[]") {
            return Ok(VlmBoxes::default());
        }
        return Err(ParseError::NoJson);
    }
    let mut out = VlmBoxes::default();
    let (w, h) = (f64::from(width), f64::from(height));
    for (i, o) in with_box.iter().enumerate() {
        if i == MAX_BOXES {
            out.refused.push(format!(
                "{} boxes past the {MAX_BOXES} read",
                with_box.len() - MAX_BOXES
            ));
            break;
        }
        let raw = ["bbox_2d", "box_2d", "bbox"].iter().find_map(|k| o.get(*k));
        let Some(v) = raw.and_then(four_numbers) else {
            out.refused.push(format!("box {i}: not four numbers"));
            continue;
        };
        let Some(Value::String(label)) = o.get("label") else {
            out.refused.push(format!("box {i}: no label"));
            continue;
        };
        let label = label.trim();
        let Some(category) = categories.iter().find(|c| c.eq_ignore_ascii_case(label)) else {
            out.refused
                .push(format!("box {i}: {label:?} was not asked for"));
            continue;
        };
        let [l, t, r, b] = format.to_pixels(v, width, height);
        if ![l, t, r, b].iter().all(|x| x.is_finite()) {
            out.refused.push(format!("box {i}: not finite"));
            continue;
        }
        let (l, r) = (l.min(r), l.max(r));
        let (t, b) = (t.min(b), t.max(b));
        if r <= 0.0 || b <= 0.0 || l >= w || t >= h {
            out.refused.push(format!(
                "box {i}: [{l:.0}, {t:.0}, {r:.0}, {b:.0}] is outside the {width} x {height} image"
            ));
            continue;
        }
        let edges_px = [l.max(0.0), t.max(0.0), r.min(w), b.min(h)];
        if edges_px[2] - edges_px[0] < 1.0 || edges_px[3] - edges_px[1] < 1.0 {
            out.refused
                .push(format!("box {i}: less than a pixel wide or high"));
            continue;
        }
        let score = match crate::parse::number_of(o.get("score").or_else(|| o.get("confidence"))) {
            Some(s) if (0.0..=1.0).contains(&s) => s as f32,
            Some(s) => {
                out.refused
                    .push(format!("box {i}: score {s} is not between 0 and 1"));
                continue;
            }
            None => 1.0,
        };
        out.boxes.push(VlmBox {
            label: (*category).to_owned(),
            score,
            edges_px,
        });
    }
    Ok(out)
}

fn four_numbers(v: &Value) -> Option<[f64; 4]> {
    let a = v.as_array()?;
    if a.len() != 4 {
        return None;
    }
    let mut out = [0.0; 4];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64()?;
    }
    Some(out)
}

/// Reads a relevance: `{"relevance": x}` (the last such object) or an answer that is
/// only a number, `x` from 0 to 1. Anything else is an error: a word (`"high"`), a
/// number out of range (`7`), no answer.
pub fn parse_relevance(answer: &str) -> Result<f32, ParseError> {
    let bad = ParseError::Field {
        field: "relevance",
        expected: "a number from 0 to 1",
    };
    let t = answer.trim();
    if t.is_empty() {
        return Err(ParseError::Empty);
    }
    let v = if let Ok(v) = t.parse::<f64>() {
        v
    } else {
        let objects = crate::parse::objects(answer);
        let o = objects
            .iter()
            .rev()
            .find(|o| o.contains_key("relevance"))
            .ok_or(ParseError::NoJson)?;
        o.get("relevance")
            .and_then(Value::as_f64)
            .ok_or(bad.clone())?
    };
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(v as f32)
    } else {
        Err(bad)
    }
}

/// Longest caption kept, characters.
pub const MAX_CAPTION_CHARS: usize = 300;

/// Reads a caption: the answer's first non-empty line, without quotes or a `Caption:`
/// lead, at most [`MAX_CAPTION_CHARS`] characters.
pub fn parse_caption(answer: &str) -> Result<String, ParseError> {
    let line = answer
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .ok_or(ParseError::Empty)?;
    let line = line
        .strip_prefix("Caption:")
        .or_else(|| line.strip_prefix("caption:"))
        .unwrap_or(line)
        .trim()
        .trim_matches(['"', '\'', '`']);
    if line.is_empty() {
        return Err(ParseError::Empty);
    }
    Ok(line.chars().take(MAX_CAPTION_CHARS).collect())
}

/// Settings of [`VlmPerception`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// How the model writes boxes.
    pub box_format: BoxFormat,
    /// Longest answer, tokens.
    pub max_tokens: u32,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        Self {
            box_format: BoxFormat::PixelsXyxy,
            max_tokens: 512,
        }
    }
}

/// What a [`VlmPerception`] has asked and how it went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PerceptionLedger {
    /// Questions asked.
    pub calls: u64,
    /// Questions whose answer could not be read, or that failed.
    pub failed: u64,
    /// Boxes refused.
    pub refused_boxes: u64,
}

/// Captions, relevance and boxes from a chat model. One image a question.
///
/// ```
/// use ssmg_vlm::testing::ScriptedModel;
/// use ssmg_vlm::perceive::{PerceptionConfig, VlmPerception};
/// let model = ScriptedModel::new([
///     Ok("{\"relevance\": 0.8}".to_string()),
///     Ok("```json\n[{\"bbox_2d\": [10, 20, 110, 220], \"label\": \"chair\"}]\n```".to_string()),
/// ]);
/// let mut p = VlmPerception::new(model, PerceptionConfig::default());
/// assert_eq!(p.relevance(b"png", "chair")?, 0.8);
/// let found = p.detect(b"png", 640, 480, &["chair"])?;
/// assert_eq!(found.boxes[0].edges_px, [10.0, 20.0, 110.0, 220.0]);
/// # Ok::<(), ssmg_vlm::VlmError>(())
/// ```
#[derive(Debug)]
pub struct VlmPerception<M> {
    model: M,
    config: PerceptionConfig,
    ledger: PerceptionLedger,
}

const PERCEIVE_SYSTEM: &str =
    "You are the eyes of a mobile robot indoors. Answer exactly in the format asked for.";

impl<M: ChatModel> VlmPerception<M> {
    /// Perception asking `model`.
    pub const fn new(model: M, config: PerceptionConfig) -> Self {
        Self {
            model,
            config,
            ledger: PerceptionLedger {
                calls: 0,
                failed: 0,
                refused_boxes: 0,
            },
        }
    }

    /// The settings.
    pub const fn config(&self) -> &PerceptionConfig {
        &self.config
    }

    /// What was asked so far.
    pub const fn ledger(&self) -> &PerceptionLedger {
        &self.ledger
    }

    fn ask(&mut self, text: String, png: &[u8]) -> Result<String, VlmError> {
        let request = ChatRequest {
            messages: vec![
                Message::text(Role::System, PERCEIVE_SYSTEM),
                Message {
                    role: Role::User,
                    parts: vec![Part::Text(text), Part::ImagePng(png.to_vec())],
                },
            ],
            max_tokens: self.config.max_tokens,
            temperature: 0.0,
        };
        self.ledger.calls += 1;
        match self.model.complete(&request) {
            Ok(r) => Ok(r.text),
            Err(e) => {
                self.ledger.failed += 1;
                Err(e)
            }
        }
    }

    fn read<T>(&mut self, parsed: Result<T, ParseError>) -> Result<T, VlmError> {
        parsed.map_err(|e| {
            self.ledger.failed += 1;
            VlmError::Parse(e)
        })
    }

    /// A one-sentence caption of the picture (a view, or a crop of one).
    pub fn caption(&mut self, png: &[u8]) -> Result<String, VlmError> {
        let answer = self.ask(
            "Describe what is in this picture in one short sentence: the main object, its colour and what is around it.".into(),
            png,
        )?;
        self.read(parse_caption(&answer))
    }

    /// How likely it is that `target` is in or beyond the view, from 0 to 1.
    pub fn relevance(&mut self, png: &[u8], target: &str) -> Result<f32, VlmError> {
        let mut t = String::new();
        let _ = write!(
            t,
            "The robot is looking for: {target}. How likely is it that the {target} is in this view or reached through it? \
Answer with only {{\"relevance\": x}}, x a number from 0 (surely not) to 1 (it is in view)."
        );
        let answer = self.ask(t, png)?;
        self.read(parse_relevance(&answer))
    }

    /// The boxes of `categories` in the `width` x `height` picture.
    pub fn detect(
        &mut self,
        png: &[u8],
        width: u32,
        height: u32,
        categories: &[&str],
    ) -> Result<VlmBoxes, VlmError> {
        if categories.is_empty() {
            return Ok(VlmBoxes::default());
        }
        let format = self.config.box_format;
        let mut t = String::new();
        let _ = write!(
            t,
            "Find every {} in this {width} x {height} picture. Answer with only a JSON list of objects, one per instance: {}. \
Answer [] if there is none.",
            categories.join(", every "),
            format.example()
        );
        let answer = self.ask(t, png)?;
        let found = self.read(parse_boxes(&answer, format, width, height, categories))?;
        self.ledger.refused_boxes += found.refused.len() as u64;
        Ok(found)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_box_conventions_give_the_same_pixels() {
        let (w, h) = (640, 480);
        let want = [64.0, 48.0, 320.0, 240.0];
        for (answer, format) in [
            (
                "[{\"bbox_2d\": [64, 48, 320, 240], \"label\": \"chair\"}]",
                BoxFormat::PixelsXyxy,
            ),
            (
                "[{\"bbox_2d\": [100, 100, 500, 500], \"label\": \"chair\"}]",
                BoxFormat::Norm1000Xyxy,
            ),
            (
                "[{\"box_2d\": [100, 100, 500, 500], \"label\": \"Chair\"}]",
                BoxFormat::Norm1000Yxyx,
            ),
        ] {
            let got = parse_boxes(answer, format, w, h, &["chair"]).unwrap();
            assert_eq!(got.refused, Vec::<String>::new(), "{format:?}");
            let e = got.boxes[0].edges_px;
            assert!(
                e.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9),
                "{format:?}: {e:?}"
            );
            assert_eq!(got.boxes[0].label, "chair");
        }
        // Gemini's order matters: a tall box stays tall.
        let tall = parse_boxes(
            "[{\"box_2d\": [0, 400, 1000, 600], \"label\": \"door\"}]",
            BoxFormat::Norm1000Yxyx,
            w,
            h,
            &["door"],
        )
        .unwrap();
        let e = tall.boxes[0].edges_px;
        assert!(
            (e[2] - e[0] - 128.0).abs() < 1e-9 && (e[3] - e[1] - 480.0).abs() < 1e-9,
            "{e:?}"
        );
    }

    #[test]
    fn bad_boxes_are_refused_one_by_one_and_good_ones_kept() {
        let answer = "Here you go:\n```json\n[\n\
            {\"bbox_2d\": [10, 10, 50, 50], \"label\": \"cup\", \"score\": 0.9},\n\
            {\"bbox_2d\": [700, 10, 800, 50], \"label\": \"cup\"},\n\
            {\"bbox_2d\": [10, 10, 50], \"label\": \"cup\"},\n\
            {\"bbox_2d\": [10, 10, 50, 50], \"label\": \"sofa\"},\n\
            {\"bbox_2d\": [10, 10, 10, 50], \"label\": \"cup\"},\n\
            {\"bbox_2d\": [10, 10, 50, 50]},\n\
            {\"bbox_2d\": [10, 10, 50, 50], \"label\": \"cup\", \"score\": 7},\n\
            {\"bbox_2d\": [-20, 400, 30, 900], \"label\": \"cup\"},\n\
            ]\n```";
        let got = parse_boxes(answer, BoxFormat::PixelsXyxy, 640, 480, &["cup"]).unwrap();
        assert_eq!(got.boxes.len(), 2, "{got:?}");
        assert!((got.boxes[0].score - 0.9).abs() < 1e-6);
        // Cut to the image.
        let e = got.boxes[1].edges_px;
        assert!(
            e.iter()
                .zip([0.0, 400.0, 30.0, 480.0])
                .all(|(a, b)| (a - b).abs() < 1e-9),
            "{e:?}"
        );
        let why = got.refused.join("; ");
        for reason in [
            "outside the 640 x 480 image",
            "not four numbers",
            "\"sofa\" was not asked for",
            "less than a pixel",
            "no label",
            "score 7",
        ] {
            assert!(why.contains(reason), "{reason}: {why}");
        }
        assert_eq!(got.refused.len(), 6);
    }

    #[test]
    fn no_boxes_is_an_answer_and_garbage_is_an_error() {
        assert_eq!(
            parse_boxes("[]", BoxFormat::PixelsXyxy, 64, 48, &["cup"]).unwrap(),
            VlmBoxes::default()
        );
        assert_eq!(
            parse_boxes("None here: [ ]", BoxFormat::PixelsXyxy, 64, 48, &["cup"]).unwrap(),
            VlmBoxes::default()
        );
        for bad in ["", "I see a cup on the left.", "{\"cup\": true}"] {
            assert!(
                parse_boxes(bad, BoxFormat::PixelsXyxy, 64, 48, &["cup"]).is_err(),
                "{bad:?}"
            );
        }
        let many: String = format!(
            "[{}]",
            vec!["{\"bbox_2d\": [1, 1, 5, 5], \"label\": \"cup\"}"; 100].join(",")
        );
        let got = parse_boxes(&many, BoxFormat::PixelsXyxy, 64, 48, &["cup"]).unwrap();
        assert_eq!(got.boxes.len(), MAX_BOXES);
        assert_eq!(
            got.refused,
            [format!(
                "{} boxes past the {MAX_BOXES} read",
                100 - MAX_BOXES
            )]
        );
    }

    #[test]
    fn a_relevance_is_a_number_from_0_to_1_and_nothing_else() {
        assert_eq!(parse_relevance("{\"relevance\": 0.25}"), Ok(0.25));
        assert_eq!(parse_relevance("0.5"), Ok(0.5));
        assert_eq!(
            parse_relevance("I think so.\n```json\n{\"relevance\": 1}\n```"),
            Ok(1.0)
        );
        for bad in [
            "",
            "high",
            "{\"relevance\": 7}",
            "{\"relevance\": \"high\"}",
            "{\"relevance\": -0.1}",
            "NaN",
            "inf",
            "{\"score\": 0.4}",
        ] {
            assert!(parse_relevance(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_caption_is_the_first_line_without_its_dressing() {
        assert_eq!(
            parse_caption("\n  Caption: \"a red chair by a desk\"\nmore").unwrap(),
            "a red chair by a desk"
        );
        assert!(parse_caption("   \n ").is_err());
        assert!(parse_caption("\"\"").is_err());
        assert_eq!(
            parse_caption(&"x".repeat(1000)).unwrap().len(),
            MAX_CAPTION_CHARS
        );
    }
}
