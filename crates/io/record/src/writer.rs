//! [`McapWriter`]: a streaming MCAP writer that rotates its file by size, time or chunk count.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{self, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::codec::{Compression, Compressor};
use crate::format::{op, Enc, MAGIC, RECORD_PREFIX};
use crate::msg::{Recordable, Route, FILE_DESCRIPTOR_SET, MESSAGE_ENCODING, SCHEMA_ENCODING};
use crate::reader::part_path;
use crate::RecordError;
use std::time::Instant;
use torqueloop_report::parts::{all_parts, Deleted, Retention, WriteLoss, RETRY_EVERY};

/// How a recording is chunked, compressed and split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordOptions {
    /// Target uncompressed chunk size (bytes): a chunk is closed once it grows past it (and at
    /// every [`McapWriter::flush`]). Default 256 KiB.
    pub chunk_size: u64,
    /// How chunks are compressed. Default zstd.
    pub compression: Compression,
    /// The codec's level: zstd 1..=22 or a negative "fast" level, lz4 0 (fast; negative
    /// accelerates further, 3 and up is LZ4-HC). `None`: zstd [`ZSTD_LEVEL`](crate::ZSTD_LEVEL),
    /// lz4 0.
    pub level: Option<i32>,
    /// Start the next part once the current one has this many bytes on disk (checked before
    /// each message, so a part ends at the first chunk boundary past it).
    pub rotate_bytes: Option<u64>,
    /// Start the next part once a message's log time is this many seconds past the part's
    /// first message (log time, i.e. run time: lockstep runs rotate on simulated seconds).
    pub rotate_secs: Option<u64>,
    /// Start the next part after this many chunks. The writer keeps one chunk index entry
    /// (about a hundred bytes) per chunk until the file is finished; this bound keeps a writer
    /// that runs for days at a fixed memory. Default 16384 (over an hour at 400 Hz with one
    /// flush a second).
    pub max_chunks_per_part: u64,
    /// `record.keep_mib` / `keep_hours`, enforced each time a new part begins.
    pub retention: Option<Retention>,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            chunk_size: 256 * 1024,
            compression: Compression::default(),
            level: None,
            rotate_bytes: None,
            rotate_secs: None,
            max_chunks_per_part: 16384,
            retention: None,
        }
    }
}

/// The writer's `library` in the MCAP header. The parenthesis tells
/// [`RecordingReader`](crate::RecordingReader) that every schema and channel record of the file
/// is outside the
/// chunks, so a chunk of unwanted topics can be passed over without decompressing it even when
/// the file has no summary (a run that was killed).
pub(crate) const LIBRARY: &str = concat!(
    "torqueloop-record/",
    env!("CARGO_PKG_VERSION"),
    " (channels outside chunks)"
);

/// The file being written: buffered, with its position and the data section's CRC.
struct Sink {
    out: BufWriter<File>,
    pos: u64,
    crc: crc32fast::Hasher,
}

impl Sink {
    fn put(&mut self, b: &[u8]) -> io::Result<()> {
        self.out.write_all(b)?;
        self.crc.update(b);
        self.pos += b.len() as u64;
        Ok(())
    }
}

/// An open chunk: its records, uncompressed, and their message index.
#[derive(Default)]
struct Chunk {
    records: Vec<u8>,
    start: u64,
    end: u64,
    messages: u64,
    /// Per channel in it: (channel id, (log time, offset in `records`) per message).
    index: Vec<(u16, Vec<(u64, u64)>)>,
}

/// What the summary says about a chunk written.
struct ChunkIndex {
    start: u64,
    end: u64,
    offset: u64,
    length: u64,
    message_index_offsets: Vec<(u16, u64)>,
    message_index_length: u64,
    compression: &'static str,
    compressed_size: u64,
    uncompressed_size: u64,
}

