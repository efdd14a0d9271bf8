//! Where a BVH text is wrong: a [`ParseError`] at a [`Location`].

use std::fmt;

/// A position in a text input: 1-based line and column (column counts bytes from the line start).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Location {
    /// 1-based line number.
    pub line: usize,
    /// 1-based column number (bytes from the start of the line, plus one).
    pub column: usize,
}

impl Location {
    /// Computes the line and column of byte offset `pos` in `text` (LF, CRLF and lone CR all end a line).
    pub fn of_offset(text: &[u8], pos: usize) -> Location {
        let pos = pos.min(text.len());
        let mut line = 1;
        let mut line_start = 0;
        let mut i = 0;
        while i < pos {
            match text[i] {
                b'\n' => {
                    line += 1;
                    line_start = i + 1;
                }
                b'\r' => {
                    if i + 1 < text.len() && text[i + 1] == b'\n' {
                        if i + 1 < pos {
                            i += 1;
                        } else {
                            // pos points at the LF of a CRLF: still on this line
                            break;
                        }
                    }
                    line += 1;
                    line_start = i + 1;
                }
                _ => {}
            }
            i += 1;
        }
        Location {
            line,
            column: pos - line_start + 1,
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}, column {}", self.line, self.column)
    }
}

/// A BVH syntax or consistency error at a location in the text.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{location}: {message}")]
pub struct ParseError {
    /// Where the problem is.
    pub location: Location,
    /// What is wrong, in words a user can act on.
    pub message: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_map_to_lines_for_every_line_ending() {
        let text = b"ab\ncd\r\nef\rgh";
        let at = |p| Location::of_offset(text, p);
        assert_eq!(at(0), Location { line: 1, column: 1 });
        assert_eq!(at(1), Location { line: 1, column: 2 });
        assert_eq!(at(3), Location { line: 2, column: 1 });
        assert_eq!(at(5), Location { line: 2, column: 3 }); // the CR of CRLF
        assert_eq!(at(6), Location { line: 2, column: 4 }); // the LF of CRLF
        assert_eq!(at(7), Location { line: 3, column: 1 });
        assert_eq!(at(10), Location { line: 4, column: 1 });
        assert_eq!(at(99), Location { line: 4, column: 3 });
    }
}
