//! `sap config --env E`: a world's effective default config as TOML, each
//! section and field headed by its doc comment from the code (collected at
//! build time by `build.rs`), so the reference cannot drift from the defaults.

use anyhow::{Result, bail};
use serde::Serialize;
use std::fmt::Write as _;

/// `(field, type path, doc)`.
type Field = (&'static str, &'static str, &'static str);
/// `(module, struct, doc, fields)`.
type Struct = (&'static str, &'static str, &'static str, &'static [Field]);

const STRUCTS: &[Struct] = include!(concat!(env!("OUT_DIR"), "/config_docs.rs"));

/// The struct a field's type names, seen from module path `module`: `a::B`
/// is `B` in the sibling module `a`, else in the only module `a` that has
/// one; a bare `B` is the one in `module`, else the only one so named.
fn resolve(module: &str, ty: &str) -> Option<&'static Struct> {
    let (path, name) = match ty.rsplit_once("::") {
        Some((path, name)) => (path.rsplit("::").next(), name),
        None => (None, ty),
    };
    let named = || STRUCTS.iter().filter(move |s| s.1 == name);
    let only = |mut it: Box<dyn Iterator<Item = &'static Struct>>| {
        let first = it.next();
        if it.next().is_some() { None } else { first }
    };
    match path {
        Some(m) => {
            let sibling = match module.rsplit_once("::") {
                Some((parent, _)) => format!("{parent}::{m}"),
                None => m.to_string(),
            };
            let tail = format!("::{m}");
            named().find(|s| s.0 == sibling).or_else(|| {
                only(Box::new(
                    named().filter(move |s| s.0 == m || s.0.ends_with(&tail)),
                ))
            })
        }
        None => named()
            .find(|s| s.0 == module)
            .or_else(|| only(Box::new(named()))),
    }
}

fn comment(out: &mut String, text: &str) {
    for line in wrap(text, 78) {
        let _ = writeln!(out, "# {line}");
    }
}

fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![];
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty() && line.len() + 1 + word.len() > width {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// `value`'s keys in the struct's field order (any others after).
fn ordered<'a>(value: &'a toml::Table, st: Option<&Struct>) -> Vec<(&'a String, &'a toml::Value)> {
    let rank = |k: &str| {
        st.and_then(|s| s.3.iter().position(|f| f.0 == k))
            .unwrap_or(usize::MAX)
    };
    let mut keys: Vec<_> = value.iter().collect();
    keys.sort_by_key(|(k, _)| rank(k));
    keys
}

/// Rustdoc's link brackets read as noise in a TOML comment.
fn plain(doc: &str) -> String {
    doc.replace("[`", "`").replace("`]", "`")
}

/// One table's keys (scalars first, as TOML needs), then its sub-tables.
fn table(out: &mut String, path: &str, value: &toml::Table, st: Option<&'static Struct>) {
    let field = |key: &str| st.and_then(|s| s.3.iter().find(|f| f.0 == key));
    let keys = ordered(value, st);
    for (key, v) in &keys {
        if v.is_table() {
            continue;
        }
        if let Some((_, _, doc)) = field(key).filter(|f| !f.2.is_empty()) {
            comment(out, &plain(doc));
        }
        let _ = writeln!(out, "{key} = {v}");
    }
    for (key, v) in keys {
        let toml::Value::Table(sub) = v else {
            continue;
        };
        let path = if path.is_empty() {
            key.clone()
        } else {
            format!("{path}.{key}")
        };
        let f = field(key);
        let sub_st = f.and_then(|f| resolve(st.map_or("", |s| s.0), f.1));
        if !out.ends_with("\n\n") {
            out.push('\n');
        }
        let doc = [f.map_or("", |f| f.2), sub_st.map_or("", |s| s.2)];
        for d in doc.iter().filter(|d| !d.is_empty()) {
            comment(out, &plain(d));
        }
        let _ = writeln!(out, "[{path}]");
        table(out, &path, sub, sub_st);
    }
}