impl ChunkIndex {
    /// The summary's chunk index record.
    fn encode(&self, e: &mut Enc<'_>) {
        let at = e.begin_record(op::CHUNK_INDEX);
        e.u64(self.start)
            .u64(self.end)
            .u64(self.offset)
            .u64(self.length);
        let m = e.len_placeholder();
        for &(id, off) in &self.message_index_offsets {
            e.u16(id).u64(off);
        }
        e.patch_len(m);
        e.u64(self.message_index_length)
            .str(self.compression)
            .u64(self.compressed_size)
            .u64(self.uncompressed_size);
        e.end_record(at);
    }
}

/// An anonymous scratch file beside `part` (created, then unlinked at once: it goes with the
/// process, however that ends), owner-only.
fn spill_file(part: &Path) -> Result<File, RecordError> {
    let name = part
        .file_name()
        .map_or_else(|| "recording".into(), |n| n.to_string_lossy().into_owned());
    let path = part.with_file_name(format!(".{name}.chunk-index-{}", std::process::id()));
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(&path)
        .map_err(|e| RecordError::io(&path, e))?;
    std::fs::remove_file(&path).map_err(|e| RecordError::io(&path, e))?;
    Ok(file)
}

/// A registered channel of the current part.
struct Chan {
    id: u16,
    /// Messages written to it in this part (the MCAP sequence of messages without a seq).
    count: u64,
}

/// One file of the recording.
struct Part {
    sink: Sink,
    path: PathBuf,
    /// The channels of the per-cycle routes: a handful, searched in order (cheaper than
    /// hashing the route twice a message).
    routes: Vec<(Route, Chan)>,
    topics: HashMap<String, Chan>,
    /// Schemas written to this part (one record per schema, however many channels use it).
    schemas: Vec<(&'static str, u16)>,
    /// The schema and channel records, again for the summary.
    schema_records: Vec<u8>,
    channel_records: Vec<u8>,
    channel_count: u32,
    /// The open chunk. Every topic shares it: a cycle's messages lie side by side, where the
    /// compressor finds what one repeats of another (the law's u in its status and in the
    /// cycle, the seq and the stamps): with the chunks of two topic groups apart, a cycle took
    /// 280.7 bytes against 222.5 (zstd 1; `loopbench recording --offline` on such a file,
    /// docs/benchmarks.md).
    chunk: Chunk,
    /// The summary's chunk index records, written as each chunk closes to an unlinked file
    /// beside the part (copied into the summary when the part closes): the writer's memory
    /// does not grow with the number of chunks.
    chunk_index_spill: BufWriter<File>,
    /// (offset, length, name) of each metadata record.
    metadata_indexes: Vec<(u64, u64, String)>,
    messages: u64,
    log_time_bounds: Option<(u64, u64)>,
    first_log_time: Option<u64>,
    /// Chunks written so far.
    chunks_written: u64,
    scratch: Vec<u8>,
    compressed: Vec<u8>,
    /// Bytes of the file known to be whole on disk (as of the last successful flush), and the
    /// messages they hold: what a refused write cuts the part back to.
    durable: u64,
    messages_durable: u64,
}

impl Part {
    fn open(
        path: PathBuf,
        metadata: &[(String, BTreeMap<String, String>)],
    ) -> Result<Self, RecordError> {
        let file = File::create(&path).map_err(|e| RecordError::io(&path, e))?;
        let chunk_index_spill = BufWriter::with_capacity(16 * 1024, spill_file(&path)?);
        let sink = Sink {
            out: BufWriter::with_capacity(64 * 1024, file),
            pos: 0,
            crc: crc32fast::Hasher::new(),
        };
        let mut part = Self {
            sink,
            path,
            routes: Vec::new(),
            topics: HashMap::new(),
            schemas: Vec::new(),
            schema_records: Vec::new(),
            channel_records: Vec::new(),
            channel_count: 0,
            chunk: Chunk::default(),
            chunk_index_spill,
            metadata_indexes: Vec::new(),
            messages: 0,
            log_time_bounds: None,
            first_log_time: None,
            chunks_written: 0,
            scratch: Vec::with_capacity(4096),
            compressed: Vec::new(),
            durable: 0,
            messages_durable: 0,
        };
        let r = part.put_magic_and_header();
        part.io(r)?;
        for (name, map) in metadata {
            part.write_metadata(name, map)?;
        }
        // The header and metadata reach the kernel before any message.
        part.flush_file()?;
        Ok(part)
    }

