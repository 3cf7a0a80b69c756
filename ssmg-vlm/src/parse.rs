//! Reading model answers: the JSON object is found inside prose or code fences, with
//! trailing commas, numbers written as strings and booleans written as words
//! tolerated. Out-of-range values are clamped and flagged; ids the prompt did not
//! contain are rejected.

use serde_json::Value;

use crate::ParseError;

/// A node belief as read from an answer.
#[derive(Debug, Clone, PartialEq)]
pub struct ParsedBelief {
    /// Belief that the goal is at the node, 0 to 10.
    pub belief: f64,
    /// The model's one-sentence reason (may be empty).
    pub reason: String,
    /// Objects the model cited.
    pub object_ids: Vec<u64>,
    /// Whether the belief was outside 0 to 10 and clamped.
    pub clamped: bool,
}

/// A verification as read from an answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParsedVerification {
    /// Whether the candidate is the goal.
    pub is_target: bool,
    /// Confidence, 0 to 1.
    pub confidence: f64,
    /// Whether the confidence was outside 0 to 1 and clamped.
    pub clamped: bool,
}

/// Reads `{"belief": .., "reason": .., "object_ids": [..]}`; `known_ids` are the object
/// ids the prompt contained.
pub fn parse_belief(answer: &str, known_ids: &[u64]) -> Result<ParsedBelief, ParseError> {
    belief_in(&find_object(answer, "belief")?, known_ids)
}

/// Reads a batch answer `{"beliefs": [{"node": id, "belief": .., "reason": ..,
/// "object_ids": [..]}, ..]}`. `nodes` are the nodes the prompt asked about, each with
/// the object ids it showed for that node. The readable entries come back in the
/// order of `nodes`; an entry for a node not asked about, a second entry for a node,
/// and an entry that would fail [`parse_belief`] are left out, so the caller can ask
/// again for what is missing. An answer without the list is an error.
pub fn parse_beliefs(
    answer: &str,
    nodes: &[(u64, Vec<u64>)],
) -> Result<Vec<(u64, ParsedBelief)>, ParseError> {
    entries(answer, "beliefs", "node", nodes, belief_in)
}

/// Reads a floor answer `{"beliefs": [{"floor": index, "belief": .., "reason": ..,
/// "object_ids": [..]}, ..]}`, as [`parse_beliefs`] reads nodes: `floors` are the
/// floors asked about, each with the object ids its digest showed.
pub fn parse_floor_beliefs(
    answer: &str,
    floors: &[(u64, Vec<u64>)],
) -> Result<Vec<(u64, ParsedBelief)>, ParseError> {
    entries(answer, "beliefs", "floor", floors, belief_in)
}

/// An id: a whole, non-negative number below 1e15 (exact in an f64).
fn whole(v: f64) -> Option<u64> {
    (v >= 0.0 && v.fract() == 0.0 && v < 1e15).then_some(v as u64)
}

fn belief_in(
    obj: &serde_json::Map<String, Value>,
    known_ids: &[u64],
) -> Result<ParsedBelief, ParseError> {
    let raw = number(obj.get("belief")).ok_or(ParseError::Field {
        field: "belief",
        expected: "a number",
    })?;
    let belief = raw.clamp(0.0, 10.0);
    let reason = match obj.get("reason") {
        Some(Value::String(s)) => s.clone(),
        Some(v) if !v.is_null() => v.to_string(),
        _ => String::new(),
    };
    let mut object_ids = Vec::new();
    match obj.get("object_ids") {
        None | Some(Value::Null) => {}
        Some(Value::Array(items)) => {
            for it in items {
                let id = number(Some(it)).and_then(whole).ok_or(ParseError::Field {
                    field: "object_ids",
                    expected: "a list of object ids",
                })?;
                if !known_ids.contains(&id) {
                    return Err(ParseError::UnknownId(id));
                }
                object_ids.push(id);
            }
        }
        Some(_) => {
            return Err(ParseError::Field {
                field: "object_ids",
                expected: "a list of object ids",
            });
        }
    }
    Ok(ParsedBelief {
        belief,
        reason,
        object_ids,
        clamped: !(0.0..=10.0).contains(&raw),
    })
}

/// Reads `{"is_target": bool, "confidence": 0..1}`.
pub fn parse_verification(answer: &str) -> Result<ParsedVerification, ParseError> {
    verification_in(&find_object(answer, "is_target")?)
}