/// `config` as commented TOML; `module` and `name` locate its struct.
pub fn render<C: Serialize>(config: &C, module: &str, name: &str, title: &str) -> Result<String> {
    let Some(st) = STRUCTS.iter().find(|s| s.0 == module && s.1 == name) else {
        bail!("no doc comments were collected for {module}::{name}");
    };
    let value = toml::Table::try_from(config)?;
    let mut out = String::new();
    comment(&mut out, title);
    comment(
        &mut out,
        "A config file (--config) need only hold what it changes: missing sections and fields keep these values.",
    );
    if !st.2.is_empty() {
        comment(&mut out, &plain(st.2));
    }
    out.push('\n');
    table(&mut out, "", &value, Some(st));
    Ok(out)
}

/// The default config of `world`, commented.
pub fn for_world(world: crate::args::World) -> Result<String> {
    use crate::args::World;
    let title =
        format!("sap config --env {world}: the defaults of every `sap` command in this world.");
    match world {
        World::Gridworld => render(
            &sap_models::gridworld::config::GridworldExperiment::default(),
            "gridworld::config",
            "GridworldExperiment",
            &title,
        ),
        World::Platformer | World::Nes => render(
            &sap_models::platformer::config::PlatformerExperiment::default(),
            "platformer::config",
            "PlatformerExperiment",
            &title,
        ),
        World::Reacher => render(
            &sap_models::reacher::config::ReacherExperiment::default(),
            "reacher::config",
            "ReacherExperiment",
            &title,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::args::World;
    use crate::run::read_config;

    fn parses_back<C>(world: World) -> C
    where
        C: serde::de::DeserializeOwned + Serialize + Default,
    {
        let text = for_world(world).expect("renders");
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("c.toml");
        std::fs::write(&path, &text).expect("write");
        // Alone, with no defaults laid under it, and as `--config` reads it.
        let alone: C = toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        let read: C = read_config(std::slice::from_ref(&path)).expect("reads");
        assert_eq!(toml::to_string(&alone).ok(), toml::to_string(&read).ok());
        read
    }

    #[test]
    fn every_worlds_printed_defaults_parse_back_to_the_defaults() {
        use sap_models::{gridworld, platformer, reacher};
        let g: gridworld::config::GridworldExperiment = parses_back(World::Gridworld);
        assert_eq!(g, Default::default());
        let p: platformer::config::PlatformerExperiment = parses_back(World::Platformer);
        assert_eq!(p, Default::default());
        let r: reacher::config::ReacherExperiment = parses_back(World::Reacher);
        assert_eq!(r, Default::default());
    }

    #[test]
    fn fields_and_sections_carry_their_doc_comments() {
        let text = for_world(World::Gridworld).expect("renders");
        // `ScorerConfig::hidden`'s doc, just above its key in `[scorer_net]`.
        let at = text.find("[scorer_net]").expect("scorer_net section");
        let hidden = text[at..].find("hidden = [32, 16]").expect("hidden") + at;
        assert!(text[at..hidden].contains("# Hidden layer widths"), "{text}");
        let text = for_world(World::Platformer).expect("renders");
        for section in ["[env]", "[explore]", "[scorer]", "[plan]", "[eval]"] {
            assert!(text.contains(&format!("\n{section}\n")), "{section}");
        }
        let commented = text.lines().filter(|l| l.starts_with('#')).count();
        let keys = text.lines().filter(|l| l.contains(" = ")).count();
        assert!(
            commented * 2 > keys,
            "{commented} comment lines for {keys} keys"
        );
    }

    #[test]
    fn types_resolve_by_module_then_by_name() {
        let eval = |m| resolve(m, "EvalConfig").map(|s| s.0);
        assert_eq!(eval("gridworld::config"), Some("gridworld::config"));
        assert_eq!(
            resolve("platformer::eval", "config::EvalConfig").map(|s| s.0),
            Some("platformer::config")
        );
        // Three modules define one: a bare name from elsewhere is ambiguous.
        assert_eq!(eval("nowhere"), None);
    }
}
