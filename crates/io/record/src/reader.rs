//! Reading a recording back: its parts in order, their messages, their metadata.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::sans_io::LinearReaderOptions;
use prost::Message;

use crate::scan::{scan_part, visit_parts, Buffers, MessageRef, Out, Stop};
use crate::RecordError;

/// The path of part `index` of the recording whose first file is `first` (index 0: `first`
/// itself; `run.mcap` → `run-0001.mcap`, `run-0002.mcap`, …).
pub fn part_path(first: &Path, index: u32) -> PathBuf {
    torqueloop_report::parts::part_path(first, index)
}

/// The files of the recording whose first file is `first`, in order: `first` (if it exists)
/// and its rotated siblings `<stem>-0001.<ext>`, … up to the first one missing. When
/// retention deleted the oldest parts, the kept ones from the oldest on.
pub fn parts(first: &Path) -> Vec<PathBuf> {
    torqueloop_report::parts::readable_parts(first)
}

/// Decodes a message payload (protobuf) into `T`.
pub fn decode<T: Message + Default>(payload: &[u8]) -> Result<T, RecordError> {
    Ok(T::decode(payload)?)
}

/// One message of a recording.
#[derive(Debug, Clone)]
pub struct Recorded {
    channel: Arc<mcap::Channel<'static>>,
    /// The MCAP sequence (the low 32 bits of the loop's seq, or the channel's running count).
    pub sequence: u32,
    /// The log time (ns).
    pub log_time_ns: u64,
    /// The protobuf payload.
    pub payload: Vec<u8>,
}

impl Recorded {
    /// Its topic.
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// Its channel's schema name (`torqueloop.SensorMsg`, …), if it has a schema.
    pub fn schema_name(&self) -> Option<&str> {
        self.channel.schema.as_ref().map(|s| s.name.as_str())
    }

    /// The payload decoded into `T`.
    pub fn decode<T: Message + Default>(&self) -> Result<T, RecordError> {
        decode(&self.payload)
    }
}

/// Where and why reading stopped short.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The part.
    pub path: PathBuf,
    /// What the MCAP reader (or the file system) said, with the byte offset where it could.
    pub reason: String,
    /// Whether it is what a killed run leaves — the last part just ends, in a record or chunk
    /// cut short — rather than damage (a CRC or structure error, a part that ends short with
    /// parts after it, a gap in the parts, a part of another run): then nothing was lost
    /// that the run had written whole.
    pub torn: bool,
}

type PartReader = mcap::io::MessageReader<BufReader<File>>;

/// Streams the messages of every part of a recording in order, tolerant of a recording cut
/// short by a kill.
///
/// Memory is one chunk at a time (chunks are checked against their CRC before any message in
/// them is yielded), not the file. A part without its footer, with a torn last chunk, or a part
/// that cannot be read, ends the iteration after the last complete chunk: [`truncated`] turns
/// true and [`damage`] says where. Later parts are not read then (a gap would break a replay).
///
/// [`truncated`]: RecordingReader::truncated
/// [`damage`]: RecordingReader::damage
pub struct RecordingReader {
    parts: Vec<PathBuf>,
    next_part: usize,
    current: Option<(PathBuf, PartReader)>,
    damage: Option<Damage>,
    /// What is wrong past the parts read (a gap, a part of another run), said once they are.
    after: Option<Damage>,
}

/// Fails, with the reason, if the recording's first file cannot be opened: saying so when
/// retention deleted it and later parts are kept.
fn open_first(first: &Path) -> Result<File, RecordError> {
    File::open(first).map_err(|e| {
        let Some(kept) = parts(first).first().cloned() else {
            return RecordError::io(first, e);
        };
        RecordError::io(
            first,
            std::io::Error::other(format!(
                "{e}: the recording's oldest parts were deleted by retention \
                 (record.keep_mib / record.keep_hours); the oldest part kept is {}, which any \
                 MCAP reader opens, but a replay needs the recording from its start (keep more, \
                 or record with record.keep_mib = 0)",
                kept.display()
            )),
        )
    })
}