    fn io<T>(&self, r: io::Result<T>) -> Result<T, RecordError> {
        r.map_err(|e| RecordError::io(&self.path, e))
    }

    fn put_magic_and_header(&mut self) -> io::Result<()> {
        self.sink.put(MAGIC)?;
        let b = &mut self.scratch;
        b.clear();
        let mut e = Enc(b);
        let at = e.begin_record(op::HEADER);
        e.str("").str(LIBRARY);
        e.end_record(at);
        self.sink.put(&self.scratch)
    }

    fn write_metadata(
        &mut self,
        name: &str,
        map: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let b = &mut self.scratch;
        b.clear();
        let mut e = Enc(b);
        let at = e.begin_record(op::METADATA);
        e.str(name);
        let m = e.len_placeholder();
        for (k, v) in map {
            e.str(k).str(v);
        }
        e.patch_len(m);
        e.end_record(at);
        let offset = self.sink.pos;
        let r = self.sink.put(&self.scratch);
        self.io(r)?;
        let length = self.scratch.len() as u64;
        self.metadata_indexes
            .push((offset, length, name.to_owned()));
        Ok(())
    }

    /// Closes the chunk and hands the bytes to the kernel.
    fn flush(&mut self, compressor: &mut Compressor) -> Result<(), RecordError> {
        self.close_chunk(compressor)?;
        self.flush_file()
    }

    fn flush_file(&mut self) -> Result<(), RecordError> {
        let r = self.sink.out.flush();
        self.io(r)?;
        self.durable = self.sink.pos;
        self.messages_durable = self.messages;
        Ok(())
    }

    /// Cuts the file back to what was whole on disk at the last flush (a write was refused),
    /// dropping whatever is buffered: returns the messages lost and the bytes kept.
    fn cut_back(self) -> (u64, u64) {
        let lost = self.messages - self.messages_durable;
        let (file, _unwritten) = self.sink.out.into_parts();
        // The cut also frees what the refused write left of a torn record.
        let _ = file.set_len(self.durable);
        (lost, self.durable)
    }

    /// Writes the open chunk (if it holds anything) and its message indexes.
    fn close_chunk(&mut self, compressor: &mut Compressor) -> Result<(), RecordError> {
        if self.chunk.messages == 0 {
            return Ok(());
        }
        let r = self.write_chunk(compressor);
        self.io(r)?;
        let c = &mut self.chunk;
        c.records.clear();
        c.messages = 0;
        for (_, entries) in &mut c.index {
            entries.clear();
        }
        self.chunks_written += 1;
        Ok(())
    }

    fn write_chunk(&mut self, compressor: &mut Compressor) -> io::Result<()> {
        let chunk = &self.chunk;
        let crc = crc32fast::hash(&chunk.records);
        compressor.compress(&chunk.records, &mut self.compressed)?;
        let data: &[u8] = match compressor.compression() {
            Compression::None => &chunk.records,
            _ => &self.compressed,
        };
        let name = compressor.compression().mcap_name();
        let b = &mut self.scratch;
        b.clear();
        let mut e = Enc(b);
        let body = 8 + 8 + 8 + 4 + 4 + name.len() + 8 + data.len();
        e.u8(op::CHUNK)
            .u64(body as u64)
            .u64(chunk.start)
            .u64(chunk.end)
            .u64(chunk.records.len() as u64)
            .u32(crc)
            .str(name)
            .u64(data.len() as u64);
        let offset = self.sink.pos;
        self.sink.put(&self.scratch)?;
        self.sink.put(data)?;
        let length = (RECORD_PREFIX + body) as u64;

        let mut index = ChunkIndex {
            start: chunk.start,
            end: chunk.end,
            offset,
            length,
            message_index_offsets: Vec::with_capacity(chunk.index.len()),
            message_index_length: 0,
            compression: name,
            compressed_size: data.len() as u64,
            uncompressed_size: chunk.records.len() as u64,
        };
        let mut channels: Vec<usize> = (0..chunk.index.len())
            .filter(|&i| !chunk.index[i].1.is_empty())
            .collect();
        channels.sort_by_key(|&i| chunk.index[i].0);
        let index_start = self.sink.pos;
        for i in channels {
            let (id, entries) = &self.chunk.index[i];
            let b = &mut self.scratch;
            b.clear();
            let mut e = Enc(b);
            e.u8(op::MESSAGE_INDEX)
                .u64((2 + 4 + 16 * entries.len()) as u64)
                .u16(*id)
                .u32((16 * entries.len()) as u32);
            for &(t, off) in entries {
                e.u64(t).u64(off);
            }
            index.message_index_offsets.push((*id, self.sink.pos));
            self.sink.put(&self.scratch)?;
        }
        index.message_index_length = self.sink.pos - index_start;
        let b = &mut self.scratch;
        b.clear();
        index.encode(&mut Enc(b));
        self.chunk_index_spill.write_all(&self.scratch)
    }

