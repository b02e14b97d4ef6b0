//! The `simulate results` command: print the generated block, write it into a file, or check one.

use std::io::Write as _;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::Path;
use std::process::ExitCode;

use crate::results;

/// Runs the command: prints the block, or writes it into `write`, or checks `check` against it.
pub fn run(write: Option<&Path>, check: Option<&Path>) -> ExitCode {
    let Some(path) = write.or(check) else {
        print!("{}", results::render());
        return ExitCode::SUCCESS;
    };
    let text = match robot_config::untrusted::read_text(path, robot_config::untrusted::REPORT_LIMIT)
    {
        Ok(t) => t,
        Err(e) => {
            rt::error!("error: reading {}: {e}", path.display());
            return ExitCode::from(2);
        }
    };
    let published = match results::published_block(&text) {
        Ok(b) => b.to_string(),
        Err(e) => {
            rt::error!("error: {}: {e}", path.display());
            return ExitCode::from(2);
        }
    };
    let block = results::render();
    if check.is_some() {
        return match first_difference(&published, &block) {
            None => {
                rt::outln!("{}: every lockstep figure is the binary's", path.display());
                ExitCode::SUCCESS
            }
            Some((line, was, is)) => {
                rt::say!(
                    "{}: the lockstep block differs from the binary's at its line {line}:\n  \
                     published: {was}\n  computed:  {is}\n\
                     (regenerate: ./target/release/simulate results --write {})",
                    path.display(),
                    path.display()
                );
                ExitCode::from(1)
            }
        };
    }
    let new = results::replace_block(&text, &block).expect("the block was found above");
    match write_nofollow(path, &new) {
        Ok(()) => {
            rt::outln!("wrote the lockstep block into {}", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            rt::error!("error: writing {}: {e}", path.display());
            ExitCode::from(1)
        }
    }
}

/// The first line (1-based) where `a` and `b` differ, with both lines.
pub fn first_difference(a: &str, b: &str) -> Option<(usize, String, String)> {
    let (mut la, mut lb) = (a.lines(), b.lines());
    for n in 1.. {
        match (la.next(), lb.next()) {
            (None, None) => return None,
            (x, y) if x == y => continue,
            (x, y) => {
                return Some((
                    n,
                    x.unwrap_or("(end)").to_string(),
                    y.unwrap_or("(end)").to_string(),
                ));
            }
        }
    }
    None
}

/// Overwrites the regular file at `path` (already read through the no-symlink rule) without
/// following a symlink planted since.
fn write_nofollow(path: &Path, text: &str) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .truncate(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}
