//! The docs name the code: every file path (`crates/...`, `docs/...`, `configs/...`) and every module
//! path of a workspace crate (`rt::schedule::first_deadline`, `monitor::stall`) that README.md and
//! docs/*.md name must exist, so a move or a rename that forgets the docs fails the suite.

use std::path::{Path, PathBuf};

/// Items one to a line, indented, for an assertion's message.
pub fn listing<T: std::fmt::Display>(items: &[T]) -> String {
    items
        .iter()
        .map(|s| format!("  {s}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// A name in a document that does not exist in the tree.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stale {
    pub doc: String,
    pub line: usize,
    pub name: String,
    pub why: String,
}

impl std::fmt::Display for Stale {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{}: `{}`: {}",
            self.doc, self.line, self.name, self.why
        )
    }
}

/// The top folders whose paths the docs name.
const TOP: [&str; 6] = ["crates/", "docs/", "configs/", "deploy/", "tools/", ".ci/"];

/// The workspace's crates: (the name code uses, its folder under crates/).
fn crates(root: &Path) -> Vec<(String, PathBuf)> {
    let mut out = Vec::new();
    let Ok(dirs) = std::fs::read_dir(root.join("crates")) else {
        return out;
    };
    for d in dirs.flatten() {
        let manifest = d.path().join("Cargo.toml");
        let Ok(text) = std::fs::read_to_string(&manifest) else {
            continue;
        };
        let name = text
            .lines()
            .find_map(|l| l.strip_prefix("name = \""))
            .and_then(|l| l.strip_suffix('"'));
        if let Some(n) = name {
            out.push((n.replace('-', "_"), d.path()));
        }
    }
    out
}

/// Every check of `text` (the document `doc`) against the tree at `root`.
pub fn check_text(root: &Path, doc: &str, text: &str) -> Vec<Stale> {
    let crates = crates(root);
    let mut stale = Vec::new();
    for (i, line) in text.lines().enumerate() {
        for token in tokens(line) {
            let why = if TOP.iter().any(|t| token.starts_with(t)) {
                check_file(root, &token)
            } else if token.contains("::") {
                check_module(&crates, &token)
            } else {
                None
            };
            if let Some(why) = why {
                stale.push(Stale {
                    doc: doc.to_string(),
                    line: i + 1,
                    name: token,
                    why,
                });
            }
        }
    }
    stale
}

/// Every check of README.md and docs/*.md.
pub fn check_docs(root: &Path) -> Vec<Stale> {
    let mut docs = vec![root.join("README.md")];
    if let Ok(d) = std::fs::read_dir(root.join("docs")) {
        let mut md: Vec<PathBuf> = d
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "md"))
            .collect();
        md.sort();
        docs.extend(md);
    }
    docs.iter()
        .flat_map(|p| {
            let text = std::fs::read_to_string(p).unwrap_or_default();
            let name = p.strip_prefix(root).unwrap_or(p).display().to_string();
            check_text(root, &name, &text)
        })
        .collect()
}

/// The candidate names of a line: runs of path and identifier characters.
fn tokens(line: &str) -> Vec<String> {
    let is_name = |c: char| c.is_ascii_alphanumeric() || "_/.:-".contains(c);
    line.split(|c: char| !is_name(c))
        .map(|t| t.trim_end_matches(['.', ':', ',', '-']).to_string())
        .filter(|t| !t.is_empty())
        .collect()
}

/// What makes a token a pattern, not a path: a wildcard, a placeholder, a brace list.
const PATTERN: &str = "*<{";

/// A file or folder path must exist (a pattern is not a path, nor a top folder alone).
fn check_file(root: &Path, token: &str) -> Option<String> {
    let top_alone = token.ends_with('/') && token.matches('/').count() == 1;
    if token.contains(|c| PATTERN.contains(c)) || top_alone {
        return None;
    }
    let path = token.split("::").next().unwrap_or(token);
    (!root.join(path).exists()).then(|| "no such file or folder".to_string())
}

/// A module path whose first segment is a workspace crate, or a module of one, must resolve: its
/// modules to files, its first item to a definition in the last file, the rest to names in it.
fn check_module(crates: &[(String, PathBuf)], token: &str) -> Option<String> {
    let segs: Vec<&str> = token.split("::").filter(|s| !s.is_empty()).collect();
    let first = *segs.first()?;
    if !first.chars().next()?.is_ascii_lowercase() {
        return None;
    }
    let starts: Vec<(PathBuf, &[&str])> = match crates.iter().find(|(n, _)| n == first) {
        Some((_, dir)) => vec![(dir.join("src"), &segs[1..])],
        // A path inside a crate (`monitor::stall`): any crate with that module.
        None => crates
            .iter()
            .map(|(_, d)| d.join("src"))
            .filter(|src| module_file(src, first).is_some())
            .map(|src| (src, &segs[..]))
            .collect(),
    };
    if starts.is_empty() {
        return None; // another crate's path (std, libc, iceoryx2, ...)
    }
    let mut why = None;
    for (src, rest) in starts {
        match resolve(&src, rest) {
            Ok(()) => return None,
            Err(e) => why = Some(e),
        }
    }
    why
}

