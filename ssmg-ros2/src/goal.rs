//! Goals from the goal topic: a JSON string a user or a mission planner publishes.

use ssmg_map::RgbImage;
use ssmg_policy::NavGoal;
use ssmg_vlm::Goal;

use crate::Ros2Error;

/// Longest goal message read, bytes.
const MAX_GOAL_BYTES: usize = 64 << 10;

/// A goal from its JSON: `{"kind": "object", "category": "chair"}`, `{"kind":
/// "description", "category": ..., "text": ...}` or `{"kind": "image", "category": ...}`
/// with `picture`, the last image on the goal image topic.
///
/// # Errors
/// [`Ros2Error::Goal`] saying what is wrong with the message.
pub fn parse_goal(json: &str, picture: Option<&RgbImage>) -> Result<NavGoal, Ros2Error> {
    parse(json, picture).map_err(Ros2Error::Goal)
}

fn parse(json: &str, picture: Option<&RgbImage>) -> Result<NavGoal, String> {
    if json.len() > MAX_GOAL_BYTES {
        return Err(format!("{} bytes, more than {MAX_GOAL_BYTES}", json.len()));
    }
    let v: serde_json::Value = serde_json::from_str(json).map_err(|e| format!("not JSON: {e}"))?;
    let field = |name: &str| {
        v.get(name)
            .and_then(serde_json::Value::as_str)
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .ok_or_else(|| format!("no \"{name}\" string in {v}"))
    };
    let category = field("category")?.to_owned();
    let goal = match field("kind")? {
        "object" => Goal::Object {
            category: category.clone(),
        },
        "description" => Goal::Description {
            text: field("text")?.to_owned(),
        },
        "image" => {
            let picture = picture.ok_or("an image goal, but no picture on the goal image topic")?;
            Goal::Image {
                png: ssmg_graph::rgb_png(picture).map_err(|e| e.to_string())?,
                caption: v
                    .get("caption")
                    .and_then(serde_json::Value::as_str)
                    .map(str::to_owned),
            }
        }
        other => {
            return Err(format!(
                "kind {other:?} is not object, description or image"
            ));
        }
    };
    Ok(NavGoal { goal, category })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goals_parse_and_bad_ones_say_why() {
        let g = parse_goal(r#"{"kind": "object", "category": "chair"}"#, None).unwrap();
        assert_eq!(g, NavGoal::object("chair"));
        let g = parse_goal(
            r#"{"kind": "description", "category": "bed", "text": "the bed by the window"}"#,
            None,
        )
        .unwrap();
        assert_eq!(
            g.goal,
            Goal::Description {
                text: "the bed by the window".into()
            }
        );
        let picture = RgbImage::new(4, 3, vec![7; 36]).unwrap();
        let g = parse_goal(r#"{"kind": "image", "category": "sofa"}"#, Some(&picture)).unwrap();
        assert!(matches!(g.goal, Goal::Image { ref png, .. } if png.starts_with(b"\x89PNG")));
        for (bad, why) in [
            ("chair", "not JSON"),
            (r#"{"kind": "object"}"#, "category"),
            (r#"{"kind": "object", "category": "  "}"#, "category"),
            (r#"{"kind": "smell", "category": "bread"}"#, "not object"),
            (r#"{"kind": "description", "category": "bed"}"#, "text"),
            (r#"{"kind": "image", "category": "sofa"}"#, "no picture"),
            ("[1, 2]", "category"),
        ] {
            let e = parse_goal(bad, None).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
        assert!(
            parse_goal(&" ".repeat(70_000), None)
                .unwrap_err()
                .to_string()
                .contains("bytes")
        );
    }
}
