//! Text from a file another user may have written (a report, a recording, a path), made safe for a
//! terminal before any binary prints it: a control character (an escape sequence that sets the
//! window's title or clears the screen, a carriage return that overwrites what was printed, a bell),
//! a C1 control and a bidirectional override are printed escaped (`\u{1b}`), and a field is cut at
//! [`FIELD_CHARS`] characters, so what is printed stays as large as what it says.

use std::borrow::Cow;

/// The most characters of one field printed (the rest is said to be cut).
pub const FIELD_CHARS: usize = 256;

/// Whether `c` could act on a terminal instead of being shown: C0 and C1 controls, DEL, and the
/// Unicode controls that reorder or hide text.
fn acts(c: char) -> bool {
    c.is_control()
        || matches!(c, '\u{200b}'..='\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}')
}

/// `s` with every character that acts on a terminal escaped, but those of `keep`.
fn escaped<'a>(s: &'a str, keep: &[char]) -> Cow<'a, str> {
    if !s.chars().any(|c| acts(c) && !keep.contains(&c)) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        if acts(c) && !keep.contains(&c) {
            out.extend(c.escape_unicode());
        } else {
            out.push(c);
        }
    }
    Cow::Owned(out)
}

/// One field of a report or a recording (a run id, a preset, an outcome, a path), for one line of a
/// terminal: every acting character escaped, at most [`FIELD_CHARS`] characters.
pub fn field(s: &str) -> Cow<'_, str> {
    let cut = s.char_indices().nth(FIELD_CHARS).map(|(i, _)| i);
    match cut {
        Some(i) => Cow::Owned(format!(
            "{}... ({} characters more)",
            escaped(&s[..i], &[]),
            s[i..].chars().count()
        )),
        None => escaped(s, &[]),
    }
}

/// A message of several lines (an error that quotes a path or a file): every acting character
/// escaped but the line breaks and tabs.
pub fn lines(s: &str) -> Cow<'_, str> {
    escaped(s, &['\n', '\t'])
}

/// `n` things, in words: "1 tick", "2 ticks" (`one` is the singular; the plural adds an s).
pub fn count(n: u64, one: &str) -> String {
    match n {
        1 => format!("1 {one}"),
        _ => format!("{n} {one}s"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_escape_sequence_is_printed_escaped_and_plain_text_is_untouched() {
        let hostile = "default\u{1b}]0;PWNED\u{7}\u{1b}[2J";
        assert_eq!(field(hostile), "default\\u{1b}]0;PWNED\\u{7}\\u{1b}[2J");
        assert!(matches!(field("default"), Cow::Borrowed("default")));
        assert_eq!(field("a\rb\nc"), "a\\u{d}b\\u{a}c");
        assert_eq!(lines("a\nb\u{9b}c\td"), "a\nb\\u{9b}c\td");
        assert_eq!(field("x\u{202e}y"), "x\\u{202e}y");
        assert_eq!(field("Fünf Grad"), "Fünf Grad");
    }

    #[test]
    fn a_huge_field_is_cut() {
        let long = "a".repeat(10_000);
        let f = field(&long);
        assert!(f.len() < 400, "{}", f.len());
        assert!(f.ends_with("(9744 characters more)"), "{f}");
    }
}
