//! What the exec child prints, bounded: its lines are read up to [`MAX_LINE_BYTES`] and no
//! further, and the text of theirs that acr passes on (reasons, logs) is clipped to
//! [`MAX_REASON_BYTES`].

use std::io::{self, BufRead, BufReader, Read};
use std::sync::mpsc::Sender;

/// The longest line a child may print (its newline aside); a longer one ends the child as a
/// protocol error, read no further than this.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// The most of a child's own text (an `error`, a line that is not an answer) that acr passes on
/// in a reason or a log line; the rest is cut, with a marker saying how much.
pub const MAX_REASON_BYTES: usize = 512;

/// One line from the child, or why there is none. The child's output ends when the channel does.
#[derive(Debug)]
pub(super) enum Received {
    Line(String),
    /// A line longer than [`MAX_LINE_BYTES`]: nothing more is read.
    TooLong,
    /// Not UTF-8, or not readable.
    Unreadable,
}

/// Send the child's lines to `tx` until its output ends, a line is too long or unreadable, or
/// nobody listens.
pub(super) fn forward(output: impl Read, tx: &Sender<Received>) {
    let mut reader = BufReader::new(output);
    loop {
        let received = match read_line(&mut reader, MAX_LINE_BYTES) {
            Ok(None) => return,
            Ok(Some(Line::Whole(bytes))) => match String::from_utf8(bytes) {
                Ok(line) => Received::Line(line),
                Err(_) => Received::Unreadable,
            },
            Ok(Some(Line::TooLong)) => Received::TooLong,
            Err(_) => Received::Unreadable,
        };
        let more = matches!(received, Received::Line(_));
        if tx.send(received).is_err() || !more {
            return;
        }
    }
}

/// A line read, without its `\n` (or `\r\n`).
#[derive(Debug, PartialEq)]
pub(super) enum Line {
    Whole(Vec<u8>),
    /// Longer than the limit: read up to the limit (and a buffer's worth at most), no further.
    TooLong,
}

/// The next line of `reader`, at most `limit` bytes long; None at the end of the output. A last
/// line without a newline counts, as with [`BufRead::lines`].
pub(super) fn read_line(reader: &mut impl BufRead, limit: usize) -> io::Result<Option<Line>> {
    let mut line = Vec::new();
    loop {
        let available = match reader.fill_buf() {
            Ok(a) => a,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if available.is_empty() {
            return Ok((!line.is_empty()).then_some(Line::Whole(line)));
        }
        let (take, end) = match available.iter().position(|&b| b == b'\n') {
            Some(i) => (i, true),
            None => (available.len(), false),
        };
        if line.len() + take > limit {
            return Ok(Some(Line::TooLong));
        }
        line.extend_from_slice(&available[..take]);
        reader.consume(take + usize::from(end));
        if end {
            if line.last() == Some(&b'\r') {
                line.pop();
            }
            return Ok(Some(Line::Whole(line)));
        }
    }
}

/// `text` cut to [`MAX_REASON_BYTES`] on a char boundary, saying how much was cut.
pub(super) fn clip(text: &str) -> String {
    if text.len() <= MAX_REASON_BYTES {
        return text.to_string();
    }
    let mut end = MAX_REASON_BYTES;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… ({} more bytes cut)", &text[..end], text.len() - end)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An endless line, counting what was read of it.
    struct Endless {
        given: usize,
    }

    impl Read for Endless {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            buf.fill(b'x');
            self.given += buf.len();
            Ok(buf.len())
        }
    }

    #[test]
    fn a_line_past_the_limit_is_not_read_further() {
        let mut reader = BufReader::with_capacity(8192, Endless { given: 0 });
        assert_eq!(read_line(&mut reader, MAX_LINE_BYTES).unwrap(), Some(Line::TooLong));
        assert!(reader.get_ref().given <= MAX_LINE_BYTES + 8192, "read {} bytes", reader.get_ref().given);
    }

    #[test]
    fn lines_are_split_as_bufread_does() {
        let mut reader = BufReader::with_capacity(4, &b"ab\r\n\nabcdefghij\nlast"[..]);
        let mut lines = Vec::new();
        while let Some(line) = read_line(&mut reader, 10).unwrap() {
            lines.push(line);
        }
        let whole = |s: &str| Line::Whole(s.as_bytes().to_vec());
        assert_eq!(lines, [whole("ab"), whole(""), whole("abcdefghij"), whole("last")]);
        assert_eq!(read_line(&mut BufReader::new(&b"abcdefghijk\n"[..]), 10).unwrap(), Some(Line::TooLong));
    }

    #[test]
    fn clipped_text_ends_on_a_char_boundary_and_says_so() {
        assert_eq!(clip("short"), "short");
        // 2001 bytes, 512 falls inside an `é`: cut before it.
        let long = format!("a{}", "é".repeat(1000));
        let clipped = clip(&long);
        assert!(clipped.starts_with(&format!("a{}…", "é".repeat(255))), "{clipped}");
        assert!(clipped.ends_with("… (1490 more bytes cut)"), "{clipped}");
    }
}
