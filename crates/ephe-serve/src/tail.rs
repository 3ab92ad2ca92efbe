//! Incremental reading of a JSON-lines file that another process appends to (a journal,
//! a loop's log): each [`Tail::poll`] reads only the bytes added since the last one.
//!
//! - A last line without its newline (being written, or torn by a crash) is held back
//!   until its newline arrives; it is never parsed half-written.
//! - A line that is not a JSON object is skipped and counted ([`Tail::garbage`]), with the
//!   first such line kept for the page's warning.
//! - A file that shrank, or was replaced (another inode), is read again from the start:
//!   the poll says so ([`Polled::reset`]), so the reader drops what it had.
//! - A large file is not read whole: the first poll starts [`INITIAL_WINDOW`] bytes before
//!   its end, at the next line start, and [`Tail::skipped_bytes`] says how much was left
//!   out. Later polls read at most [`MAX_READ`] new bytes each, so one poll stays short.
//!
//! The file is only ever opened read-only.

use serde_json::Value;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// How much of the end of a file the first poll reads (8 MiB: some 10^4 generations of a
/// drive journal with a few dozen candidates of a few dozen parameters).
pub const INITIAL_WINDOW: u64 = 8 << 20;

/// The most new bytes one poll reads; the rest waits for the next poll.
pub const MAX_READ: u64 = 16 << 20;

/// The longest line kept: a longer one is dropped as garbage (without holding its bytes).
pub const MAX_LINE: usize = 8 << 20;

/// What one poll found.
#[derive(Debug, Default)]
pub struct Polled {
    /// The file was truncated or replaced since the last poll: `records` start again from
    /// its beginning (or its window), and what was read before must be dropped.
    pub reset: bool,
    /// The complete new records, in file order.
    pub records: Vec<Value>,
}

/// A JSON-lines file read incrementally; see the module documentation.
#[derive(Debug)]
pub struct Tail {
    path: PathBuf,
    identity: Option<Identity>,
    offset: u64,
    partial: Vec<u8>,
    /// Dropping the rest of an over-long line, up to its newline.
    skipping: bool,
    /// Bytes at the start of the file that were never read (see [`INITIAL_WINDOW`]).
    pub skipped_bytes: u64,
    /// Lines that were not JSON objects, since the last reset.
    pub garbage: u64,
    /// The first garbage line (cut to 200 characters).
    pub first_garbage: Option<String>,
}

/// What tells one file from another of the same name: device and inode (and, where those
/// do not exist, nothing, so only a shrink is seen).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Identity {
    dev: u64,
    ino: u64,
}

#[cfg(unix)]
fn identity(meta: &std::fs::Metadata) -> Option<Identity> {
    use std::os::unix::fs::MetadataExt;
    Some(Identity {
        dev: meta.dev(),
        ino: meta.ino(),
    })
}

#[cfg(not(unix))]
fn identity(_: &std::fs::Metadata) -> Option<Identity> {
    None
}