/// Reads a batch answer `{"verdicts": [{"object": id, "is_target": .., "confidence":
/// ..}, ..]}` about the candidate objects `ids`, as [`parse_beliefs`] reads beliefs:
/// readable entries for asked objects, first entry only, in the order of `ids`.
pub fn parse_verifications(
    answer: &str,
    ids: &[u64],
) -> Result<Vec<(u64, ParsedVerification)>, ParseError> {
    let asked: Vec<(u64, Vec<u64>)> = ids.iter().map(|&i| (i, Vec::new())).collect();
    entries(answer, "verdicts", "object", &asked, |e, _| {
        verification_in(e)
    })
}

/// The readable entries of the list `list` whose `id_key` is one of `asked` (with
/// what each may cite), first entry per id, in the order of `asked`.
fn entries<T>(
    answer: &str,
    list: &'static str,
    id_key: &str,
    asked: &[(u64, Vec<u64>)],
    read_entry: impl Fn(&serde_json::Map<String, Value>, &[u64]) -> Result<T, ParseError>,
) -> Result<Vec<(u64, T)>, ParseError> {
    let obj = find_object(answer, list)?;
    let Some(Value::Array(items)) = obj.get(list) else {
        return Err(ParseError::Field {
            field: list,
            expected: "a list of entries",
        });
    };
    let mut read: Vec<(u64, T)> = Vec::new();
    for item in items {
        let Value::Object(item) = item else {
            continue;
        };
        let Some(id) = number(item.get(id_key)).and_then(whole) else {
            continue;
        };
        let Some((_, known)) = asked.iter().find(|(n, _)| *n == id) else {
            continue;
        };
        if read.iter().any(|(n, _)| *n == id) {
            continue;
        }
        if let Ok(v) = read_entry(item, known) {
            read.push((id, v));
        }
    }
    read.sort_by_key(|(id, _)| asked.iter().position(|(n, _)| n == id));
    Ok(read)
}

fn verification_in(obj: &serde_json::Map<String, Value>) -> Result<ParsedVerification, ParseError> {
    let is_target = boolean(obj.get("is_target")).ok_or(ParseError::Field {
        field: "is_target",
        expected: "true or false",
    })?;
    let raw = number(obj.get("confidence")).ok_or(ParseError::Field {
        field: "confidence",
        expected: "a number",
    })?;
    let confidence = raw.clamp(0.0, 1.0);
    Ok(ParsedVerification {
        is_target,
        confidence,
        clamped: !(0.0..=1.0).contains(&raw),
    })
}

/// The last JSON object in the text that has `key` (answers reason first and answer
/// last); if none has it, the last object at all, so the error names the missing field.
fn find_object(answer: &str, key: &str) -> Result<serde_json::Map<String, Value>, ParseError> {
    if answer.trim().is_empty() {
        return Err(ParseError::Empty);
    }
    let mut objects: Vec<serde_json::Map<String, Value>> = spans(answer)
        .into_iter()
        .filter_map(parse_lenient)
        .collect();
    if let Some(pos) = objects.iter().rposition(|o| o.contains_key(key)) {
        return Ok(objects.swap_remove(pos));
    }
    objects.pop().ok_or(ParseError::NoJson)
}

/// Every JSON object in the text, in order, read leniently (within prose and code
/// fences, trailing commas and typographic quotes tolerated).
pub(crate) fn objects(answer: &str) -> Vec<serde_json::Map<String, Value>> {
    spans(answer)
        .into_iter()
        .filter_map(parse_lenient)
        .collect()
}

/// A number, also when written as a string (as [`number`]).
pub(crate) fn number_of(v: Option<&Value>) -> Option<f64> {
    number(v)
}

/// Balanced `{ ... }` spans, outermost only, skipping braces inside strings.
fn spans(text: &str) -> Vec<&str> {
    let bytes = text.as_bytes();
    let mut out = Vec::new();
    let (mut depth, mut start, mut in_str, mut esc) = (0usize, 0usize, false, false);
    for (i, &b) in bytes.iter().enumerate() {
        if in_str {
            match (esc, b) {
                (true, _) => esc = false,
                (false, b'\\') => esc = true,
                (false, b'"') => in_str = false,
                _ => {}
            }
            continue;
        }
        match b {
            b'"' if depth > 0 => in_str = true,
            b'{' => {
                if depth == 0 {
                    start = i;
                }
                depth += 1;
            }
            b'}' if depth > 0 => {
                depth -= 1;
                if depth == 0 {
                    out.push(&text[start..=i]);
                }
            }
            _ => {}
        }
    }
    out
}

