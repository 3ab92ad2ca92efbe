//! What the command line and the docs say about the methods, all read from the library's
//! registry ([`ephe::methods`]): the `--method` values, the help of the method flags,
//! `ephe methods`, and the generated reference `docs/methods.md` with the Python table of
//! `docs/python.md` (a test fails when either file disagrees with the registry).

use clap::builder::PossibleValuesParser;
use ephe::MethodInfo;
use serde_json::Value;
use std::fmt::Write;

/// The `--method` values: every method of the registry.
pub fn parser() -> PossibleValuesParser {
    PossibleValuesParser::new(ephe::method_names())
}

/// The help of a method flag, built only when help is asked for (`-h`, `--help`, `help`):
/// clap builds every flag's help on every start, and the registry it comes from takes
/// milliseconds to build, which every `ephe ask` and `ephe tell` would pay.
pub fn flag_help(key: &str) -> String {
    let asked = std::env::args()
        .skip(1)
        .any(|a| a == "-h" || a == "--help" || a == "help");
    if asked {
        flag_help_text(key)
    } else {
        String::new()
    }
}

/// The help of the method flag for setting `key`: the first sentence of its doc, then
/// the methods that take it, each with its default.
pub fn flag_help_text(key: &str) -> String {
    let methods = ephe::methods();
    let with: Vec<&MethodInfo> = methods
        .iter()
        .filter(|m| m.setting(key).is_some())
        .collect();
    let Some(first) = with.first().and_then(|m| m.setting(key)) else {
        return format!("(no method has `{key}`)");
    };
    let takers: Vec<String> = with
        .iter()
        .map(|m| match m.setting(key).map(|s| &s.default) {
            Some(None) => format!("{} required", m.name),
            Some(Some(Value::Null)) | None => m.name.to_string(),
            Some(Some(d)) => format!("{} {}", m.name, text(d)),
        })
        .collect();
    format!("{} [{}]", first_sentence(&first.doc), takers.join("; "))
}

/// The first sentence of a registry doc (plain, on one line: a period, a space and a
/// capital end it, so "et al. 2010" does not).
fn first_sentence(doc: &str) -> String {
    let end = doc
        .match_indices(". ")
        .map(|(i, _)| i)
        .find(|&i| doc[i + 2..].chars().next().is_some_and(char::is_uppercase));
    match end {
        Some(i) => doc[..=i].to_string(),
        None => doc.to_string(),
    }
}

/// A default as the docs and the help write it.
fn text(value: &Value) -> String {
    match value {
        Value::Null => "none".into(),
        Value::String(s) => format!("\"{s}\""),
        other => other.to_string(),
    }
}

/// A default as Python writes it.
fn python(value: &Value) -> String {
    match value {
        Value::Null => "None".into(),
        Value::Bool(true) => "True".into(),
        Value::Bool(false) => "False".into(),
        other => text(other),
    }
}

/// `ephe methods`: each method with its summary and settings, as text.
pub fn summary() -> String {
    let mut out = String::new();
    for m in ephe::methods() {
        let _ = writeln!(out, "{}  ({})\n  {}", m.name, m.class, m.summary);
        for s in &m.settings {
            let default = match &s.default {
                None => "required".to_string(),
                Some(d) => format!("default {}", text(d)),
            };
            let _ = writeln!(out, "    {:<22} {} ({})", s.key, s.kind, default);
        }
        out.push('\n');
    }
    out
}

/// `docs/methods.md`: the reference of every method and setting, from the registry.
pub fn reference() -> String {
    let mut out = String::from(
        "# Methods and their settings\n\n\
         Generated from the library's registry (`ephe::methods`) by `ephe methods --markdown`;\n\
         do not edit: a test fails when this file and the registry disagree. The keys are\n\
         those of the TOML files, `ephe init --set KEY=VALUE`, the state files and the Python\n\
         keyword arguments; a setting left out takes the default shown.\n",
    );
    for m in ephe::methods() {
        let _ = write!(
            out,
            "\n## `{}` (Python `ephe.{}`)\n\n{}\n\n| setting | type | default | what it is |\n|---|---|---|---|\n",
            m.name, m.class, m.summary
        );
        for s in &m.settings {
            let default = s.default.as_ref().map_or("required".to_string(), text);
            let _ = writeln!(
                out,
                "| `{}` | {} | {} | {} |",
                s.key,
                s.kind,
                default,
                s.doc.replace('|', "\\|")
            );
        }
    }
    out
}

/// The table of `docs/python.md` between its markers: each class, its positional arguments
/// and its keyword arguments with their defaults.
pub fn python_table() -> String {
    let mut out = String::from(
        "| class | method | arguments | keyword arguments (defaults when omitted) |\n|---|---|---|---|\n",
    );
    for m in ephe::methods() {
        let args: Vec<String> = m.arguments.iter().map(|a| format!("`{a}`")).collect();
        let keywords: Vec<String> = m
            .settings
            .iter()
            .filter(|s| !s.required)
            .map(|s| {
                let key = if s.key == "from" { "start" } else { &s.key };
                format!(
                    "`{key}` {}",
                    python(s.default.as_ref().unwrap_or(&Value::Null))
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "| `ephe.{}` | `{}` | {} | {} |",
            m.class,
            m.name,
            args.join(", "),
            keywords.join(", ")
        );
    }
    out
}

/// The markers around the generated table in `docs/python.md`.
pub const PYTHON_TABLE_MARKERS: (&str, &str) = (
    "<!-- generated by `ephe methods --python-table`: begin -->\n",
    "<!-- generated: end -->\n",
);