    /// Registers a channel (and its schema, once), both as records outside the chunks.
    fn register(
        &mut self,
        topic: &str,
        schema_name: &'static str,
        schema: &[u8],
    ) -> Result<u16, RecordError> {
        let schema_id = match self.schemas.iter().find(|(n, _)| *n == schema_name) {
            Some(&(_, id)) => id,
            None => {
                let id = self.schemas.len() as u16 + 1;
                let b = &mut self.scratch;
                b.clear();
                let mut e = Enc(b);
                let at = e.begin_record(op::SCHEMA);
                e.u16(id)
                    .str(schema_name)
                    .str(SCHEMA_ENCODING)
                    .u32(schema.len() as u32)
                    .bytes(schema);
                e.end_record(at);
                let r = self.sink.put(&self.scratch);
                self.io(r)?;
                self.schema_records.extend_from_slice(&self.scratch);
                self.schemas.push((schema_name, id));
                id
            }
        };
        let id = u16::try_from(self.channel_count)
            .ok()
            .filter(|&id| id < u16::MAX)
            .ok_or_else(|| {
                RecordError::io(&self.path, io::Error::other("more than 65535 channels"))
            })?;
        let b = &mut self.scratch;
        b.clear();
        let mut e = Enc(b);
        let at = e.begin_record(op::CHANNEL);
        e.u16(id)
            .u16(schema_id)
            .str(topic)
            .str(MESSAGE_ENCODING)
            .u32(0);
        e.end_record(at);
        let r = self.sink.put(&self.scratch);
        self.io(r)?;
        self.channel_records.extend_from_slice(&self.scratch);
        self.channel_count += 1;
        Ok(id)
    }

    /// The data end, the summary (schemas, channels, statistics, chunk and metadata indexes),
    /// its offsets, the footer and the closing magic.
    fn finish(&mut self, compressor: &mut Compressor) -> Result<(), RecordError> {
        self.close_chunk(compressor)?;
        let r = self.write_summary();
        self.io(r)?;
        self.flush_file()
    }

