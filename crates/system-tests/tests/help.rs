//! Honest help: every option and argument of every binary and of each of its subcommands says what it
//! is in `--help` (an option with only its default, or an argument with nothing beside it, is found);
//! a negative duration gets the range message, not clap's "unexpected argument"; every binary writes
//! its shell completions and its man pages (`--completions SHELL`, `--man DIR`).

mod common;

use std::process::Command;

use common::bin_dir;

/// Every binary a user runs (`shm-racer` is the tests' own stand-in for a hostile user, not one).
const BINARIES: [&str; 12] = [
    "supervisor",
    "simulate",
    "stack-bench",
    "stack-plot",
    "stack-tools",
    "stack-fleet",
    "plant-proc",
    "controller-proc",
    "estimator-proc",
    "bridge-proc",
    "live-proc",
    "ipc-ping",
];

/// `bin ARGS --help`'s stdout.
fn help(bin: &str, args: &[&str]) -> String {
    let out = Command::new(bin_dir().join(bin))
        .args(args)
        .arg("--help")
        .output()
        .unwrap_or_else(|e| panic!("{bin}: {e}"));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The lines of a `--help` section ("Options:", "Arguments:", "Commands:").
fn section<'a>(text: &'a str, name: &str) -> Vec<&'a str> {
    let mut lines = text.lines().skip_while(|l| *l != name).skip(1);
    let mut out = Vec::new();
    for l in lines.by_ref() {
        if l.is_empty() {
            break;
        }
        out.push(l);
    }
    out
}

/// The options and arguments of one help text that say nothing of themselves: no help beside them
/// (after two spaces), nor on the lines below them (clap's layout for long help, more indented).
fn undocumented(text: &str) -> Vec<String> {
    let indent = |l: &str| l.len() - l.trim_start().len();
    // clap's `[default: ..]` and `[possible values: ..]` wrapped onto a line of their own belong to
    // the item above; any other `[..]` is an optional argument.
    let is_note = |t: &str| t.starts_with("[default:") || t.starts_with("[possible values:");
    let is_item =
        |t: &str| (t.starts_with('-') || t.starts_with('<') || t.starts_with('[')) && !is_note(t);
    let mut bad = Vec::new();
    for lines in [section(text, "Options:"), section(text, "Arguments:")] {
        for (i, l) in lines.iter().enumerate() {
            let t = l.trim_start();
            if !is_item(t) {
                continue;
            }
            let beside = t.split_once("  ").map_or("", |(_, h)| h.trim());
            let below = lines.get(i + 1).is_some_and(|n| {
                let n_t = n.trim_start();
                indent(n) > indent(l) && !is_item(n_t) && !is_note(n_t)
            });
            let said = !(beside.is_empty() || beside.starts_with('[')) || below;
            if !said {
                bad.push(t.to_string());
            }
        }
    }
    bad
}

#[test]
fn every_option_and_argument_of_every_binary_has_its_help() {
    let mut bad = Vec::new();
    for bin in BINARIES {
        let top = help(bin, &[]);
        assert!(!top.is_empty(), "{bin} --help printed nothing");
        bad.extend(
            undocumented(&top)
                .into_iter()
                .map(|l| format!("{bin}: {l}")),
        );
        for cmd in section(&top, "Commands:") {
            let name = cmd.split_whitespace().next().unwrap_or("");
            if name == "help" || name.is_empty() {
                continue;
            }
            let text = help(bin, &[name]);
            bad.extend(
                undocumented(&text)
                    .into_iter()
                    .map(|l| format!("{bin} {name}: {l}")),
            );
        }
    }
    assert!(bad.is_empty(), "options without help:\n{}", bad.join("\n"));
}

#[test]
fn a_negative_duration_gets_the_range_message() {
    for (bin, args) in [("supervisor", &["run"][..]), ("simulate", &[][..])] {
        let out = Command::new(bin_dir().join(bin))
            .args(args)
            .args(["--duration", "-1"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bin}: {err}");
        assert!(
            err.contains("`--duration`: must be a number of seconds within"),
            "{bin}: {err}"
        );
    }
}

/// The subcommands `bin --help` lists (`help` left out).
fn subcommands(bin: &str) -> Vec<String> {
    (section(&help(bin, &[]), "Commands:").iter())
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| *n != "help")
        .map(str::to_string)
        .collect()
}

#[test]
fn every_binary_writes_its_completions_and_its_man_pages() {
    let dir = std::env::temp_dir().join(format!("help-man-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir(&dir).unwrap();
    for bin in BINARIES {
        for shell in ["bash", "zsh", "fish"] {
            let out = Command::new(bin_dir().join(bin))
                .args(["--completions", shell])
                .output()
                .unwrap();
            let script = String::from_utf8_lossy(&out.stdout);
            assert_eq!(out.status.code(), Some(0), "{bin} {shell}");
            assert!(
                script.contains(bin) && script.contains("help"),
                "{bin} {shell}"
            );
        }
        let out = Command::new(bin_dir().join(bin))
            .arg("--man")
            .arg(&dir)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0), "{bin}");
        let page = std::fs::read_to_string(dir.join(format!("{bin}.1"))).unwrap();
        assert!(
            page.contains(".TH") && page.contains("\\-\\-completions"),
            "{bin}"
        );
        for sub in subcommands(bin) {
            let page = dir.join(format!("{bin}-{sub}.1"));
            assert!(page.is_file(), "{bin} {sub}: no {}", page.display());
        }
        // Never over a page that is there (nor through a symlink put in its place).
        let again = Command::new(bin_dir().join(bin))
            .arg("--man")
            .arg(&dir)
            .output()
            .unwrap();
        assert_eq!(again.status.code(), Some(2), "{bin}");
        assert!(String::from_utf8_lossy(&again.stderr).contains("File exists"));
    }
    let bad = Command::new(bin_dir().join("supervisor"))
        .args(["--completions", "nosh"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a shell"));
    std::fs::remove_dir_all(&dir).unwrap();
}