impl Tail {
    /// A tail of `path`; nothing is read until [`poll`](Tail::poll).
    pub fn new(path: impl Into<PathBuf>) -> Tail {
        Tail {
            path: path.into(),
            identity: None,
            offset: 0,
            partial: Vec::new(),
            skipping: false,
            skipped_bytes: 0,
            garbage: 0,
            first_garbage: None,
        }
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes of an incomplete last line held back (0 when the file ends with a newline).
    pub fn held_back(&self) -> usize {
        self.partial.len()
    }

    fn restart(&mut self) {
        self.offset = 0;
        self.partial.clear();
        self.skipping = false;
        self.skipped_bytes = 0;
        self.garbage = 0;
        self.first_garbage = None;
    }

    /// Reads what was appended since the last poll.
    ///
    /// # Errors
    /// The operating system's error when the file cannot be opened or read (a deleted file
    /// gives `NotFound`); the tail keeps its position, so a later poll goes on.
    pub fn poll(&mut self) -> std::io::Result<Polled> {
        let mut polled = Polled::default();
        let mut file = std::fs::File::open(&self.path)?;
        let meta = file.metadata()?;
        let len = meta.len();
        let id = identity(&meta);
        let first = self.identity.is_none() && self.offset == 0 && self.skipped_bytes == 0;
        if (self.identity.is_some() && id != self.identity) || len < self.offset {
            self.restart();
            polled.reset = true;
        }
        self.identity = id;
        if (first || polled.reset) && len > INITIAL_WINDOW {
            // Start inside the file: the bytes up to the next newline are a partial line.
            self.offset = len - INITIAL_WINDOW;
            self.skipped_bytes = self.offset;
            self.skipping = true;
        }
        if len == self.offset {
            return Ok(polled);
        }
        file.seek(SeekFrom::Start(self.offset))?;
        let want = (len - self.offset).min(MAX_READ);
        let mut buf = Vec::with_capacity(want as usize);
        file.take(want).read_to_end(&mut buf)?;
        self.offset += buf.len() as u64;
        self.feed(&buf, &mut polled.records);
        Ok(polled)
    }

    /// Splits `bytes` into lines, keeping an incomplete last one for the next call.
    fn feed(&mut self, mut bytes: &[u8], out: &mut Vec<Value>) {
        while let Some(nl) = bytes.iter().position(|&b| b == b'\n') {
            let (line, rest) = bytes.split_at(nl);
            bytes = &rest[1..];
            if self.skipping {
                self.skipping = false;
                self.partial.clear();
                continue;
            }
            if self.partial.is_empty() {
                self.line(line, out);
            } else {
                let mut whole = std::mem::take(&mut self.partial);
                whole.extend_from_slice(line);
                self.line(&whole, out);
            }
        }
        if self.skipping {
            return;
        }
        if self.partial.len() + bytes.len() > MAX_LINE {
            self.partial.clear();
            self.skipping = true;
            self.note_garbage(b"(a line longer than 8 MiB)");
        } else {
            self.partial.extend_from_slice(bytes);
        }
    }

    fn line(&mut self, line: &[u8], out: &mut Vec<Value>) {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        if line.iter().all(u8::is_ascii_whitespace) {
            return;
        }
        match serde_json::from_slice::<Value>(line) {
            Ok(v @ Value::Object(_)) => out.push(v),
            _ => self.note_garbage(line),
        }
    }

    fn note_garbage(&mut self, line: &[u8]) {
        self.garbage += 1;
        if self.first_garbage.is_none() {
            let text = String::from_utf8_lossy(line);
            self.first_garbage = Some(text.chars().take(200).collect());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn append(path: &Path, bytes: &[u8]) {
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .unwrap();
        f.write_all(bytes).unwrap();
    }

    fn gens(p: &Polled) -> Vec<u64> {
        p.records
            .iter()
            .map(|r| r["generation"].as_u64().unwrap())
            .collect()
    }

    #[test]
    fn reads_only_new_lines_and_holds_back_a_torn_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.jsonl");
        append(
            &path,
            b"{\"generation\": 0}\n{\"generation\": 1}\n{\"genera",
        );
        let mut tail = Tail::new(&path);
        let p = tail.poll().unwrap();
        assert_eq!(gens(&p), [0, 1]);
        assert!(!p.reset);
        assert_eq!(tail.held_back(), 8);
        assert!(gens(&tail.poll().unwrap()).is_empty());
        append(&path, b"tion\": 2}\n");
        assert_eq!(gens(&tail.poll().unwrap()), [2]);
        assert_eq!((tail.held_back(), tail.garbage), (0, 0));
    }

    #[test]
    fn skips_and_counts_garbage() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.jsonl");
        append(
            &path,
            b"{\"generation\": 0}\nnot json\n[1, 2]\n\n{\"generation\": 1}\n",
        );
        let mut tail = Tail::new(&path);
        assert_eq!(gens(&tail.poll().unwrap()), [0, 1]);
        assert_eq!(tail.garbage, 2);
        assert_eq!(tail.first_garbage.as_deref(), Some("not json"));
    }

    #[test]
    fn truncation_and_replacement_start_over() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.jsonl");
        append(&path, b"{\"generation\": 0}\n{\"generation\": 1}\n");
        let mut tail = Tail::new(&path);
        assert_eq!(gens(&tail.poll().unwrap()), [0, 1]);
        // Truncated and rewritten shorter.
        std::fs::write(&path, b"{\"generation\": 7}\n").unwrap();
        let p = tail.poll().unwrap();
        assert!(p.reset);
        assert_eq!(gens(&p), [7]);
        // Replaced atomically by a longer file (a new inode).
        let tmp = dir.path().join("tmp");
        std::fs::write(
            &tmp,
            b"{\"generation\": 8}\n{\"generation\": 9}\n{\"generation\": 10}\n",
        )
        .unwrap();
        std::fs::rename(&tmp, &path).unwrap();
        let p = tail.poll().unwrap();
        assert!(p.reset);
        assert_eq!(gens(&p), [8, 9, 10]);
        // Deleted: an error, and the tail goes on when it is back.
        std::fs::remove_file(&path).unwrap();
        assert!(tail.poll().is_err());
        append(&path, b"{\"generation\": 11}\n");
        let p = tail.poll().unwrap();
        assert!(p.reset);
        assert_eq!(gens(&p), [11]);
    }

