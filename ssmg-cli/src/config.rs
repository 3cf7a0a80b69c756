//! The configuration file every door reads (`--config FILE`): the node's keys, its
//! `navigator` section and its `questions` section; and `ssmg config`, which prints the
//! whole default file with each key's documentation.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use serde_json::Value;
use ssmg_ros2::node::NodeConfig;

use crate::args::ConfigArgs;

/// A configuration file as read: the checked configuration, and the document it came
/// from (to tell a key the file sets from one it left to its default).
pub struct Loaded {
    /// Defaults, then the file.
    pub config: NodeConfig,
    document: Value,
}

impl Loaded {
    /// The defaults, no file.
    pub fn defaults() -> Self {
        Self {
            config: NodeConfig::default(),
            document: Value::Object(serde_json::Map::new()),
        }
    }

    /// Whether the file sets a key (`navigator.step_budget`).
    pub fn sets(&self, dotted: &str) -> bool {
        let mut at = &self.document;
        for part in dotted.split('.') {
            match at.get(part) {
                Some(v) => at = v,
                None => return false,
            }
        }
        true
    }
}

/// Reads `path` (or the defaults when none): YAML, every key known and well-typed, an
/// error naming the first that is not (`navigator.value_tau: invalid type: ...`). The
/// ranges are checked once the flags are in (a flag may supply what the file leaves
/// out, such as a model server): [`check_navigator`], the node's own check.
pub fn load(path: Option<&Path>) -> Result<Loaded> {
    let Some(path) = path else {
        return Ok(Loaded::defaults());
    };
    let text = ssmg_map::read_text_capped(path, 1 << 20)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let document: Value = if text.trim().is_empty() {
        Value::Object(serde_json::Map::new())
    } else {
        serde_saphyr::from_str(&text)
            .with_context(|| format!("{}: not YAML a configuration can be", path.display()))?
    };
    let config: NodeConfig = ssmg_policy::from_document(document.clone())
        .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), policy_message(e)))?;
    Ok(Loaded { config, document })
}

/// The navigator's ranges, as the file and the flags left them; an error says
/// `navigator: ...` whichever door reads it.
pub fn check_navigator(config: &ssmg_policy::NavigatorConfig) -> Result<()> {
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("navigator: {}", policy_message(e)))
}

/// A configuration error's own words, without its kind's prefix.
fn policy_message(e: ssmg_policy::PolicyError) -> String {
    match e {
        ssmg_policy::PolicyError::InvalidConfig(m) => m,
        other => other.to_string(),
    }
}

/// `ssmg config`.
pub fn run(a: &ConfigArgs) -> Result<()> {
    if let Some(path) = &a.check {
        let loaded = load(Some(path))?;
        loaded.config.validate().map_err(|e| match e {
            ssmg_ros2::Ros2Error::Config(m) => anyhow::anyhow!("{}: {m}", path.display()),
            other => anyhow::anyhow!("{}: {other}", path.display()),
        })?;
        let text = serde_saphyr::to_string(&loaded.config)?;
        return Ok(emit!("{text}")?);
    }
    let text = if a.markdown {
        reference_page()?
    } else {
        default_yaml()?
    };
    Ok(emit!("{}", text.trim_end())?)
}

/// The default configuration as YAML, each key under its documentation.
pub fn default_yaml() -> Result<String> {
    let schema = schemars::schema_for!(NodeConfig);
    let schema = schema.as_value();
    // Through JSON text, whose keys are in the structs' field order.
    let text = serde_json::to_string(&NodeConfig::default())?;
    let value = Ordered::deserialize(&mut serde_json::Deserializer::from_str(&text))?;
    let mut out = String::from(
        "# ssmg configuration: every key with its default. A file may set any of them and\n\
         # leave out the rest; `--config FILE` reads it for ssmg demo, ssmg eval and ssmg ros2.\n",
    );
    let Ordered::Map(entries) = value else {
        bail!("the configuration is not a map");
    };
    write_map(&mut out, schema, schema, &entries, 0)?;
    Ok(out)
}

