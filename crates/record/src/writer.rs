//! [`McapWriter`]: a streaming MCAP writer that rotates its file by size, time or chunk count.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};
use serde::Serialize;

use crate::msg::{Recordable, Route};
use crate::reader::{part_path, rotated_siblings};
use crate::RecordError;

/// How a recording is chunked, compressed and split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordOptions {
    /// Target uncompressed chunk size (bytes): a chunk is closed once it grows past it (and at
    /// every [`McapWriter::flush`]). Default 256 KiB.
    pub chunk_size: u64,
    /// zstd-compress the chunks. Default on.
    pub zstd: bool,
    /// Start the next part once the current one has this many bytes on disk (checked before
    /// each message, so a part ends at the first chunk boundary past it).
    pub rotate_bytes: Option<u64>,
    /// Start the next part once a message's log time is this many seconds past the part's
    /// first message (log time, i.e. run time: lockstep runs rotate on simulated seconds).
    pub rotate_secs: Option<u64>,
    /// Start the next part after this many chunks. The MCAP writer keeps one chunk index entry
    /// (a few hundred bytes) per chunk until the file is finished; this bound keeps a writer
    /// that runs for days at a fixed memory. Default 16384 (over an hour at 400 Hz with one
    /// flush a second).
    pub max_chunks_per_part: u64,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            chunk_size: 256 * 1024,
            zstd: true,
            rotate_bytes: None,
            rotate_secs: None,
            max_chunks_per_part: 16384,
        }
    }
}

/// The underlying file: a buffered writer that knows its position (so the MCAP writer's
/// `stream_position` calls never flush the buffer) and publishes its length.
struct Sink {
    out: BufWriter<File>,
    pos: u64,
    len: Arc<AtomicU64>,
}

impl Write for Sink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.out.write(buf)?;
        self.pos += n as u64;
        self.len.fetch_max(self.pos, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

impl Seek for Sink {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        if pos == SeekFrom::Current(0) {
            return Ok(self.pos);
        }
        // Not reached with buffered chunks (the chunk is patched in memory); kept correct anyway.
        self.pos = self.out.seek(pos)?;
        Ok(self.pos)
    }
}

/// A registered channel of the current part.
struct Chan {
    id: u16,
    /// Messages written to it in this part (the MCAP sequence of messages without a seq).
    count: u64,
}

/// One file of the recording.
struct Part {
    mcap: mcap::Writer<Sink>,
    path: PathBuf,
    len: Arc<AtomicU64>,
    routes: HashMap<Route, Chan>,
    topics: HashMap<String, Chan>,
    /// Schemas written to this part (MCAP writes a schema once, however many channels use it).
    schemas: Vec<&'static str>,
    first_log_time: Option<u64>,
    /// Chunks closed so far, counted the way the MCAP writer closes them (see `note_message`).
    chunks: u64,
    /// Uncompressed bytes in the open chunk, as the MCAP writer counts them.
    open_chunk: u64,
}

/// Bytes of a message record besides its data: opcode, length, channel, sequence, two times.
const MESSAGE_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;
/// The schema encoding of every channel.
const SCHEMA_ENCODING: &str = "jsonschema";
/// The message encoding of every channel.
const MESSAGE_ENCODING: &str = "json";

impl Part {
    fn open(
        path: PathBuf,
        options: &RecordOptions,
        metadata: &[(String, BTreeMap<String, String>)],
    ) -> Result<Self, RecordError> {
        let file = File::create(&path).map_err(|e| RecordError::io(&path, e))?;
        let len = Arc::new(AtomicU64::new(0));
        let sink = Sink {
            out: BufWriter::with_capacity(64 * 1024, file),
            pos: 0,
            len: Arc::clone(&len),
        };
        let write_options = WriteOptions::new()
            .library(concat!("torqueloop-record/", env!("CARGO_PKG_VERSION")))
            .compression(options.zstd.then_some(Compression::Zstd))
            .chunk_size(Some(options.chunk_size))
            // Buffered chunks: a chunk reaches the file whole, in one write, once closed; the
            // file never holds a half-written chunk with a placeholder header, only (after a
            // kill) a torn tail.
            .disable_seeking(true)
            // Compress on the calling thread: no zstd worker threads landing on loop cores.
            .compression_threads(0);
        let mcap = write_options
            .create(sink)
            .map_err(|e| RecordError::mcap(&path, e))?;
        let mut part = Self {
            mcap,
            path,
            len,
            routes: HashMap::new(),
            topics: HashMap::new(),
            schemas: Vec::new(),
            first_log_time: None,
            chunks: 0,
            open_chunk: 0,
        };
        for (name, map) in metadata {
            part.write_metadata(name, map)?;
        }
        // The header and metadata reach the kernel before any message.
        part.flush()?;
        Ok(part)
    }

    fn write_metadata(
        &mut self,
        name: &str,
        map: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.close_chunk();
        let m = Metadata {
            name: name.to_owned(),
            metadata: map.clone(),
        };
        self.mcap
            .write_metadata(&m)
            .map_err(|e| RecordError::mcap(&self.path, e))
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        self.close_chunk();
        self.mcap
            .flush()
            .map_err(|e| RecordError::mcap(&self.path, e))
    }

