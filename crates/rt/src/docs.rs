//! Every binary's shell completions and man pages, generated from its own clap definition
//! (`clap_complete`, `clap_mangen`), so they cannot drift from `--help`: `BIN --completions SHELL`
//! writes the script to stdout, `BIN --man DIR` writes `DIR/BIN.1` and a page for each subcommand
//! (`DIR/BIN-SUB.1`). [`parse`] adds both options to the binary's command line and answers them.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use clap::{Arg, ArgAction, Command, Parser};

/// The options' help heading.
const HEADING: &str = "Documentation";

/// Why a page could not be written.
#[derive(Debug, thiserror::Error)]
pub enum DocsError {
    #[error("--man {0}: not a directory")]
    NotADirectory(PathBuf),
    #[error("--man: {0}: {1}")]
    Write(PathBuf, #[source] std::io::Error),
}

/// Parses the command line as `P`, with `--completions SHELL` and `--man DIR` added: given alone,
/// either writes what it says from `P`'s definition and exits (0, or 2 with the reason).
pub fn parse<P: Parser>() -> P {
    let argv: Vec<OsString> = std::env::args_os().collect();
    let name = argv
        .first()
        .and_then(|a| Path::new(a).file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| P::command().get_name().to_string());
    let cmd = with_docs(P::command(), &name);
    let alone: Vec<&str> = argv.iter().skip(1).filter_map(|a| a.to_str()).collect();
    match alone.as_slice() {
        ["--completions", shell] => std::process::exit(completions(cmd, shell)),
        ["--man", dir] => std::process::exit(match man(cmd, Path::new(dir)) {
            Ok(pages) => {
                for p in pages {
                    crate::outln!("{}", p.display());
                }
                0
            }
            Err(e) => {
                crate::say_always!("{name}: error: {e}");
                2
            }
        }),
        _ => {}
    }
    let matches = cmd.get_matches_from(argv);
    P::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
}

/// `cmd`, named `name`, with the two options (each only alone: see [`parse`]).
pub fn with_docs(cmd: Command, name: &str) -> Command {
    cmd.name(name.to_string())
        .bin_name(name.to_string())
        .arg(
            Arg::new("completions")
                .long("completions")
                .value_name("SHELL")
                .value_parser(clap::value_parser!(clap_complete::Shell))
                .action(ArgAction::Set)
                .exclusive(true)
                .help_heading(HEADING)
                .help("Writes this binary's shell completions to stdout (bash, zsh, fish, elvish, powershell), and exits"),
        )
        .arg(
            Arg::new("man")
                .long("man")
                .value_name("DIR")
                .value_parser(clap::value_parser!(PathBuf))
                .action(ArgAction::Set)
                .exclusive(true)
                .help_heading(HEADING)
                .help("Writes this binary's man pages into DIR (BIN.1, and BIN-SUB.1 for each subcommand; an existing file is refused), and exits"),
        )
}

/// Writes `cmd`'s completions for `shell` to stdout: the exit code.
fn completions(mut cmd: Command, shell: &str) -> i32 {
    let name = cmd.get_name().to_string();
    let Ok(shell) = shell.parse::<clap_complete::Shell>() else {
        crate::say_always!(
            "{name}: error: --completions {shell:?}: not a shell (bash, zsh, fish, elvish, powershell)"
        );
        return 2;
    };
    let mut out = Vec::new();
    clap_complete::generate(shell, &mut cmd, name, &mut out);
    crate::out!("{}", String::from_utf8_lossy(&out));
    0
}

/// Writes `cmd`'s man page and one per subcommand (recursively, `help` left out) into `dir`, each a
/// new file (one there already, or a symlink, is refused): the pages written.
pub fn man(cmd: Command, dir: &Path) -> Result<Vec<PathBuf>, DocsError> {
    if !std::fs::symlink_metadata(dir).is_ok_and(|m| m.is_dir()) {
        return Err(DocsError::NotADirectory(dir.to_path_buf()));
    }
    let mut written = Vec::new();
    let mut todo = vec![cmd];
    while let Some(mut c) = todo.pop() {
        c.build();
        let name = c.get_name().to_string();
        for sub in c.get_subcommands().filter(|s| s.get_name() != "help") {
            let full = format!("{name}-{}", sub.get_name());
            todo.push(
                sub.clone()
                    .name(full.clone())
                    .bin_name(full.replace('-', " ")),
            );
        }
        let path = dir.join(format!("{name}.1"));
        let fail = |e| DocsError::Write(path.clone(), e);
        let mut page = Vec::new();
        clap_mangen::Man::new(c).render(&mut page).map_err(fail)?;
        write_new(&path, &page).map_err(fail)?;
        written.push(path);
    }
    Ok(written)
}

/// `bytes` into the new file `path` (O_EXCL: nothing there is followed or overwritten).
fn write_new(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write as _;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)?;
    f.write_all(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory as _;

    #[derive(Parser, Debug)]
    #[command(about = "a test binary")]
    struct Cli {
        #[command(subcommand)]
        cmd: Sub,
    }

    #[derive(clap::Subcommand, Debug)]
    enum Sub {
        /// Runs.
        Run {
            /// How long.
            #[arg(long)]
            duration: Option<f64>,
        },
    }

    #[test]
    fn pages_are_written_for_the_binary_and_each_subcommand_and_never_over_a_file() {
        let dir = std::env::temp_dir().join(format!("rt-docs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir(&dir).unwrap();
        let pages = man(with_docs(Cli::command(), "tb"), &dir).unwrap();
        let names: Vec<_> = pages
            .iter()
            .map(|p| p.file_name().unwrap().to_owned())
            .collect();
        assert_eq!(names, ["tb.1", "tb-run.1"]);
        let run = std::fs::read_to_string(dir.join("tb-run.1")).unwrap();
        assert!(run.starts_with(".ie") || run.contains(".TH"), "{run}");
        assert!(run.contains("duration"), "{run}");
        let top = std::fs::read_to_string(dir.join("tb.1")).unwrap();
        assert!(top.contains("completions"), "{top}");
        assert!(matches!(
            man(with_docs(Cli::command(), "tb"), &dir),
            Err(DocsError::Write(..))
        ));
        assert!(matches!(
            man(Cli::command(), &dir.join("tb.1")),
            Err(DocsError::NotADirectory(_))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