/// docs/reference/config.md: what `ssmg config --markdown` prints.
pub fn reference_page() -> Result<String> {
    Ok(format!(
        "# Configuration reference\n\n\
         One YAML file configures every door: `ssmg demo --config FILE`, `ssmg eval --config\n\
         FILE` and `ssmg ros2 --config FILE` read it, and the Python `config=` dict takes the\n\
         `navigator` section's keys. Every key is optional; a key left out takes the default\n\
         shown. An unknown or ill-typed key is one error naming it and its place\n\
         (`navigator.floor_leave_margin: invalid type: string \"high\", expected f64`).\n\
         Flags override the file. `demo` and `eval` read the `navigator` and `questions`\n\
         sections (the simulator stands in for the node's topics and models). The keys\n\
         under `navigator.experimental` are experimental: kept so that the ablations that\n\
         measured them can be run again, they do not help a robot (docs/decisions.md).\n\n\
         This page is the output of `ssmg config --markdown`; a test fails when they differ.\n\
         Regenerate it with\n\n\
         ```sh\n\
         cargo run -p ssmg --bin ssmg -- config --markdown > docs/reference/config.md\n\
         ```\n\n\
         `ssmg config --check FILE` reads a file as `--config` does and prints it whole.\n\n\
         ```yaml\n{}```\n",
        default_yaml()?
    ))
}

/// A JSON value whose maps keep their keys in order.
enum Ordered {
    Scalar(Value),
    Seq(Vec<Self>),
    Map(Vec<(String, Self)>),
}