/// The parts of the recording at `first` that belong together — contiguous, and of the same run
/// as the first (its `config` metadata's `run`, where the writer recorded one) — and what is
/// wrong with the ones after them, if anything.
fn checked_parts(first: &Path) -> (Vec<PathBuf>, Option<Damage>) {
    let mut kept = parts(first);
    let all = torqueloop_report::parts::all_parts(first);
    let mut after = None;
    if let Some((_, past)) = all.get(kept.len()) {
        // A part past a missing one: not read (a replay needs every cycle in order).
        let missing = kept
            .last()
            .map_or_else(|| first.to_path_buf(), |p| p.clone());
        after = Some(Damage {
            path: past.clone(),
            reason: format!(
                "a gap in the parts: {} follows {} with a part missing between them; it and the {} part(s) after it were not read",
                past.display(),
                missing.display(),
                all.len() - kept.len() - 1
            ),
            torn: false,
        });
    }
    let run_of = |p: &Path| {
        metadata(p)
            .ok()
            .and_then(|m| m.get(crate::CONFIG_METADATA)?.get(crate::RUN_KEY).cloned())
    };
    if kept.len() > 1 {
        if let Some(run) = run_of(&kept[0]) {
            if let Some(i) = (1..kept.len()).find(|&i| run_of(&kept[i]).as_ref() != Some(&run)) {
                after = Some(Damage {
                    path: kept[i].clone(),
                    reason: format!(
                        "{} is not a part of the same run as {} (its `run` metadata differs): it and the parts after it were not read",
                        kept[i].display(),
                        kept[0].display()
                    ),
                    torn: false,
                });
                kept.truncate(i);
            }
        }
    }
    (kept, after)
}

/// Refuses a recording of another format than this build's ([`FORMAT`](crate::FORMAT)),
/// told by the message encoding of its channels: the channel records outside the chunks of
/// the first part, where this crate's writer (of either format) puts them.
pub fn check_format(first: &Path) -> Result<(), RecordError> {
    struct Encodings(Option<(String, String)>);
    impl Out for Encodings {
        fn channel(&mut self, body: &[u8]) -> Result<(), Stop<()>> {
            if self.0.is_none() {
                if let Some((topic, encoding)) = crate::scan::channel_encoding(body) {
                    if encoding != crate::MESSAGE_ENCODING {
                        self.0 = Some((topic.to_owned(), encoding.to_owned()));
                    }
                }
            }
            Ok(())
        }
        fn records(&mut self, _: &mut Vec<u8>) -> Result<(), Stop<()>> {
            Ok(())
        }
        fn message(&mut self, _: &[u8]) -> Result<(), Stop<()>> {
            Ok(())
        }
        fn metadata(&mut self, _: &str, _: BTreeMap<String, String>) {}
    }
    let mut out = Encodings(None);
    let _ = scan_part(first, &|_| false, false, &mut out, &mut Buffers::default());
    match out.0 {
        None => Ok(()),
        Some((topic, encoding)) => {
            let (found, what) = match encoding.as_str() {
                "json" => (1, "JSON messages with JSON Schemas"),
                _ => (0, "not a torqueloop encoding"),
            };
            Err(RecordError::Format {
                path: first.display().to_string(),
                topic,
                encoding,
                found,
                what,
            })
        }
    }
}

impl RecordingReader {
    /// A reader over the recording whose first file is `first` (and its rotated parts).
    pub fn open(first: impl AsRef<Path>) -> Result<Self, RecordError> {
        let first = first.as_ref();
        open_first(first)?;
        check_format(first)?;
        let (parts, after) = checked_parts(first);
        Ok(Self {
            parts,
            next_part: 0,
            current: None,
            damage: None,
            after,
        })
    }

    /// The parts this reader reads, in order.
    pub fn parts(&self) -> &[PathBuf] {
        &self.parts
    }

    /// Whether the recording ended short of a clean finish (no footer, torn chunk, unreadable
    /// part). Final once the iterator has returned `None`.
    pub fn truncated(&self) -> bool {
        self.damage.is_some()
    }

    /// Where and why reading stopped short, if it did.
    pub fn damage(&self) -> Option<&Damage> {
        self.damage.as_ref()
    }