    fn write_summary(&mut self) -> io::Result<()> {
        let data_crc = std::mem::take(&mut self.sink.crc).finalize();
        let mut b = Vec::with_capacity(4096);
        let mut e = Enc(&mut b);
        e.u8(op::DATA_END).u64(4).u32(data_crc);
        self.sink.put(&b)?;
        // From here the sink's CRC is the summary section's.
        self.sink.crc = crc32fast::Hasher::new();
        let summary_start = self.sink.pos;
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();

        fn group(
            sink: &mut Sink,
            groups: &mut Vec<(u8, u64, u64)>,
            opcode: u8,
            bytes: &[u8],
        ) -> io::Result<()> {
            if !bytes.is_empty() {
                let start = sink.pos;
                sink.put(bytes)?;
                groups.push((opcode, start, bytes.len() as u64));
            }
            Ok(())
        }
        group(
            &mut self.sink,
            &mut groups,
            op::SCHEMA,
            &self.schema_records,
        )?;
        group(
            &mut self.sink,
            &mut groups,
            op::CHANNEL,
            &self.channel_records,
        )?;

        b.clear();
        let mut e = Enc(&mut b);
        let at = e.begin_record(op::STATISTICS);
        let (start, end) = self.log_time_bounds.unwrap_or((0, 0));
        e.u64(self.messages)
            .u16(self.schemas.len() as u16)
            .u32(self.channel_count)
            .u32(0)
            .u32(self.metadata_indexes.len() as u32)
            .u32(self.chunks_written as u32)
            .u64(start)
            .u64(end);
        let m = e.len_placeholder();
        let mut counts: Vec<(u16, u64)> = (self.routes.iter().map(|(_, c)| c))
            .chain(self.topics.values())
            .filter(|c| c.count > 0)
            .map(|c| (c.id, c.count))
            .collect();
        counts.sort_unstable();
        for (id, n) in counts {
            e.u16(id).u64(n);
        }
        e.patch_len(m);
        e.end_record(at);
        group(&mut self.sink, &mut groups, op::STATISTICS, &b)?;

        // The chunk indexes, from the spill file, in blocks.
        self.chunk_index_spill.flush()?;
        let spill = self.chunk_index_spill.get_mut();
        let spilled = spill.seek(SeekFrom::End(0))?;
        if spilled > 0 {
            spill.seek(SeekFrom::Start(0))?;
            let start = self.sink.pos;
            let mut block = vec![0u8; 64 * 1024];
            let mut left = spilled;
            while left > 0 {
                let n = spill.read(&mut block[..left.min(64 * 1024) as usize])?;
                if n == 0 {
                    return Err(io::Error::other("the chunk index spill file ended early"));
                }
                self.sink.put(&block[..n])?;
                left -= n as u64;
            }
            groups.push((op::CHUNK_INDEX, start, spilled));
        }

        b.clear();
        let mut e = Enc(&mut b);
        for (offset, length, name) in &self.metadata_indexes {
            let at = e.begin_record(op::METADATA_INDEX);
            e.u64(*offset).u64(*length).str(name);
            e.end_record(at);
        }
        group(&mut self.sink, &mut groups, op::METADATA_INDEX, &b)?;

        let summary_offset_start = self.sink.pos;
        b.clear();
        let mut e = Enc(&mut b);
        for &(opcode, start, length) in &groups {
            e.u8(op::SUMMARY_OFFSET)
                .u64(17)
                .u8(opcode)
                .u64(start)
                .u64(length);
        }
        e.u8(op::FOOTER)
            .u64(20)
            .u64(summary_start)
            .u64(summary_offset_start);
        self.sink.put(&b)?;
        let summary_crc = std::mem::take(&mut self.sink.crc).finalize();
        self.sink.put(&summary_crc.to_le_bytes())?;
        self.sink.put(MAGIC)
    }