    #[test]
    fn a_large_file_is_read_from_its_window() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.jsonl");
        let line =
            b"{\"generation\": 1, \"pad\": \"xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx\"}\n";
        let mut text = Vec::new();
        while (text.len() as u64) < 2 * INITIAL_WINDOW {
            text.extend_from_slice(line);
        }
        std::fs::write(&path, &text).unwrap();
        let mut tail = Tail::new(&path);
        let p = tail.poll().unwrap();
        let n = p.records.len();
        assert!(
            n > 0 && (n as u64) <= INITIAL_WINDOW / line.len() as u64,
            "{n}"
        );
        assert_eq!(
            tail.garbage, 0,
            "the cut first line is dropped, not garbage"
        );
        assert_eq!(tail.skipped_bytes, text.len() as u64 - INITIAL_WINDOW);
    }

    use proptest::prelude::*;

    proptest! {
        /// However the bytes arrive (cut anywhere, mid-line included), the records read
        /// are those of one read of the whole file, and garbage never panics.
        #[test]
        fn records_do_not_depend_on_how_the_bytes_arrive(
            lines in proptest::collection::vec(
                prop_oneof![
                    (0u64..1000).prop_map(|g| format!("{{\"generation\": {g}}}")),
                    "[ -~]{0,30}",
                ],
                0..30,
            ),
            cuts in proptest::collection::vec(0usize..2000, 0..8),
        ) {
            let text = lines.join("\n") + "\n";
            let bytes = text.as_bytes();
            let dir = tempfile::tempdir().unwrap();
            let whole_path = dir.path().join("whole.jsonl");
            std::fs::write(&whole_path, bytes).unwrap();
            let mut whole = Tail::new(&whole_path);
            let expected = whole.poll().unwrap().records;
            let path = dir.path().join("j.jsonl");
            std::fs::write(&path, b"").unwrap();
            let mut tail = Tail::new(&path);
            let mut got = tail.poll().unwrap().records;
            let mut cuts: Vec<usize> = cuts.into_iter().map(|c| c.min(bytes.len())).collect();
            cuts.sort_unstable();
            let mut at = 0;
            for c in cuts.into_iter().chain([bytes.len()]) {
                append(&path, &bytes[at..c]);
                at = c;
                got.extend(tail.poll().unwrap().records);
            }
            prop_assert_eq!(got, expected);
            prop_assert_eq!(tail.garbage, whole.garbage);
            prop_assert_eq!(tail.held_back(), 0);
        }
    }

    #[test]
    fn an_over_long_line_is_dropped_without_being_held() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.jsonl");
        let mut tail = Tail::new(&path);
        // Opened while small (a large file would be read from its window instead).
        append(&path, b"{\"generation\": 2}\n");
        assert_eq!(gens(&tail.poll().unwrap()), [2]);
        append(&path, &vec![b'x'; MAX_LINE + 10]);
        assert!(tail.poll().unwrap().records.is_empty());
        assert_eq!((tail.held_back(), tail.garbage), (0, 1));
        append(&path, b"xx\n{\"generation\": 3}\n");
        assert_eq!(gens(&tail.poll().unwrap()), [3]);
    }
}