    fn close_chunk(&mut self) {
        if self.open_chunk > 0 {
            self.chunks += 1;
            self.open_chunk = 0;
        }
    }

    /// Mirrors the MCAP writer's rule: a chunk past the target is closed before the next message.
    fn note_message(&mut self, data_len: usize, chunk_size: u64) {
        if self.open_chunk > chunk_size {
            self.close_chunk();
        }
        self.open_chunk += MESSAGE_OVERHEAD + data_len as u64;
    }

    fn register(
        &mut self,
        topic: &str,
        schema_name: &'static str,
        schema: &str,
    ) -> Result<u16, RecordError> {
        let schema_id = self
            .mcap
            .add_schema(schema_name, SCHEMA_ENCODING, schema.as_bytes())
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        if !self.schemas.contains(&schema_name) {
            self.schemas.push(schema_name);
            // Schema record: opcode, length, id, then three length-prefixed fields.
            self.open_chunk +=
                (9 + 2 + 12 + schema_name.len() + SCHEMA_ENCODING.len() + schema.len()) as u64;
        }
        let id = self
            .mcap
            .add_channel(schema_id, topic, MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(|e| RecordError::mcap(&self.path, e))?;
        // Channel record: opcode, length, id, schema id, topic, encoding, empty metadata map.
        self.open_chunk += (9 + 2 + 2 + 12 + topic.len() + MESSAGE_ENCODING.len()) as u64;
        Ok(id)
    }

    fn bytes(&self) -> u64 {
        self.len.load(Ordering::Relaxed)
    }
}

/// Where a message goes: a typed route (no topic string per message) or a topic.
enum Key<'a> {
    Route(Route),
    Topic(&'a str),
}

/// Writes a run's recording: one MCAP file (`run.mcap`), continued in `run-0001.mcap`,
/// `run-0002.mcap`, … when a rotation limit is crossed.
///
/// Streaming and fixed in memory (one chunk buffer, one serialization buffer, the channels of
/// the current part, and the MCAP writer's per-chunk index, bounded by
/// [`RecordOptions::max_chunks_per_part`]). File I/O and compression happen on the calling
/// thread: call it from a recorder thread, never from a hard loop thread.
pub struct McapWriter {
    first: PathBuf,
    options: RecordOptions,
    /// 0 for the first file, n for `<stem>-000n`.
    part_index: u32,
    /// `None` once finished (or when the next part could not be opened).
    part: Option<Part>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    scratch: Vec<u8>,
    /// Bytes of the parts already finished.
    bytes_done: u64,
    messages: u64,
}

impl McapWriter {
    /// Creates (or truncates) the recording's first file at `path` and removes rotated parts a
    /// previous recording left beside it (`<stem>-0001.<ext>` on, up to the first missing one), so
    /// [`parts`](crate::parts) never mixes two runs.
    pub fn create(path: impl AsRef<Path>, options: RecordOptions) -> Result<Self, RecordError> {
        let first = path.as_ref().to_path_buf();
        for stale in rotated_siblings(&first) {
            std::fs::remove_file(&stale).map_err(|e| RecordError::io(&stale, e))?;
        }
        let part = Part::open(first.clone(), &options, &[])?;
        Ok(Self {
            first,
            options,
            part_index: 0,
            part: Some(part),
            metadata: Vec::new(),
            scratch: Vec::with_capacity(4096),
            bytes_done: 0,
            messages: 0,
        })
    }

    /// Adds a metadata record `name` (replacing an earlier one of that name for the parts to
    /// come): written into the current file now and into every later part at its start.
    pub fn metadata(
        &mut self,
        name: &str,
        map: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let part = self.part.as_mut().ok_or(RecordError::Closed)?;
        part.write_metadata(name, &map)?;
        match self.metadata.iter_mut().find(|(n, _)| n == name) {
            Some(slot) => slot.1 = map,
            None => self.metadata.push((name.to_owned(), map)),
        }
        Ok(())
    }

    /// Writes `msg` on its own channel ([`Recordable::route`]: `/sensor`,
    /// `/source/<id>/command`, …), registering schema and channel on first use in this part.
    pub fn record<T: Recordable>(&mut self, log_time_ns: u64, msg: &T) -> Result<(), RecordError> {
        self.write_keyed(
            Key::Route(msg.route()),
            T::SCHEMA_NAME,
            T::schema(),
            msg.sequence(),
            log_time_ns,
            msg,
        )
    }

    /// Writes `msg` on `topic` with MCAP sequence `sequence` (low 32 bits kept) and log time
    /// `log_time_ns`, registering schema and channel on first use of the topic in this part.
    pub fn write<T: Recordable>(
        &mut self,
        topic: &str,
        sequence: u64,
        log_time_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.write_keyed(
            Key::Topic(topic),
            T::SCHEMA_NAME,
            T::schema(),
            Some(sequence),
            log_time_ns,
            msg,
        )
    }

