//! The source layout's rules: imports inside a crate flow one way (no
//! circles between its files), and the models crate's public API has typed
//! errors, not strings. The sources are parsed with `syn`, so every path
//! names what it uses whatever its form: `use` trees, inline `crate::`,
//! `super::`, `super::super::` and `self::` paths in expressions, types and
//! patterns, a parent's `child::` paths, and such paths inside macro calls.
//! A change that breaks a rule fails here with the files it involves.

use proc_macro2::{TokenStream, TokenTree};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use syn::visit::Visit;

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
/// `lib.rs` the empty path) and its text.
fn sources(src: &Path) -> BTreeMap<Module, String> {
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
            (path, std::fs::read_to_string(&f).expect("readable"))
        })
        .collect()
}

/// Whether an item is compiled for tests only (`#[cfg(test)]`): unit tests
/// may reach anywhere.
fn test_only(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg") && a.parse_args::<syn::Ident>().is_ok_and(|i| i == "test")
    })
}

/// Every path a file writes, as its segments, outside test-only items.
#[derive(Default)]
struct Paths(Vec<Vec<String>>);

impl Paths {
    fn tree(&mut self, prefix: &mut Vec<String>, tree: &syn::UseTree) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                self.tree(prefix, &p.tree);
                prefix.pop();
            }
            syn::UseTree::Name(n) => self.push(prefix, &n.ident),
            syn::UseTree::Rename(r) => self.push(prefix, &r.ident),
            syn::UseTree::Glob(_) => self.0.push(prefix.clone()),
            syn::UseTree::Group(g) => {
                for t in &g.items {
                    self.tree(prefix, t);
                }
            }
        }
    }

    fn push(&mut self, prefix: &[String], last: &syn::Ident) {
        let mut p = prefix.to_vec();
        if last != "self" {
            p.push(last.to_string());
        }
        self.0.push(p);
    }

    /// The `a::b::c` runs of a macro call's tokens (its arguments are not
    /// parsed as code).
    fn tokens(&mut self, tokens: TokenStream) {
        let (mut run, mut colons) = (vec![], 0);
        for t in tokens {
            match t {
                TokenTree::Ident(i) => {
                    if run.is_empty() || colons != 2 {
                        self.end(&mut run);
                    }
                    run.push(i.to_string());
                    colons = 0;
                }
                TokenTree::Punct(p) if p.as_char() == ':' && !run.is_empty() => colons += 1,
                other => {
                    self.end(&mut run);
                    if let TokenTree::Group(g) = other {
                        self.tokens(g.stream());
                    }
                }
            }
        }
        self.end(&mut run);
    }

    fn end(&mut self, run: &mut Vec<String>) {
        if run.len() > 1 {
            self.0.push(std::mem::take(run));
        }
        run.clear();
    }
}

impl<'ast> Visit<'ast> for Paths {
    fn visit_item(&mut self, item: &'ast syn::Item) {
        let attrs = match item {
            syn::Item::Mod(m) => &m.attrs,
            syn::Item::Fn(f) => &f.attrs,
            syn::Item::Use(u) => &u.attrs,
            syn::Item::Impl(i) => &i.attrs,
            syn::Item::Const(c) => &c.attrs,
            syn::Item::Static(s) => &s.attrs,
            _ => return syn::visit::visit_item(self, item),
        };
        if !test_only(attrs) {
            syn::visit::visit_item(self, item);
        }
    }

    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        self.tree(&mut vec![], &u.tree);
    }

    fn visit_path(&mut self, p: &'ast syn::Path) {
        self.0
            .push(p.segments.iter().map(|s| s.ident.to_string()).collect());
        syn::visit::visit_path(self, p);
    }

    /// `pub(super)` says who may see an item, not what it uses.
    fn visit_vis_restricted(&mut self, _: &'ast syn::VisRestricted) {}

    fn visit_macro(&mut self, m: &'ast syn::Macro) {
        self.visit_path(&m.path);
        self.tokens(m.tokens.clone());
    }
}