    fn bytes(&self) -> u64 {
        self.sink.pos
    }
}

/// Where a message goes: a typed route (no topic string per message) or a topic.
#[derive(Clone, Copy)]
enum Key<'a> {
    Route(Route),
    Topic(&'a str),
}

/// Writes a run's recording: one MCAP file (`run.mcap`), continued in `run-0001.mcap`,
/// `run-0002.mcap`, … when a rotation limit is crossed.
///
/// Streaming and fixed in memory (two chunk buffers, the channels of the current part, and the
/// per-chunk index, bounded by [`RecordOptions::max_chunks_per_part`]). Each message is
/// serialized straight into its chunk; a chunk is compressed in one call when it is closed.
/// File I/O and compression happen on the calling thread: call it from a recorder thread, never
/// from a hard loop thread.
///
/// The file is plain MCAP (schemas and channels as records outside the chunks, chunks with
/// message indexes, a summary with statistics, chunk and metadata indexes, summary offsets).
/// Every topic shares one chunk at a time, in the order the messages are written; a message
/// written after later ones (a controller's status that trails its cycle) can make two chunks
/// overlap in log time, which MCAP readers handle (they merge by log time, or read in file
/// order).
pub struct McapWriter {
    first: PathBuf,
    options: RecordOptions,
    /// 0 for the first file, n for `<stem>-000n`.
    part_index: u32,
    /// `None` once finished (or when the next part could not be opened).
    part: Option<Part>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    compressor: Compressor,
    /// Bytes of the parts already finished.
    bytes_done: u64,
    messages: u64,
    /// Set by [`McapWriter::finish`]: nothing more is written.
    finished: bool,
    /// What the disk refused (the writer drops and counts while it does).
    loss: WriteLoss,
    /// While the disk refuses: when to try a new part.
    retry_at: Option<Instant>,
    /// The first log time written, and the last one flushed whole (the loss's loop times are
    /// counted from the first).
    origin_ns: Option<u64>,
    flushed_ns: u64,
    deleted: Deleted,
}

impl McapWriter {
    /// Creates (or truncates) the recording's first file at `path` and removes rotated parts a
    /// previous recording left beside it (`<stem>-0001.<ext>` on, up to the first missing one), so
    /// [`parts`](crate::parts) never mixes two runs.
    pub fn create(path: impl AsRef<Path>, options: RecordOptions) -> Result<Self, RecordError> {
        let first = path.as_ref().to_path_buf();
        for (i, stale) in all_parts(&first) {
            if i > 0 {
                std::fs::remove_file(&stale).map_err(|e| RecordError::io(&stale, e))?;
            }
        }
        let part = Part::open(first.clone(), &[])?;
        Ok(Self {
            first,
            compressor: Compressor::new(options.compression, options.level),
            options,
            part_index: 0,
            part: Some(part),
            metadata: Vec::new(),
            bytes_done: 0,
            messages: 0,
            finished: false,
            loss: WriteLoss::default(),
            retry_at: None,
            origin_ns: None,
            flushed_ns: 0,
            deleted: Deleted::default(),
        })
    }

    /// Loop time (s since the first message) of log time `ns`.
    fn loop_s(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.origin_ns.unwrap_or(ns)) as f64 * 1e-9
    }

    /// A write of the current part (or the opening of the next) failed with `e` at log time
    /// `at_ns`: cut the part back to its last flush, count what is lost, try a new part in a
    /// second. Errors other than I/O are returned as they are.
    fn refused(&mut self, e: RecordError, at_ns: u64, counting: u64) -> Result<(), RecordError> {
        if !matches!(e, RecordError::Io { .. } | RecordError::Mcap { .. }) {
            return Err(e);
        }
        let mut lost = counting;
        if let Some(part) = self.part.take() {
            let (in_part, kept) = part.cut_back();
            lost += in_part;
            self.messages -= in_part;
            self.bytes_done += kept;
        }
        if self.retry_at.is_none() {
            self.loss.episodes += 1;
        }
        let (from, to) = (
            self.loop_s(self.flushed_ns.max(self.origin_ns.unwrap_or(0))),
            self.loop_s(at_ns),
        );
        self.loss.add(lost, 0, from.min(to), to);
        self.loss.last_error = Some(e.to_string());
        self.retry_at = Some(Instant::now() + RETRY_EVERY);
        Ok(())
    }

    /// Whether a part is open to write to: after a refusal, a new part is tried once a second.
    fn writable(&mut self) -> Result<bool, RecordError> {
        if self.part.is_some() {
            return Ok(true);
        }
        if self.finished {
            return Err(RecordError::Closed);
        }
        if self.retry_at.is_some_and(|t| Instant::now() < t) {
            return Ok(false);
        }
        Ok(self.open_next_part())
    }

