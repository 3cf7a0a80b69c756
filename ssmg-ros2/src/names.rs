//! ROS 2 names as the ROS 2 naming rules (REP 144 and the `rcl` name validation)
//! allow them, checked in configurations before any endpoint is made.
//!
//! A topic name is absolute or relative: tokens of letters, digits and underscores
//! separated by single slashes, a token not starting with a digit, no trailing slash,
//! no double underscore, at most [`MAX_NAME_LEN`] characters (DDS adds `rt/` to it and
//! implementations cap the whole at 256). A TF frame id is a non-empty string without
//! whitespace or control characters, at most as long.

use crate::Ros2Error;

/// The longest topic or frame name.
pub const MAX_NAME_LEN: usize = 250;

/// Checks a topic name; `what` names the setting in the error.
pub fn check_topic(what: &str, name: &str) -> Result<(), Ros2Error> {
    let bad = |why: &str| {
        Err(Ros2Error::Config(format!(
            "{what} {:?} is not a ROS 2 topic name: {why}",
            shorten(name)
        )))
    };
    if name.is_empty() {
        return bad("it is empty");
    }
    if name.len() > MAX_NAME_LEN {
        return bad(&format!("longer than {MAX_NAME_LEN} characters"));
    }
    if name.ends_with('/') {
        return bad("it ends with a slash");
    }
    if name.contains("__") {
        return bad("it holds a double underscore");
    }
    let body = name.strip_prefix('/').unwrap_or(name);
    for token in body.split('/') {
        if token.is_empty() {
            return bad("it holds an empty token (two slashes)");
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return bad("a token starts with a digit");
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return bad("only letters, digits, underscores and slashes are allowed");
        }
    }
    Ok(())
}

/// Checks a TF frame id; `what` names the setting in the error.
pub fn check_frame(what: &str, name: &str) -> Result<(), Ros2Error> {
    let why = if name.trim_start_matches('/').is_empty() {
        Some("it is empty".to_owned())
    } else if name.len() > MAX_NAME_LEN {
        Some(format!("longer than {MAX_NAME_LEN} characters"))
    } else if name.chars().any(|c| c.is_whitespace() || c.is_control()) {
        Some("it holds whitespace or a control character".to_owned())
    } else {
        None
    };
    why.map_or(Ok(()), |why| {
        Err(Ros2Error::Config(format!(
            "{what} {:?} is not a frame id: {why}",
            shorten(name)
        )))
    })
}

/// A name cut for an error message.
fn shorten(name: &str) -> String {
    if name.chars().count() > 60 {
        format!("{}...", name.chars().take(60).collect::<String>())
    } else {
        name.to_owned()
    }
}

/// Checks that no output topic is also an input topic or another output: a twist
/// published on a camera's topic, or two outputs on one topic, is a mistake.
pub fn check_distinct(inputs: &[(&str, &str)], outputs: &[(&str, &str)]) -> Result<(), Ros2Error> {
    for (i, (what, topic)) in outputs.iter().enumerate() {
        if let Some((other, _)) = inputs.iter().chain(&outputs[..i]).find(|(_, t)| t == topic) {
            return Err(Ros2Error::Config(format!(
                "{what} and {other} are both {topic:?}: an output topic must differ from every other topic"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn topic_names_follow_the_ros_2_rules() {
        for good in [
            "/cmd_vel",
            "cmd_vel",
            "/camera/color/image_raw",
            "/a1/b_2",
            "/tf",
        ] {
            assert!(check_topic("t", good).is_ok(), "{good}");
        }
        for (bad, why) in [
            ("", "empty"),
            ("/cmd_vel/", "ends with a slash"),
            ("/a//b", "empty token"),
            ("/1camera", "starts with a digit"),
            ("/camera color", "only letters"),
            ("/a__b", "double underscore"),
            ("/ümlaut", "only letters"),
        ] {
            let e = check_topic("color", bad).unwrap_err().to_string();
            assert!(e.contains(why) && e.contains("color"), "{bad}: {e}");
        }
        // A 900 KB name was accepted.
        let e = check_topic("depth", &format!("/{}", "a".repeat(900_000)))
            .unwrap_err()
            .to_string();
        assert!(e.contains("longer than 250") && e.len() < 200, "{e}");
        assert!(check_frame("base_frame", "").is_err());
        assert!(check_frame("base_frame", "base link").is_err());
        assert!(check_frame("base_frame", "camera_color_optical_frame").is_ok());
    }

    #[test]
    fn an_output_on_an_input_topic_is_named() {
        let e = check_distinct(
            &[("color", "/camera/color")],
            &[("cmd_vel", "/camera/color")],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("cmd_vel and color"), "{e}");
        let e = check_distinct(&[], &[("map_topic", "/m"), ("graph_topic", "/m")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("graph_topic and map_topic"), "{e}");
        assert!(check_distinct(&[("a", "/a")], &[("b", "/b")]).is_ok());
    }

    proptest! {
        #[test]
        fn any_string_is_a_name_or_a_one_line_error(s in ".{0,80}") {
            if let Err(e) = check_topic("t", &s) {
                prop_assert_eq!(e.to_string().lines().count(), 1);
            }
            if let Err(e) = check_frame("f", &s) {
                prop_assert_eq!(e.to_string().lines().count(), 1);
            }
        }
    }
}