    /// Reads the parts not begun yet, handing `f` each message whose topic `wants` accepts
    /// (asked once per channel), in file order, its payload borrowed from the chunk: nothing is
    /// copied, and a chunk that holds none of the wanted topics (its message indexes say so) is
    /// not even read from the file.
    ///
    /// The file is checked as the iterator checks it: every chunk read is CRC-checked before
    /// any of its messages is handed out, and reading stops at the first damage (a torn record,
    /// no footer, a bad CRC), after which [`truncated`](Self::truncated) is true. A chunk that is
    /// passed over is not checked. An error from `f` stops the reading and is returned.
    ///
    /// Passing over chunks needs to know every channel before its chunk: it is done for files
    /// this crate wrote (their channel records are outside the chunks) and for files with a
    /// summary; any other file has all its chunks decompressed.
    ///
    /// The reading (file, decompression, CRC) runs on a second thread a few chunks ahead of the
    /// visitor, in bounded memory; `wants` is asked on both.
    pub fn visit<E>(
        &mut self,
        wants: impl Fn(&str) -> bool + Sync,
        mut f: impl FnMut(&MessageRef<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        self.current = None;
        if self.damage.is_some() {
            return Ok(());
        }
        let first = self.next_part;
        let parts = &self.parts[first.min(self.parts.len())..];
        let visited = visit_parts(parts, &wants, &mut f);
        self.next_part = first + visited.begun;
        if let Some(e) = visited.error {
            return Err(e);
        }
        if let Some((i, reason)) = visited.damage {
            let path = self.parts[first + i].clone();
            let cut_short = reason.starts_with(crate::scan::CUT_SHORT);
            self.stop(path, reason, cut_short);
        } else {
            self.next_part = self.parts.len();
            self.end_of_parts();
        }
        Ok(())
    }

    /// Stops at damage `reason` in `path`; `cut_short`: the file just ends there (a kill
    /// leaves that, but only in the last part, with nothing missing after it).
    fn stop(&mut self, path: PathBuf, reason: String, cut_short: bool) {
        let last = self.parts.last() == Some(&path) && self.after.is_none();
        let torn = last && cut_short;
        let reason = if !torn && self.parts.last() != Some(&path) {
            let later =
                self.parts.len() - 1 - self.parts.iter().position(|p| *p == path).unwrap_or(0);
            format!("{reason}; the {later} part(s) after it were not read")
        } else {
            reason
        };
        self.damage = Some(Damage { path, reason, torn });
        self.current = None;
        self.next_part = self.parts.len();
    }

    /// Every part read: what was found wrong with the parts after them, if anything.
    fn end_of_parts(&mut self) {
        if let (None, Some(d)) = (&self.damage, self.after.take()) {
            self.damage = Some(d);
        }
    }
}

impl Iterator for RecordingReader {
    type Item = Recorded;

    fn next(&mut self) -> Option<Recorded> {
        loop {
            if self.damage.is_some() {
                return None;
            }
            if self.current.is_none() {
                let Some(path) = self.parts.get(self.next_part).cloned() else {
                    self.end_of_parts();
                    return None;
                };
                self.next_part += 1;
                match File::open(&path) {
                    Ok(f) => {
                        // Every record (and chunk) is bounded before it is read: a length
                        // near 2^64 would overflow the reader's arithmetic otherwise.
                        let options = LinearReaderOptions::default()
                            .with_prevalidate_chunk_crcs(true)
                            .with_validate_summary_section_crc(true)
                            .with_record_length_limit(crate::scan::MAX_CHUNK as usize + (1 << 20));
                        let reader = mcap::io::MessageReader::new_with_options(
                            BufReader::with_capacity(64 * 1024, f),
                            options,
                        );
                        self.current = Some((path, reader));
                    }
                    Err(e) => {
                        self.stop(path, e.to_string(), false);
                        return None;
                    }
                }
            }
            let (path, reader) = self.current.as_mut().expect("opened above");
            match reader.next() {
                Some(Ok(m)) => {
                    return Some(Recorded {
                        channel: m.channel,
                        sequence: m.sequence,
                        log_time_ns: m.log_time,
                        payload: m.data.into_owned(),
                    })
                }
                Some(Err(e)) => {
                    let path = path.clone();
                    // The mcap crate's word for a file that just ends.
                    let cut_short = matches!(
                        e,
                        mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc
                    );
                    self.stop(path, e.to_string(), cut_short);
                    return None;
                }
                None => self.current = None,
            }
        }
    }
}

/// The metadata records of one file: name → key → value. Tolerant of a file cut short (what
/// precedes the cut is returned); an error only if the file cannot be opened. Only the records
/// outside the chunks are read: chunks are passed over unread.
pub fn metadata(
    path: impl AsRef<Path>,
) -> Result<BTreeMap<String, BTreeMap<String, String>>, RecordError> {
    let path = path.as_ref();
    open_first(path)?;
    struct Collect(BTreeMap<String, BTreeMap<String, String>>);
    impl Out for Collect {
        fn channel(&mut self, _: &[u8]) -> Result<(), Stop<()>> {
            Ok(())
        }
        fn records(&mut self, _: &mut Vec<u8>) -> Result<(), Stop<()>> {
            Ok(())
        }
        fn message(&mut self, _: &[u8]) -> Result<(), Stop<()>> {
            Ok(())
        }
        fn metadata(&mut self, name: &str, map: BTreeMap<String, String>) {
            self.0.insert(name.to_owned(), map);
        }
    }
    let mut out = Collect(BTreeMap::new());
    // A cut-short file: keep what came before the cut.
    let _ = scan_part(path, &|_| false, false, &mut out, &mut Buffers::default());
    let out = out.0;
    Ok(out)
}
