//! The docs checked against the repository: links name files that are there, and the
//! generated parts of pages (tables of results from the committed records, tables of
//! event and reason names from the code) are what their sources say.
//!
//! A generated part sits between `<!-- generated: KIND ARGS -->` and
//! `<!-- end generated -->`. `SSMG_BLESS=1 cargo test -p ssmg-tests --test e2e docs::`
//! rewrites every one of them from its source; without it, a stale part fails the test
//! with the page and the part named.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The files below `dir` whose extension is one of `exts`, leaving out the build's,
/// git's, the published runs' records (data) and the history's patches (diffs of
/// their day).
fn files_below(dir: &Path, exts: &[&str], out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            if !matches!(
                name.as_str(),
                "target" | ".git" | "results" | "patches" | "node_modules" | ".venv"
            ) {
                files_below(&path, exts, out);
            }
        } else if path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| exts.contains(&e))
        {
            out.push(path);
        }
    }
}

/// The Markdown files of the repository a user reads.
fn markdown_files(dir: &Path, out: &mut Vec<PathBuf>) {
    files_below(dir, &["md"], out);
}

#[test]
fn every_relative_link_in_the_docs_names_a_file_that_is_there() {
    let mut files = Vec::new();
    markdown_files(&root(), &mut files);
    assert!(files.len() > 10, "{files:?}");
    let mut dangling = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        // `[text](target)`: the target up to `)`, without an anchor; code blocks skipped.
        let mut in_code = false;
        for line in text.lines() {
            if line.trim_start().starts_with("```") {
                in_code = !in_code;
                continue;
            }
            if in_code {
                continue;
            }
            let mut rest = line;
            while let Some(at) = rest.find("](") {
                let tail = &rest[at + 2..];
                let Some(end) = tail.find(')') else { break };
                let target = tail[..end].split('#').next().unwrap_or("");
                rest = &tail[end..];
                let external = target.contains("://") || target.starts_with("mailto:");
                if target.is_empty() || external || target.contains(' ') {
                    continue;
                }
                let path = file.parent().unwrap().join(target);
                if !path.exists() {
                    dangling.push(format!("{}: {target}", file.display()));
                }
            }
        }
    }
    assert!(
        dangling.is_empty(),
        "dangling links:\n{}",
        dangling.join("\n")
    );
}

#[test]
fn every_docs_path_named_in_the_code_and_the_docs_is_there() {
    let root = root();
    let mut files = Vec::new();
    // The source and doc files that may name a file under `docs/` in their text.
    files_below(
        &root,
        &["rs", "md", "py", "toml", "yaml", "sh", "pyi"],
        &mut files,
    );
    let mut missing = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap_or_default();
        for (at, _) in text.match_indices("docs/") {
            let before = text[..at].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || matches!(c, '_' | '-' | '/' | '.')) {
                continue;
            }
            let name: String = text[at..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '/' | '-'))
                .collect();
            let name = name.trim_end_matches(['.', '-']);
            // Only names of files (a folder, a pattern or a template is prose).
            let Some((_, ext)) = name.rsplit_once('.') else {
                continue;
            };
            if !matches!(
                ext,
                "md" | "json" | "png" | "py" | "sh" | "gz" | "patch" | "jsonl"
            ) {
                continue;
            }
            if !root.join(name).exists() {
                missing.push(format!("{}: {name}", file.display()));
            }
        }
    }
    missing.sort();
    missing.dedup();
    assert!(
        missing.is_empty(),
        "files named but not there:\n{}",
        missing.join("\n")
    );
}