/// `src/<name>.rs` or `src/<name>/mod.rs`, and the folder a submodule of it lives in.
fn module_file(dir: &Path, name: &str) -> Option<(PathBuf, PathBuf)> {
    let flat = dir.join(format!("{name}.rs"));
    let nested = dir.join(name).join("mod.rs");
    if flat.is_file() {
        Some((flat, dir.join(name)))
    } else if nested.is_file() {
        Some((nested, dir.join(name)))
    } else {
        None
    }
}

fn resolve(src: &Path, segs: &[&str]) -> Result<(), String> {
    let lib = ["lib.rs", "main.rs"]
        .iter()
        .map(|f| src.join(f))
        .find(|p| p.is_file());
    let (mut file, mut dir) = (lib, src.to_path_buf());
    let mut i = 0;
    while i < segs.len() {
        match module_file(&dir, segs[i]) {
            Some((f, d)) => {
                (file, dir) = (Some(f), d);
                i += 1;
            }
            None => break,
        }
    }
    let Some(file) = file else {
        return Err(format!("{} has no lib.rs", src.display()));
    };
    let Some(item) = segs.get(i) else {
        return Ok(());
    };
    let text = std::fs::read_to_string(&file).unwrap_or_default();
    if !defines(&text, item) && !reexported_by_glob(&text, &dir, src, item) {
        return Err(format!(
            "`{item}` is neither a module nor an item of {}",
            file.display()
        ));
    }
    match segs[i + 1..]
        .iter()
        .find(|s| !has_word(&text, s) && !defined_in_crate(src, s))
    {
        Some(s) => Err(format!("`{s}` is not named in {}", file.display())),
        None => Ok(()),
    }
}

/// The `pub use` statements of `text`, each whole (they may span lines).
fn reexports(text: &str) -> Vec<&str> {
    text.match_indices("pub use ")
        .map(|(i, _)| {
            let rest = &text[i..];
            &rest[..rest.find(';').unwrap_or(rest.len())]
        })
        .collect()
}

/// Whether a `pub use path::*;` of `text` brings in a module (a sibling in `dir`, or under the
/// crate's `src`) that defines `name`.
fn reexported_by_glob(text: &str, dir: &Path, src: &Path, name: &str) -> bool {
    reexports(text).iter().any(|stmt| {
        let Some(path) = stmt
            .strip_prefix("pub use ")
            .and_then(|p| p.trim().strip_suffix("::*"))
        else {
            return false;
        };
        let segs: Vec<&str> = path.split("::").filter(|s| *s != "self").collect();
        let (mut d, mut f) = match segs.first() {
            Some(&"crate") => (src.to_path_buf(), None),
            _ => (dir.to_path_buf(), None),
        };
        for seg in segs.iter().filter(|s| **s != "crate") {
            match module_file(&d, seg).or_else(|| module_file(src, seg)) {
                Some((file, sub)) => (f, d) = (Some(file), sub),
                None => return false,
            }
        }
        f.and_then(|f| std::fs::read_to_string(f).ok())
            .is_some_and(|t| defines(&t, name))
    })
}

/// Whether any file of the crate whose sources are `src` defines `name` (a method or a variant of
/// a type named before it may live beside the type).
fn defined_in_crate(src: &Path, name: &str) -> bool {
    fn walk(d: &Path, name: &str) -> bool {
        std::fs::read_dir(d)
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| {
                let p = e.path();
                if p.is_dir() {
                    walk(&p, name)
                } else {
                    p.extension().is_some_and(|x| x == "rs")
                        && std::fs::read_to_string(&p).is_ok_and(|t| has_word(&t, name))
                }
            })
    }
    walk(src, name)
}

/// Whether `text` defines or re-exports `name`.
fn defines(text: &str, name: &str) -> bool {
    const KINDS: [&str; 9] = [
        "fn ",
        "struct ",
        "enum ",
        "trait ",
        "type ",
        "const ",
        "static ",
        "mod ",
        "macro_rules! ",
    ];
    text.lines().any(|l| {
        let l = l.trim_start();
        KINDS.iter().any(|k| {
            l.split(k).skip(1).any(|rest| {
                rest.starts_with(name) && !ident_char(rest[name.len()..].chars().next())
            })
        })
    }) || reexports(text).iter().any(|stmt| has_word(stmt, name))
}

fn ident_char(c: Option<char>) -> bool {
    c.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Whether `name` occurs in `text` as a whole word.
fn has_word(text: &str, name: &str) -> bool {
    text.match_indices(name).any(|(i, _)| {
        !ident_char(text[..i].chars().next_back())
            && !ident_char(text[i + name.len()..].chars().next())
    })
}