impl<'de> Deserialize<'de> for Ordered {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Ordered;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a JSON value")
            }
            fn visit_bool<E>(self, v: bool) -> Result<Ordered, E> {
                Ok(Ordered::Scalar(Value::Bool(v)))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Ordered, E> {
                Ok(Ordered::Scalar(Value::from(v)))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Ordered, E> {
                Ok(Ordered::Scalar(Value::from(v)))
            }
            fn visit_f64<E>(self, v: f64) -> Result<Ordered, E> {
                Ok(Ordered::Scalar(Value::from(v)))
            }
            fn visit_str<E>(self, v: &str) -> Result<Ordered, E> {
                Ok(Ordered::Scalar(Value::from(v)))
            }
            fn visit_unit<E>(self) -> Result<Ordered, E> {
                Ok(Ordered::Scalar(Value::Null))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Ordered, A::Error> {
                let mut items = Vec::new();
                while let Some(v) = a.next_element()? {
                    items.push(v);
                }
                Ok(Ordered::Seq(items))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Ordered, A::Error> {
                let mut entries = Vec::new();
                while let Some((k, v)) = a.next_entry()? {
                    entries.push((k, v));
                }
                Ok(Ordered::Map(entries))
            }
        }
        d.deserialize_any(V)
    }
}

impl Ordered {
    /// The value in YAML's flow style (JSON is a subset of it).
    fn flow(&self) -> String {
        match self {
            Self::Scalar(v) => v.to_string(),
            Self::Seq(items) => format!(
                "[{}]",
                items.iter().map(Self::flow).collect::<Vec<_>>().join(", ")
            ),
            Self::Map(entries) => format!(
                "{{{}}}",
                entries
                    .iter()
                    .map(|(k, v)| format!("{k}: {}", v.flow()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
}

/// The schema `node` stands for, through `$ref`s and an `Option`'s `anyOf` with null.
fn resolve<'a>(root: &'a Value, node: &'a Value) -> &'a Value {
    if let Some(r) = node.get("$ref").and_then(Value::as_str)
        && let Some(name) = r.strip_prefix("#/$defs/")
        && let Some(target) = root.get("$defs").and_then(|d| d.get(name))
    {
        return resolve(root, target);
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(alts) = node.get(key).and_then(Value::as_array) {
            let real: Vec<&Value> = alts
                .iter()
                .filter(|a| a.get("type").and_then(Value::as_str) != Some("null"))
                .collect();
            if let [one] = real.as_slice() {
                return resolve(root, one);
            }
        }
    }
    node
}

/// A key's documentation: its own, else its type's.
fn description(root: &Value, node: &Value) -> Option<String> {
    node.get("description")
        .or_else(|| resolve(root, node).get("description"))
        .and_then(Value::as_str)
        .map(str::to_owned)
}

/// The values an enumeration takes, with what each means, if `node` is one.
fn choices(root: &Value, node: &Value) -> Vec<String> {
    let node = resolve(root, node);
    let mut out = Vec::new();
    for key in ["oneOf", "anyOf"] {
        for alt in node
            .get(key)
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let values = alt
                .get("const")
                .map(|c| vec![c.clone()])
                .or_else(|| alt.get("enum").and_then(Value::as_array).cloned());
            for v in values.into_iter().flatten() {
                let name = v.as_str().map_or_else(|| v.to_string(), str::to_owned);
                match alt.get("description").and_then(Value::as_str) {
                    Some(d) => out.push(format!("`{name}`: {}", one_line(d))),
                    None => out.push(format!("`{name}`")),
                }
            }
        }
    }
    if out.is_empty()
        && let Some(values) = node.get("enum").and_then(Value::as_array)
    {
        out.extend(values.iter().map(|v| {
            format!(
                "`{}`",
                v.as_str().map_or_else(|| v.to_string(), str::to_owned)
            )
        }));
    }
    out
}

fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Doc text for a reader of the file: intra-doc links as plain code.
fn plain(text: &str) -> String {
    text.replace("[`", "`").replace("`]", "`")
}

/// Writes `text` as comment lines of at most 88 columns at `indent`.
fn comment(out: &mut String, text: &str, indent: usize) {
    let pad = " ".repeat(indent);
    for para in text.split("\n\n") {
        let mut line = String::new();
        for word in para.split_whitespace() {
            if !line.is_empty() && pad.len() + 2 + line.len() + 1 + word.len() > 88 {
                let _ = writeln!(out, "{pad}# {line}");
                line.clear();
            }
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
        if !line.is_empty() {
            let _ = writeln!(out, "{pad}# {line}");
        }
    }
}

fn write_map(
    out: &mut String,
    root: &Value,
    schema: &Value,
    entries: &[(String, Ordered)],
    indent: usize,
) -> Result<()> {
    let schema = resolve(root, schema);
    let props = schema.get("properties");
    for (i, (key, value)) in entries.iter().enumerate() {
        let Some(field) = props.and_then(|p| p.get(key)) else {
            bail!("the schema has no key {key}: its documentation would be missing");
        };
        let Some(doc) = description(root, field) else {
            bail!("{key} has no documentation");
        };
        // A blank line between keys, none under a section's name.
        if i > 0 || indent == 0 {
            out.push('\n');
        }
        comment(out, &plain(&doc), indent);
        for option in choices(root, field) {
            comment(out, &format!("- {}", plain(&option)), indent);
        }
        let pad = " ".repeat(indent);
        match value {
            Ordered::Map(inner)
                if !inner.is_empty() && resolve(root, field).get("properties").is_some() =>
            {
                let _ = writeln!(out, "{pad}{key}:");
                write_map(out, root, field, inner, indent + 2)?;
            }
            other => {
                let _ = writeln!(out, "{pad}{key}: {}", other.flow());
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_defaults_load_back_as_the_defaults() {
        let text = default_yaml().unwrap();
        let dir = std::env::temp_dir().join(format!("ssmg-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("default.yaml");
        std::fs::write(&path, &text).unwrap();
        let loaded = load(Some(&path)).unwrap();
        assert_eq!(loaded.config, NodeConfig::default());
        assert!(loaded.sets("navigator.step_budget"));
        assert!(!Loaded::defaults().sets("navigator.step_budget"));
        // Every key is documented: the printer refuses one that is not.
        assert!(text.contains("\nnavigator:\n"), "{text}");
        assert!(text.contains("  floor_leave_margin: 2.0\n"), "{text}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