    /// Opens part `part_index + 1`; on failure removes what was made of it and tries again in
    /// a second.
    fn open_next_part(&mut self) -> bool {
        let path = part_path(&self.first, self.part_index + 1);
        match Part::open(path.clone(), &self.metadata) {
            Ok(part) => {
                self.part = Some(part);
                self.part_index += 1;
                self.retry_at = None;
                if let Some(r) = &self.options.retention {
                    let d = r.enforce();
                    self.deleted.parts += d.parts;
                    self.deleted.bytes += d.bytes;
                }
                true
            }
            Err(e) => {
                let _ = std::fs::remove_file(&path);
                if self.retry_at.is_none() {
                    self.loss.episodes += 1;
                }
                self.loss.last_error = Some(e.to_string());
                self.retry_at = Some(Instant::now() + RETRY_EVERY);
                false
            }
        }
    }

    /// What the disk refused so far (messages dropped, their loop times, the last error).
    pub fn loss(&self) -> &WriteLoss {
        &self.loss
    }

    /// What retention deleted so far, at this writer's rotations.
    pub fn deleted(&self) -> Deleted {
        self.deleted
    }

    /// Adds a metadata record `name` (replacing an earlier one of that name for the parts to
    /// come): written into the current file now and into every later part at its start.
    pub fn metadata(
        &mut self,
        name: &str,
        map: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        if self.finished {
            return Err(RecordError::Closed);
        }
        let written = match self.part.as_mut() {
            Some(part) => part.write_metadata(name, &map),
            None => Ok(()), // it goes into the next part, at its start
        };
        match self.metadata.iter_mut().find(|(n, _)| n == name) {
            Some(slot) => slot.1 = map,
            None => self.metadata.push((name.to_owned(), map)),
        }
        match written {
            Err(e) => self.refused(e, self.flushed_ns, 0),
            ok => ok,
        }
    }

    /// Writes `msg` on its own channel ([`Recordable::route`]: `/sensor`,
    /// `/source/<id>/command`, …), registering schema and channel on first use in this part.
    pub fn record<T: Recordable>(&mut self, log_time_ns: u64, msg: &T) -> Result<(), RecordError> {
        self.write_keyed(Key::Route(msg.route()), msg.sequence(), log_time_ns, msg)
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
        self.write_keyed(Key::Topic(topic), Some(sequence), log_time_ns, msg)
    }

    fn write_keyed<T: Recordable>(
        &mut self,
        key: Key<'_>,
        sequence: Option<u64>,
        log_time_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.origin_ns.get_or_insert(log_time_ns);
        if !self.writable()? {
            let t = self.loop_s(log_time_ns);
            self.loss.add(1, 0, t, t);
            return Ok(());
        }
        match self.write_to_part(key, sequence, log_time_ns, msg) {
            Err(e) => self.refused(e, log_time_ns, 1),
            ok => ok,
        }
    }