fn parse_lenient(span: &str) -> Option<serde_json::Map<String, Value>> {
    let parsed = serde_json::from_str::<Value>(span)
        .ok()
        .or_else(|| serde_json::from_str::<Value>(&repair(span)).ok())?;
    match parsed {
        Value::Object(m) => Some(m),
        _ => None,
    }
}

/// Removes trailing commas before `}` or `]` and turns typographic quotes into plain
/// ones, outside strings.
fn repair(span: &str) -> String {
    let s = span.replace(['\u{201c}', '\u{201d}'], "\"");
    let chars: Vec<char> = s.chars().collect();
    let mut out = String::with_capacity(s.len());
    let (mut in_str, mut esc) = (false, false);
    for (i, &c) in chars.iter().enumerate() {
        if in_str {
            out.push(c);
            match (esc, c) {
                (true, _) => esc = false,
                (false, '\\') => esc = true,
                (false, '"') => in_str = false,
                _ => {}
            }
            continue;
        }
        if c == '"' {
            in_str = true;
        }
        if c == ',' {
            let next = chars[i + 1..].iter().find(|c| !c.is_whitespace());
            if matches!(next, Some('}' | ']')) {
                continue;
            }
        }
        out.push(c);
    }
    out
}

/// A number, also when written as a string (`"7"`, `"7.5/10"`, `" 8 "`).
fn number(v: Option<&Value>) -> Option<f64> {
    match v? {
        Value::Number(n) => n.as_f64().filter(|x| x.is_finite()),
        Value::String(s) => {
            let t = s.trim();
            let end = t
                .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+'))
                .unwrap_or(t.len());
            t[..end].parse::<f64>().ok().filter(|x| x.is_finite())
        }
        _ => None,
    }
}

fn boolean(v: Option<&Value>) -> Option<bool> {
    match v? {
        Value::Bool(b) => Some(*b),
        Value::String(s) => match s.trim().to_ascii_lowercase().as_str() {
            "true" | "yes" | "1" => Some(true),
            "false" | "no" | "0" => Some(false),
            _ => None,
        },
        Value::Number(n) => n.as_f64().map(|x| x != 0.0),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_as_real_models_write_them() {
        let prose = "The room has a shower and a towel rail, so a towel is likely.\n```json\n{\"belief\": 8, \"reason\": \"bathroom\", \"object_ids\": [3],}\n```";
        let b = parse_belief(prose, &[3, 4]).unwrap();
        assert_eq!(
            (b.belief, b.object_ids.clone(), b.clamped),
            (8.0, vec![3], false)
        );
        let s = parse_belief(r#"Answer: {"belief": "7.5/10", "reason": "kitchen"}"#, &[]).unwrap();
        assert!((s.belief - 7.5).abs() < 1e-12);
        let c = parse_belief(r#"{"belief": 14, "reason": "sure"}"#, &[]).unwrap();
        assert_eq!((c.belief, c.clamped), (10.0, true));
        // The last object with the field wins: models sometimes echo the format first.
        let two = r#"Format: {"belief": <0-10>} ... my answer: {"belief": 2, "reason": "garage"}"#;
        assert!((parse_belief(two, &[]).unwrap().belief - 2.0).abs() < 1e-12);
        let v = parse_verification("Yes, it is. {\"is_target\": \"yes\", \"confidence\": \"0.9\"}")
            .unwrap();
        assert!(v.is_target && (v.confidence - 0.9).abs() < 1e-12);
    }

    #[test]
    fn unreadable_answers_are_typed_errors() {
        assert_eq!(parse_belief("", &[]), Err(ParseError::Empty));
        assert_eq!(
            parse_belief("I think it is likely here.", &[]),
            Err(ParseError::NoJson)
        );
        assert_eq!(
            parse_belief(r#"{"belief": 7, "reas"#, &[]),
            Err(ParseError::NoJson)
        );
        assert!(matches!(
            parse_belief(r#"{"score": 7}"#, &[]),
            Err(ParseError::Field {
                field: "belief",
                ..
            })
        ));
        assert_eq!(
            parse_belief(r#"{"belief": 7, "object_ids": [99]}"#, &[1, 2]),
            Err(ParseError::UnknownId(99))
        );
        assert!(matches!(
            parse_belief(r#"{"belief": "high"}"#, &[]),
            Err(ParseError::Field { .. })
        ));
        assert!(matches!(
            parse_verification(r#"{"is_target": "maybe", "confidence": 1}"#),
            Err(ParseError::Field { .. })
        ));
    }
}