/// One `ssmg eval --json` object.
fn run(dir: &Path, set: &str, method: &str) -> Value {
    let path = dir.join(format!("{set}_{method}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

const METHODS: [&str; 5] = [
    "ssmg-lhp",
    "ssmg-lhp-norevisit",
    "ssmg-greedy",
    "semantic-greedy",
    "value-greedy",
];

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no number {key} in {v}"))
}

/// The README's table: SPL and s-SR of the five methods on the three sets.
fn headline(dir: &Path) -> String {
    let mut out = String::from(
        "| method | generated: SPL | s-SR | real: SPL | s-SR | ROS maps: SPL | s-SR | steps/s |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for m in METHODS {
        let _ = write!(out, "| {m} |");
        for set in ["gen100", "real100", "rosmaps60"] {
            let r = run(dir, set, m);
            let _ = write!(out, " {:.3} | {:.3} |", num(&r, "spl"), num(&r, "s_sr"));
        }
        let r = run(dir, "gen100", m);
        let _ = writeln!(out, " {:.0} |", num(&r, "steps_per_second"));
    }
    out
}

/// results.md's table of one set.
fn results(dir: &Path, set: &str) -> String {
    let mut out = String::from(
        "| method | s-SR | e-SR | SPL | object SR / SPL | description SR / SPL | image SR / SPL | questions / subtask | steps/s |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for m in METHODS {
        let r = run(dir, set, m);
        let cell = |k: &str| {
            let p = &r["per_modality"][k];
            format!("{:.3} / {:.3}", num(p, "sr"), num(p, "spl"))
        };
        let _ = writeln!(
            out,
            "| {m} | {:.3} | {:.3} | {:.3} | {} | {} | {} | {:.1} | {:.0} |",
            num(&r, "s_sr"),
            num(&r, "e_sr"),
            num(&r, "spl"),
            cell("object"),
            cell("description"),
            cell("image"),
            num(&r, "vlm_calls_per_subtask"),
            num(&r, "steps_per_second"),
        );
    }
    out
}

fn snake(name: &str) -> String {
    let mut out = String::new();
    for (i, c) in name.chars().enumerate() {
        if c.is_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.extend(c.to_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

/// The items of `pub KIND NAME { ... }` in `file` (one level in), each with its doc
/// comment joined into one Markdown-safe line: `(item line, doc)`.
fn documented_items(file: &str, kind: &str, name: &str) -> Vec<(String, String)> {
    let text = std::fs::read_to_string(root().join(file)).unwrap();
    let open = format!("pub {kind} {name} {{");
    let body: Vec<&str> = text
        .lines()
        .skip_while(|l| l.trim() != open)
        .skip(1)
        .take_while(|l| *l != "}")
        .collect();
    assert!(!body.is_empty(), "no `{open}` in {file}");
    let mut items = Vec::new();
    let mut doc: Vec<&str> = Vec::new();
    for line in body {
        if let Some(d) = line.strip_prefix("    ///") {
            doc.push(d.trim());
        } else if line.starts_with("    #[") || line.starts_with("        ") {
            // An attribute, or the fields of a variant: the doc above still applies.
        } else if let Some(item) = line.strip_prefix("    ") {
            let joined = doc
                .join(" ")
                .replace("[`", "`")
                .replace("`]", "`")
                .replace('|', "\\|");
            items.push((item.to_owned(), joined.trim().to_owned()));
            doc.clear();
        } else {
            doc.clear();
        }
    }
    items
}

/// A table of an enum's variants and their doc comments, read from its source: what a
/// reason or an event is called where it is written (`snake`: as serde's `snake_case`
/// and `tag()` write it; `rust`: the variant's name) and when it happens.
fn variants(file: &str, name: &str, case: &str) -> String {
    let mut out = String::from("| name | when |\n| --- | --- |\n");
    for (item, when) in documented_items(file, "enum", name) {
        if !item.starts_with(|c: char| c.is_ascii_uppercase()) {
            continue;
        }
        let ident: String = item
            .chars()
            .take_while(char::is_ascii_alphanumeric)
            .collect();
        let shown = if case == "snake" {
            snake(&ident)
        } else {
            ident
        };
        let _ = writeln!(out, "| `{shown}` | {when} |");
    }
    out
}

/// A table of a struct's public fields and their doc comments, read from its source:
/// the keys of a file that serialises it.
fn fields(file: &str, name: &str) -> String {
    let mut out = String::from("| key | what |\n| --- | --- |\n");
    for (item, what) in documented_items(file, "struct", name) {
        if let Some(field) = item.strip_prefix("pub ") {
            let key = field.split(':').next().unwrap_or_default();
            let _ = writeln!(out, "| `{key}` | {what} |");
        }
    }
    out
}

/// The text a generated part's header asks for.
fn generate(spec: &str) -> String {
    let words: Vec<&str> = spec.split_whitespace().collect();
    match words.as_slice() {
        ["headline", dir] => headline(&root().join(dir)),
        ["results", dir, set] => results(&root().join(dir), set),
        ["enum", file, name, case] => variants(file, name, case),
        ["struct", file, name] => fields(file, name),
        _ => panic!("unknown generated part: {spec}"),
    }
}

/// `text` with every generated part made again; the specs of those that changed.
fn regenerate(text: &str) -> (String, Vec<String>) {
    const OPEN: &str = "<!-- generated: ";
    const CLOSE: &str = "<!-- end generated -->";
    let mut out = String::new();
    let mut stale = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find(OPEN) {
        let header_end = at
            + rest[at..]
                .find("-->")
                .unwrap_or_else(|| panic!("an unclosed generated header"))
            + 3;
        let spec = rest[at + OPEN.len()..header_end - 3].trim().to_owned();
        let close = header_end
            + rest[header_end..]
                .find(CLOSE)
                .unwrap_or_else(|| panic!("no end of a generated part"));
        let want = format!("\n{}", generate(&spec));
        if rest[header_end..close] != want {
            stale.push(spec);
        }
        out.push_str(&rest[..header_end]);
        out.push_str(&want);
        out.push_str(CLOSE);
        rest = &rest[close + CLOSE.len()..];
    }
    out.push_str(rest);
    (out, stale)
}

#[test]
fn the_generated_parts_of_the_docs_are_what_their_sources_say() {
    let mut files = Vec::new();
    markdown_files(&root(), &mut files);
    let bless = std::env::var_os("SSMG_BLESS").is_some();
    let mut stale = Vec::new();
    let mut parts = 0;
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        if !text.contains("<!-- generated: ") {
            continue;
        }
        parts += text.matches("<!-- generated: ").count();
        let (new, changed) = regenerate(&text);
        if bless && new != text {
            std::fs::write(file, &new).unwrap();
        }
        stale.extend(
            changed
                .into_iter()
                .map(|s| format!("{}: {s}", file.display())),
        );
    }
    assert!(parts >= 4, "{parts} generated parts found");
    assert!(
        bless || stale.is_empty(),
        "stale generated parts (SSMG_BLESS=1 cargo test -p ssmg-tests --test e2e docs:: rewrites them):\n{}",
        stale.join("\n")
    );
}

#[test]
fn a_generated_part_is_made_again_and_the_rest_of_the_page_kept() {
    let page = "intro\n<!-- generated: enum ssmg-policy/src/navigator/events.rs StageReason snake -->\nold\n<!-- end generated -->\noutro\n";
    let (new, stale) = regenerate(page);
    assert_eq!(stale.len(), 1);
    assert!(new.starts_with("intro\n<!-- generated: "), "{new}");
    assert!(new.ends_with("<!-- end generated -->\noutro\n"), "{new}");
    assert!(new.contains("| `new_goal` | A subtask began. |"), "{new}");
    assert!(new.contains("| `no_floor_left` |"), "{new}");
    assert!(!new.contains("\nold\n"), "{new}");
    let (again, stale) = regenerate(&new);
    assert_eq!(again, new);
    assert!(stale.is_empty());
}

#[test]
fn every_key_of_a_published_summary_is_on_the_formats_page() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let dir = readme
        .split("<!-- generated: headline ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("the README's headline table names its run"));
    let summary = run(&root().join(dir), "gen100", "ssmg-lhp");
    let page = std::fs::read_to_string(root().join("docs/reference/formats.md")).unwrap();
    let missing: Vec<&String> = summary
        .as_object()
        .unwrap()
        .keys()
        .filter(|k| !page.contains(&format!("`{k}`")))
        .collect();
    assert!(
        missing.is_empty(),
        "summary keys not in docs/reference/formats.md: {missing:?}"
    );
}
