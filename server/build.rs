//! Records the source tree's git revision at build time (`SAP_GIT_REVISION`),
//! so `sap --version` and every `run.json` name the code that was built, not
//! whatever is checked out when the binary runs; and collects the doc
//! comments of every config struct's fields (`config_docs.rs`), so `sap
//! config` prints the defaults with the code's own words.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

fn git(root: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let manifest = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into());
    let root = Path::new(&manifest).join("..");
    let revision = match git(&root, &["rev-parse", "HEAD"]) {
        Some(rev) if !rev.is_empty() => {
            let dirty = git(&root, &["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        _ => "unknown".into(),
    };
    println!("cargo:rustc-env=SAP_GIT_REVISION={revision}");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out.join("config_docs.rs"), config_docs(&root)).expect("OUT_DIR is writable");
    // Build again when the revision or any compiled-in source changes.
    if let Some(dir) = git(&root, &["rev-parse", "--absolute-git-dir"]) {
        for f in ["HEAD", "index", "refs"] {
            println!("cargo:rerun-if-changed={dir}/{f}");
        }
    }
    for d in [
        "envs/src",
        "datasets",
        "models/src",
        "models/weights",
        "server/src",
        "web/index.html",
        "web/js",
        "web/style.css",
    ] {
        println!("cargo:rerun-if-changed={}", root.join(d).display());
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn doc_of(attrs: &[syn::Attribute]) -> String {
    let lines: Vec<String> = attrs
        .iter()
        .filter(|a| a.path().is_ident("doc"))
        .filter_map(|a| match &a.meta {
            syn::Meta::NameValue(nv) => match &nv.value {
                syn::Expr::Lit(syn::ExprLit {
                    lit: syn::Lit::Str(s),
                    ..
                }) => Some(s.value().trim().to_string()),
                _ => None,
            },
            _ => None,
        })
        .collect();
    lines.join(" ").trim().to_string()
}

/// The last path segments of a field's type, e.g. `experiment::EvalConfig`,
/// looking through `Option<...>`.
fn type_path(ty: &syn::Type) -> String {
    let syn::Type::Path(p) = ty else {
        return String::new();
    };
    let last = p.path.segments.last();
    if let Some(seg) = last
        && seg.ident == "Option"
        && let syn::PathArguments::AngleBracketed(args) = &seg.arguments
        && let Some(syn::GenericArgument::Type(inner)) = args.args.first()
    {
        return type_path(inner);
    }
    p.path
        .segments
        .iter()
        .map(|s| s.ident.to_string())
        .collect::<Vec<_>>()
        .join("::")
}

/// The module path of a source file in its crate: `models/src/gridworld/config.rs`
/// is `gridworld::config`, `models/src/gridworld/mod.rs` is `gridworld`.
fn module_path(file: &Path) -> String {
    let parts: Vec<String> = file
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let in_src = parts.iter().rposition(|p| p == "src").map_or(0, |i| i + 1);
    let mut path: Vec<String> = parts[in_src..].to_vec();
    if let Some(last) = path.last_mut() {
        *last = last.trim_end_matches(".rs").to_string();
    }
    if path.last().is_some_and(|l| l == "mod" || l == "lib") {
        path.pop();
    }
    path.join("::")
}

/// `(module, struct, doc, [(field, type, doc)])` of every named-field struct
/// in the library crates; `module` is the file's module path in its crate
/// (`gridworld::config`; `mod.rs` is its folder's).
fn config_docs(root: &Path) -> String {
    let mut files = vec![];
    for d in ["envs/src", "datasets/src", "models/src"] {
        rust_files(&root.join(d), &mut files);
    }
    files.sort();
    let mut code = String::from("&[\n");
    for f in files {
        let Ok(text) = std::fs::read_to_string(&f) else {
            continue;
        };
        let Ok(file) = syn::parse_file(&text) else {
            continue;
        };
        let module = module_path(&f);
        for item in file.items {
            let syn::Item::Struct(st) = item else {
                continue;
            };
            let syn::Fields::Named(named) = &st.fields else {
                continue;
            };
            let _ = write!(
                code,
                "({module:?}, {:?}, {:?}, &[",
                st.ident.to_string(),
                doc_of(&st.attrs)
            );
            for field in &named.named {
                let Some(ident) = &field.ident else {
                    continue;
                };
                let _ = write!(
                    code,
                    "({:?}, {:?}, {:?}),",
                    ident.to_string(),
                    type_path(&field.ty),
                    doc_of(&field.attrs)
                );
            }
            code.push_str("]),\n");
        }
    }
    code.push(']');
    code
}