    fn write_keyed(
        &mut self,
        key: Key<'_>,
        schema_name: &'static str,
        schema: &str,
        sequence: Option<u64>,
        log_time_ns: u64,
        msg: &impl Serialize,
    ) -> Result<(), RecordError> {
        self.scratch.clear();
        serde_json::to_writer(&mut self.scratch, msg)?;
        self.rotate_if_due(log_time_ns)?;
        let chunk_size = self.options.chunk_size;
        let part = self.part.as_mut().ok_or(RecordError::Closed)?;

        let known = match &key {
            Key::Route(r) => part.routes.contains_key(r),
            Key::Topic(t) => part.topics.contains_key(*t),
        };
        if !known {
            let topic = match &key {
                Key::Route(r) => r.topic(),
                Key::Topic(t) => (*t).into(),
            };
            let id = part.register(&topic, schema_name, schema)?;
            let chan = Chan { id, count: 0 };
            match key {
                Key::Route(r) => part.routes.insert(r, chan),
                Key::Topic(t) => part.topics.insert(t.to_owned(), chan),
            };
        }
        let chan = match key {
            Key::Route(r) => part.routes.get_mut(&r),
            Key::Topic(t) => part.topics.get_mut(t),
        }
        .expect("registered above");
        let header = MessageHeader {
            channel_id: chan.id,
            // MCAP's sequence is 32 bits: keep the low ones of the loop's seq.
            sequence: sequence.unwrap_or(chan.count) as u32,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        chan.count += 1;
        part.note_message(self.scratch.len(), chunk_size);
        part.first_log_time.get_or_insert(log_time_ns);
        part.mcap
            .write_to_known_channel(&header, &self.scratch)
            .map_err(|e| RecordError::mcap(&part.path, e))?;
        self.messages += 1;
        Ok(())
    }

    fn rotate_if_due(&mut self, log_time_ns: u64) -> Result<(), RecordError> {
        let Some(part) = &self.part else {
            return Err(RecordError::Closed);
        };
        let o = &self.options;
        // A part holds at least one message, however small the limits.
        let started = part.first_log_time.is_some();
        let by_bytes = o.rotate_bytes.is_some_and(|b| part.bytes() >= b);
        let by_time = o.rotate_secs.is_some_and(|s| {
            part.first_log_time
                .is_some_and(|t0| log_time_ns.saturating_sub(t0) >= s.saturating_mul(1_000_000_000))
        });
        // Would this message start a chunk that takes the part past its chunk count?
        let opens_chunk = part.open_chunk == 0 || part.open_chunk > o.chunk_size;
        let chunks = part.chunks + u64::from(part.open_chunk > 0);
        let by_chunks = opens_chunk && chunks >= o.max_chunks_per_part.max(1);
        if started && (by_bytes || by_time || by_chunks) {
            self.finish_part()?;
            self.part_index += 1;
            let path = part_path(&self.first, self.part_index);
            self.part = Some(Part::open(path, &self.options, &self.metadata)?);
        }
        Ok(())
    }

    fn finish_part(&mut self) -> Result<(), RecordError> {
        if let Some(mut part) = self.part.take() {
            let result = part.mcap.finish();
            self.bytes_done += part.bytes();
            result.map_err(|e| RecordError::mcap(&part.path, e))?;
        }
        Ok(())
    }

    /// Ends the current chunk and hands every byte written so far to the kernel (no fsync):
    /// after it, a `kill -9` of the process loses nothing written before. Call it once a second;
    /// each call ends a chunk, so calling it far more often costs compression and index memory.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.part.as_mut().ok_or(RecordError::Closed)?.flush()
    }

    /// Finishes the current file (summary section and footer). Later writes return
    /// [`RecordError::Closed`]; a second call does nothing.
    pub fn finish(&mut self) -> Result<(), RecordError> {
        self.finish_part()
    }

    /// Bytes written to the recording's files so far (including what sits in the write buffer,
    /// not the open chunk).
    pub fn bytes_written(&self) -> u64 {
        self.bytes_done + self.part.as_ref().map_or(0, Part::bytes)
    }

    /// Messages written so far, over all parts.
    pub fn messages_written(&self) -> u64 {
        self.messages
    }

    /// The file being written (the last one once finished).
    pub fn current_path(&self) -> PathBuf {
        match &self.part {
            Some(p) => p.path.clone(),
            None => part_path(&self.first, self.part_index),
        }
    }

    /// Files of the recording begun so far, the first included.
    pub fn part_count(&self) -> u32 {
        self.part_index + 1
    }
}

impl Drop for McapWriter {
    fn drop(&mut self) {
        let _ = self.finish_part();
    }
}

impl std::fmt::Debug for McapWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapWriter")
            .field("path", &self.current_path())
            .field("options", &self.options)
            .field("bytes_written", &self.bytes_written())
            .field("messages_written", &self.messages)
            .finish_non_exhaustive()
    }
}