    fn write_to_part<T: Recordable>(
        &mut self,
        key: Key<'_>,
        sequence: Option<u64>,
        log_time_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.rotate_if_due(log_time_ns)?;
        let chunk_size = self.options.chunk_size;
        let Some(part) = self.part.as_mut() else {
            let t = self.loop_s(log_time_ns);
            self.loss.add(1, 0, t, t);
            return Ok(());
        };

        let known = match &key {
            Key::Route(r) => part.routes.iter().any(|(known, _)| known == r),
            Key::Topic(t) => part.topics.contains_key(*t),
        };
        if !known {
            let topic = match &key {
                Key::Route(r) => r.topic(),
                Key::Topic(t) => (*t).into(),
            };
            let id = part.register(&topic, T::SCHEMA_NAME, FILE_DESCRIPTOR_SET)?;
            let chan = Chan { id, count: 0 };
            match key {
                Key::Route(r) => part.routes.push((r, chan)),
                Key::Topic(t) => {
                    part.topics.insert(t.to_owned(), chan);
                }
            };
        }
        // A chunk past the target is closed before the next message goes in.
        if part.chunk.records.len() as u64 > chunk_size {
            part.close_chunk(&mut self.compressor)?;
        }
        let chan = match key {
            Key::Route(r) => part
                .routes
                .iter_mut()
                .find(|(known, _)| *known == r)
                .map(|(_, c)| c),
            Key::Topic(t) => part.topics.get_mut(t),
        }
        .expect("registered above");
        let id = chan.id;
        let chunk = &mut part.chunk;
        let offset = chunk.records.len();
        let mut e = Enc(&mut chunk.records);
        let at = e.begin_record(op::MESSAGE);
        // MCAP's sequence is 32 bits: keep the low ones of the loop's seq.
        e.u16(id)
            .u32(sequence.unwrap_or(chan.count) as u32)
            .u64(log_time_ns)
            .u64(log_time_ns);
        msg.encode_raw(&mut chunk.records);
        Enc(&mut chunk.records).end_record(at);
        chan.count += 1;

        let entries = match chunk.index.iter().position(|(c, _)| *c == id) {
            Some(i) => &mut chunk.index[i].1,
            None => {
                chunk.index.push((id, Vec::with_capacity(1024)));
                &mut chunk.index.last_mut().expect("pushed").1
            }
        };
        entries.push((log_time_ns, offset as u64));
        if chunk.messages == 0 {
            (chunk.start, chunk.end) = (log_time_ns, log_time_ns);
        } else {
            chunk.start = chunk.start.min(log_time_ns);
            chunk.end = chunk.end.max(log_time_ns);
        }
        chunk.messages += 1;

        part.messages += 1;
        part.log_time_bounds = Some(match part.log_time_bounds {
            None => (log_time_ns, log_time_ns),
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
        });
        part.first_log_time.get_or_insert(log_time_ns);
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
        let open = &part.chunk;
        let opens_chunk = open.messages == 0 || open.records.len() as u64 > o.chunk_size;
        let chunks = part.chunks_written + u64::from(open.messages > 0);
        let by_chunks = opens_chunk && chunks >= o.max_chunks_per_part.max(1);
        if started && (by_bytes || by_time || by_chunks) {
            self.finish_part()?;
            // Refused: no part is open, the message is counted lost, a new one tried later.
            self.open_next_part();
        }
        Ok(())
    }

    /// Finishes the open part; on a refused write the part stays, for [`Self::refused`] to
    /// cut back.
    fn finish_part(&mut self) -> Result<(), RecordError> {
        if let Some(part) = self.part.as_mut() {
            part.finish(&mut self.compressor)?;
            self.bytes_done += part.bytes();
            self.part = None;
        }
        Ok(())
    }

    /// Ends the open chunks and hands every byte written so far to the kernel (no fsync):
    /// after it, a `kill -9` of the process loses nothing written before. Call it once a second;
    /// each call ends the chunks, so calling it far more often costs compression and index memory.
    ///
    /// A flush the disk refuses cuts the part back to the last one that succeeded and counts
    /// the messages since as lost ([`Self::loss`]); the recording goes on in a new part once
    /// the disk takes writes again.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if self.finished {
            return Err(RecordError::Closed);
        }
        let Some(part) = self.part.as_mut() else {
            return Ok(()); // refused a moment ago: the next message tries a new part
        };
        let at = part.log_time_bounds.map_or(self.flushed_ns, |(_, b)| b);
        match part.flush(&mut self.compressor) {
            Ok(()) => {
                self.flushed_ns = at;
                Ok(())
            }
            Err(e) => self.refused(e, at, 0),
        }
    }

    /// Finishes the current file (summary section and footer). Later writes return
    /// [`RecordError::Closed`]; a second call does nothing. A finish the disk refuses leaves
    /// the part cut back to its last flush (read as a killed run's) and counts the loss.
    pub fn finish(&mut self) -> Result<(), RecordError> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        let at = self
            .part
            .as_ref()
            .and_then(|p| p.log_time_bounds)
            .map_or(self.flushed_ns, |(_, b)| b);
        match self.finish_part() {
            Err(e) => self.refused(e, at, 0),
            ok => ok,
        }
    }

    /// Bytes written to the recording's files so far (including what sits in the write buffer,
    /// not the open chunks).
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
        let _ = self.finish();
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