/// The file a path written in `module` names: `crate::`, `self::` and
/// `super::` (any number) say where it starts, a first segment that is a
/// child module of `module` starts there; the longest prefix that is a
/// file is the target. Other paths (other crates, local names) name none,
/// and neither does the crate root: what `lib.rs` itself defines is the
/// crate's shared vocabulary, which every file may use.
fn target<'a>(
    files: &'a BTreeMap<Module, String>,
    module: &Module,
    path: &[String],
) -> Option<&'a Module> {
    let mut base = module.clone();
    let mut rest = path;
    match rest.first().map(String::as_str) {
        Some("crate") => {
            base.clear();
            rest = &rest[1..];
        }
        Some("self") => rest = &rest[1..],
        Some("super") => {
            while rest.first().is_some_and(|s| s == "super") {
                base.pop()?;
                rest = &rest[1..];
            }
        }
        Some(first) => {
            let mut child = module.clone();
            child.push(first.to_string());
            if !files.contains_key(&child) {
                return None;
            }
        }
        None => return None,
    }
    let full: Module = base.into_iter().chain(rest.iter().cloned()).collect();
    (1..=full.len())
        .rev()
        .find_map(|n| files.get_key_value(&full[..n]).map(|(k, _)| k))
}

/// Which files each file uses.
fn imports(files: &BTreeMap<Module, String>) -> BTreeMap<Module, BTreeSet<Module>> {
    let mut graph: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for (module, text) in files {
        let file = syn::parse_file(text)
            .unwrap_or_else(|e| panic!("{} does not parse: {e}", name(module)));
        let mut paths = Paths::default();
        paths.visit_file(&file);
        for p in &paths.0 {
            if let Some(t) = target(files, module, p)
                && t != module
            {
                graph.entry(module.clone()).or_default().insert(t.clone());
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
        let files = sources(&root().join(krate));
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

/// Each way of writing a path, used from `a` to `b` while `b` uses `a`, is a circle.
#[test]
fn the_circle_check_sees_every_path_form() {
    let m = |s: &str| -> Module {
        s.split('/')
            .filter(|p| !p.is_empty())
            .map(String::from)
            .collect()
    };
    // (the form, the file that uses it, its text; the other file of the circle, its text)
    let forms = [
        (
            "a use tree",
            "a",
            "use crate::b::{X, y::Z};",
            "b",
            "fn f() { crate::a::g() }",
        ),
        (
            "an inline super:: call",
            "a",
            "fn g() { super::b::f() }",
            "b",
            "use crate::a::g;",
        ),
        (
            "a super:: pattern",
            "a",
            "fn g(v: u8) { match v { super::b::T => {} _ => {} } }",
            "b",
            "use crate::a::g;",
        ),
        (
            "a super:: type",
            "a",
            "struct S(super::b::T);",
            "b",
            "use crate::a::S;",
        ),
        (
            "self:: from a parent",
            "a",
            "mod c;\nfn g() { self::c::f() }",
            "a/c",
            "fn f() { super::g() }",
        ),
        (
            "super::super::",
            "a/c",
            "fn g() { super::super::b::f() }",
            "b",
            "use crate::a::c::g;",
        ),
        (
            "a child's name",
            "a",
            "mod c;\nfn g() { c::f() }",
            "a/c",
            "fn f() { super::g() }",
        ),
        (
            "inside a macro call",
            "a",
            "fn g() { println!(\"{}\", super::b::f()) }",
            "b",
            "use crate::a::g;",
        ),
    ];
    for (form, user, text, other, back) in forms {
        let mut files: BTreeMap<Module, String> = [
            (vec![], "pub mod a;\npub mod b;".to_string()),
            (m("a"), String::new()),
            (m("b"), String::new()),
            (m("a/c"), String::new()),
        ]
        .into();
        files.insert(m(user), text.to_string());
        files.insert(m(other), back.to_string());
        let graph = imports(&files);
        assert!(
            graph.get(&m(user)).is_some_and(|t| t.contains(&m(other))),
            "{form}: {graph:?}"
        );
        assert!(circle(&graph).is_some(), "{form}: no circle in {graph:?}");
    }
    // A test-only use is not an import.
    let files: BTreeMap<Module, String> = [
        (vec![], "pub mod a;\npub mod b;".to_string()),
        (
            m("a"),
            "#[cfg(test)]\nmod tests { use crate::b::f; }".to_string(),
        ),
        (m("b"), "use crate::a::g;".to_string()),
    ]
    .into();
    assert_eq!(circle(&imports(&files)), None);
}

#[test]
fn the_models_api_returns_typed_errors() {
    let files = sources(&root().join("models/src"));
    let strings: Vec<String> = files
        .iter()
        .flat_map(|(m, code)| {
            let code = code
                .split("#[cfg(test)]\nmod tests")
                .next()
                .unwrap_or_default();
            code.lines()
                .filter(|l| !l.trim_start().starts_with("//"))
                .filter(|l| l.contains("Result<") && l.contains(", String>"))
                .map(move |l| format!("models/src/{}: {}", name(m), l.trim()))
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(strings.is_empty(), "string errors: {strings:#?}");
}
