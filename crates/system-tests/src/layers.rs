//! The supervisor's layers (docs/ARCHITECTURE.md, "The supervisor's layers"), held against its imports:
//! a file may name `crate::<module>` only for its own module or one on a lower floor. Comments are
//! not imports and are skipped; `main.rs` and `lib.rs` stand above every floor.

use std::path::Path;

/// The floors, top down: each module of `crates/supervisor/src` and its height.
pub const FLOORS: [(&str, u8); 7] = [
    ("run", 5),
    ("report", 4),
    ("monitor", 3),
    ("launch", 2),
    ("record", 2),
    ("stack", 1),
    ("output", 1),
];

/// One import that runs up (or sideways, to another module of the same floor).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UpImport {
    pub file: String,
    pub line: usize,
    pub from: String,
    pub to: String,
}

impl std::fmt::Display for UpImport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{}: {} uses crate::{}, which is not below it",
            self.file, self.line, self.from, self.to
        )
    }
}

fn floor(module: &str) -> Option<u8> {
    FLOORS.iter().find(|(m, _)| *m == module).map(|(_, f)| *f)
}

/// The imports of `text`, a file of module `from`, that do not run down.
pub fn check_text(file: &str, from: &str, text: &str) -> Vec<UpImport> {
    let Some(own) = floor(from) else {
        return Vec::new();
    };
    let mut up = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("//") {
            continue;
        }
        for (at, _) in line.match_indices("crate::") {
            let before = line[..at].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                continue; // `my_crate::`, not `crate::`
            }
            let to: String = line[at + 7..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            let Some(theirs) = floor(&to) else { continue };
            if to != from && theirs >= own {
                up.push(UpImport {
                    file: file.to_string(),
                    line: i + 1,
                    from: from.to_string(),
                    to,
                });
            }
        }
    }
    up
}

/// Every import of the supervisor's sources under `src` that does not run down.
pub fn check_supervisor(src: &Path) -> Vec<UpImport> {
    let mut up = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|x| x != "rs") {
                continue;
            }
            let rel = path.strip_prefix(src).unwrap_or(&path);
            let first = rel.components().next();
            let module = first
                .and_then(|c| c.as_os_str().to_str())
                .map(|s| s.trim_end_matches(".rs").to_string())
                .unwrap_or_default();
            let text = std::fs::read_to_string(&path).unwrap_or_default();
            up.extend(check_text(&rel.display().to_string(), &module, &text));
        }
    }
    up.sort_by(|a, b| (&a.file, a.line).cmp(&(&b.file, b.line)));
    up
}
