//! The source layout's rules: imports inside a crate flow one way (no
//! circles between its files), and the models crate's public API has typed
//! errors, not strings. Read from the source tree, so a change that breaks a
//! rule fails here with the files it involves.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type Module = Vec<String>;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("a source folder").flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Each file's module path (`platformer/net.rs` is `[platformer, net]`,
/// `lib.rs` the empty path) and its text before its unit tests.
fn modules(src: &Path) -> BTreeMap<Module, String> {
    let mut files = vec![];
    rust_files(src, &mut files);
    files
        .into_iter()
        .map(|f| {
            let rel = f.strip_prefix(src).expect("inside");
            let mut path: Module = rel
                .with_extension("")
                .iter()
                .map(|c| c.to_string_lossy().into_owned())
                .collect();
            if matches!(
                path.last().map(String::as_str),
                Some("mod" | "lib" | "main")
            ) {
                path.pop();
            }
            let text = std::fs::read_to_string(&f).expect("readable");
            let code = match text.find("#[cfg(test)]\nmod tests") {
                Some(i) => &text[..i],
                None => &text,
            };
            let code: Vec<&str> = code
                .lines()
                .map(|l| l.split("//").next().unwrap_or(""))
                .collect();
            (path, code.join("\n"))
        })
        .collect()
}

/// `a::{b, c::{d, e}}` as `[a::b, a::c::d, a::c::e]`.
fn expand(prefix: &str, tree: &str, out: &mut Vec<String>) {
    let tree = tree.trim();
    let Some(open) = tree.find('{') else {
        let path = tree.split(" as ").next().unwrap_or(tree).trim();
        out.push(format!("{prefix}{path}"));
        return;
    };
    let head = format!("{prefix}{}", &tree[..open]);
    let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
    let (mut depth, mut start) = (0, 0);
    for (i, ch) in inner.char_indices() {
        match ch {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                expand(&head, &inner[start..i], out);
                start = i + 1;
            }
            _ => {}
        }
    }
    if !inner[start..].trim().is_empty() {
        expand(&head, &inner[start..], out);
    }
}

/// The longest module prefix of `path` that is a file.
fn resolve<'a>(files: &'a BTreeMap<Module, String>, path: &[String]) -> Option<&'a Module> {
    (1..=path.len())
        .rev()
        .find_map(|n| files.get_key_value(&path[..n]).map(|(k, _)| k))
}

/// Which files each file imports from (by `use crate::`, `use super::`,
/// inline `crate::` paths, and a parent's `child::` paths).
fn imports(files: &BTreeMap<Module, String>) -> BTreeMap<Module, BTreeSet<Module>> {
    let mut graph: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for (module, code) in files {
        let mut paths = vec![];
        for stmt in code.split(';') {
            let Some(at) = stmt.find("use ") else {
                continue;
            };
            let tree = stmt[at + 4..].trim();
            if let Some(rest) = tree.strip_prefix("crate::") {
                expand("", rest, &mut paths);
            } else if let Some(rest) = tree.strip_prefix("super::") {
                let parent = module[..module.len().saturating_sub(1)].join("::");
                let prefix = if parent.is_empty() {
                    String::new()
                } else {
                    format!("{parent}::")
                };
                expand(&prefix, rest, &mut paths);
            }
        }
        for (i, _) in code.match_indices("crate::") {
            let rest: String = code[i + 7..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            paths.push(rest);
        }
        let children = files
            .keys()
            .filter(|k| k.len() == module.len() + 1 && k.starts_with(module));
        for child in children {
            let name = child.last().expect("a child has a name");
            let uses_child = code.lines().any(|l| {
                let l = l.trim();
                !l.starts_with("mod ")
                    && !l.starts_with("pub mod ")
                    && l.contains(&format!("{name}::"))
            });
            if uses_child {
                graph
                    .entry(module.clone())
                    .or_default()
                    .insert(child.clone());
            }
        }
        for p in paths {
            let parts: Module = p
                .split("::")
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect();
            if let Some(target) = resolve(files, &parts)
                && target != module
            {
                graph
                    .entry(module.clone())
                    .or_default()
                    .insert(target.clone());
            }
        }
    }
    graph
}

/// A circle of imports, if there is one (depth-first search).
fn circle(graph: &BTreeMap<Module, BTreeSet<Module>>) -> Option<Vec<Module>> {
    fn visit(
        m: &Module,
        graph: &BTreeMap<Module, BTreeSet<Module>>,
        done: &mut BTreeSet<Module>,
        stack: &mut Vec<Module>,
    ) -> Option<Vec<Module>> {
        if let Some(i) = stack.iter().position(|s| s == m) {
            return Some(stack[i..].to_vec());
        }
        if !done.insert(m.clone()) {
            return None;
        }
        stack.push(m.clone());
        for next in graph.get(m).into_iter().flatten() {
            if let Some(c) = visit(next, graph, done, stack) {
                return Some(c);
            }
        }
        stack.pop();
        None
    }
    let mut done = BTreeSet::new();
    graph
        .keys()
        .find_map(|m| visit(m, graph, &mut done, &mut vec![]))
}

fn name(m: &Module) -> String {
    if m.is_empty() {
        "lib".into()
    } else {
        m.join("/")
    }
}

#[test]
fn no_crate_imports_in_a_circle() {
    for krate in ["envs/src", "datasets/src", "models/src", "server/src"] {
        let files = modules(&root().join(krate));
        let graph = imports(&files);
        assert!(
            graph.values().map(BTreeSet::len).sum::<usize>() > files.len() / 2,
            "{krate}: the import reader found too few imports to judge"
        );
        if let Some(c) = circle(&graph) {
            let names: Vec<String> = c.iter().map(name).collect();
            panic!("{krate}: imports in a circle: {}", names.join(" -> "));
        }
    }
}

#[test]
fn the_circle_check_sees_a_circle() {
    let files: BTreeMap<Module, String> = [
        (vec![], "pub mod a;\npub mod b;".to_string()),
        (
            vec!["a".to_string()],
            "use crate::b::{X, y::Z};".to_string(),
        ),
        (
            vec!["b".to_string()],
            "fn f() { crate::a::g() }".to_string(),
        ),
    ]
    .into();
    let c = circle(&imports(&files)).expect("a circle");
    assert_eq!(c.len(), 2);
}

#[test]
fn the_models_api_returns_typed_errors() {
    let files = modules(&root().join("models/src"));
    let strings: Vec<String> = files
        .iter()
        .flat_map(|(m, code)| {
            code.lines()
                .filter(|l| l.contains("Result<") && l.contains(", String>"))
                .map(move |l| format!("models/src/{}: {}", name(m), l.trim()))
        })
        .collect();
    assert!(strings.is_empty(), "string errors: {strings:#?}");
}
