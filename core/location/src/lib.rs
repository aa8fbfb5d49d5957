//! Positions in text files, as people read them: every priostack error about
//! a file's content (stack, scene, skin and ToF calibration, task
//! parameters, URDF) names `file:line:column` through this one type.
//!
//! Lines and columns are 1-based and the column counts characters, not bytes,
//! so a message points where an editor puts the cursor even after a
//! non-ASCII comment. A byte order mark at the start of a file is not a
//! character an editor shows, so it is not counted; `\r\n` line ends count
//! as one line end.

#![deny(missing_docs)]

use std::fmt;
use std::path::PathBuf;

/// A position in a text file (or the whole file, when `line` is 0).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Location {
    /// The file as the user named it.
    pub file: PathBuf,
    /// 1-based line; 0 when the problem concerns the whole file.
    pub line: usize,
    /// 1-based column in characters; 0 with `line` 0.
    pub column: usize,
}

impl Location {
    /// The position of byte `offset` of `text`, the content of `file`
    /// (see [`line_col`] for offsets past the end or inside a character).
    pub fn at(file: impl Into<PathBuf>, text: &str, offset: usize) -> Location {
        let (line, column) = line_col(text, offset);
        Location {
            file: file.into(),
            line,
            column,
        }
    }

    /// The whole file, for problems without a position (unreadable file,
    /// missing key of the root table).
    pub fn file(file: impl Into<PathBuf>) -> Location {
        Location {
            file: file.into(),
            line: 0,
            column: 0,
        }
    }

    /// `Some((line, column))`, or `None` for a whole-file location.
    pub fn line_col(&self) -> Option<(usize, usize)> {
        (self.line > 0).then_some((self.line, self.column))
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line_col() {
            Some((line, column)) => write!(f, "{}:{line}:{column}", self.file.display()),
            None => write!(f, "{}", self.file.display()),
        }
    }
}

/// 1-based `(line, column)` of byte `offset` in `text`, the column in
/// characters. Offsets past the end map to the end; an offset inside a
/// multi-byte character maps to that character. A leading byte order mark
/// is not counted.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let line = before.bytes().filter(|&b| b == b'\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let mut column = before[line_start..].chars().count() + 1;
    if line == 1 && before.starts_with('\u{feff}') {
        column -= 1;
    }
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_lines_from_one_and_columns_in_characters() {
        let t = "ab\ncd\né=1\n";
        assert_eq!(line_col(t, 0), (1, 1));
        assert_eq!(line_col(t, 2), (1, 3), "the newline itself");
        assert_eq!(line_col(t, 3), (2, 1));
        // `é` is two bytes: `=` is the second character of line 3.
        assert_eq!(line_col(t, 8), (3, 2));
        // Inside `é`: that character.
        assert_eq!(line_col(t, 7), (3, 1));
        assert_eq!(line_col(t, 1000), (4, 1), "past the end: the end");
    }

    #[test]
    fn a_value_after_a_non_ascii_comment_is_found_where_an_editor_shows_it() {
        let t = "# ÜNICODE — ✓ comment\nkey = \"value\"\n# ⚠\nbad = 1\n";
        let at = t.find("bad").unwrap();
        assert_eq!(line_col(t, at), (4, 1));
        let v = t.find("\"value\"").unwrap();
        assert_eq!(line_col(t, v), (2, 7));
        let mid = t.find("✓").unwrap();
        assert_eq!(line_col(t, mid), (1, 13));
    }

    #[test]
    fn crlf_and_bom() {
        let t = "\u{feff}a = 1\r\nb = 2\r\n";
        assert_eq!(line_col(t, t.find('a').unwrap()), (1, 1), "BOM not counted");
        assert_eq!(line_col(t, t.find('b').unwrap()), (2, 1));
        assert_eq!(line_col(t, t.find('2').unwrap()), (2, 5));
    }

    #[test]
    fn display_names_file_line_column_or_only_the_file() {
        let l = Location::at("s.toml", "x\ny", 2);
        assert_eq!(l.to_string(), "s.toml:2:1");
        assert_eq!(Location::file("s.toml").to_string(), "s.toml");
        assert_eq!(Location::file("s.toml").line_col(), None);
    }
}
