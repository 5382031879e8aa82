//! The fast reading path: one part read with positional reads, record by record, chunks
//! decompressed whole (only those holding a wanted topic), payloads lent to the caller.
//!
//! It keeps the crash tolerance of the streaming reader: a chunk is checked against its CRC
//! before any of its messages is handed out, and the first thing that does not add up (a torn
//! record, a bad CRC, no footer, a bad summary CRC, no closing magic) ends the part as damaged,
//! after everything complete before it.

use std::fs::File;
use std::io;
use std::os::unix::fs::FileExt;
use std::path::Path;

use crate::codec::Decompressor;
use crate::format::{op, Dec, FOOTER_BODY, MAGIC, MESSAGE_HEADER, RECORD_PREFIX};
use crate::writer::LIBRARY;

/// Whether a header's `library` is this crate's writer's, of any version (see [`LIBRARY`]).
fn is_ours(library: &str) -> bool {
    let (name, mark) = LIBRARY.split_once('/').expect("name/version");
    let mark = &mark[mark.find(' ').unwrap_or(mark.len())..];
    library.starts_with(name) && library.ends_with(mark) && !mark.is_empty()
}

/// The largest chunk read or decompressed: twice the largest `record.chunk_kib` a writer may
/// use (a chunk ends at the first message past it). A header asking for more is damage, so a
/// corrupt or hostile file (a zstd bomb) costs at most a few chunks of memory.
pub const MAX_CHUNK: u64 = 32 << 20;

/// A message lent to a visitor ([`RecordingReader::visit`](crate::RecordingReader::visit)):
/// its payload points into the decompressed chunk.
#[derive(Debug, Clone, Copy)]
pub struct MessageRef<'a> {
    /// Its topic.
    pub topic: &'a str,
    /// Its channel id in this part.
    pub channel_id: u16,
    /// The MCAP sequence (the low 32 bits of the loop's seq, or the channel's running count).
    pub sequence: u32,
    /// The log time (ns).
    pub log_time_ns: u64,
    /// The publish time (ns).
    pub publish_time_ns: u64,
    /// The payload (a protobuf message).
    pub payload: &'a [u8],
}

/// Why a scan stopped: the file (a damage, with the reason) or the visitor.
pub(crate) enum Stop<E> {
    Damage(String),
    Visitor(E),
}

impl<E> From<io::Error> for Stop<E> {
    fn from(e: io::Error) -> Self {
        if e.kind() == io::ErrorKind::UnexpectedEof {
            Stop::Damage(CUT_SHORT.to_owned())
        } else {
            Stop::Damage(e.to_string())
        }
    }
}

/// How every reason the file just ends with begins (what a killed writer leaves): the
/// reader tells a kill from damage by it.
pub(crate) const CUT_SHORT: &str = "unexpected end of file";

fn damage<E>(what: impl Into<String>) -> Stop<E> {
    Stop::Damage(what.into())
}

/// Positional reads of one file through a small window (record headers are small and close
/// together; chunk data is read straight into its buffer).
struct PartFile {
    file: File,
    len: u64,
    win: Vec<u8>,
    win_off: u64,
}

const WINDOW: usize = 4096;

impl PartFile {
    fn at(&mut self, off: u64, n: usize) -> io::Result<&[u8]> {
        let end = off
            .checked_add(n as u64)
            .filter(|&e| e <= self.len)
            .ok_or(io::ErrorKind::UnexpectedEof)?;
        let win_end = self.win_off + self.win.len() as u64;
        if !(off >= self.win_off && end <= win_end) {
            let want = (n.max(WINDOW) as u64).min(self.len - off) as usize;
            self.win.resize(want, 0);
            self.file.read_exact_at(&mut self.win, off)?;
            self.win_off = off;
        }
        let start = (off - self.win_off) as usize;
        Ok(&self.win[start..start + n])
    }

    fn read_into(&mut self, off: u64, n: usize, buf: &mut Vec<u8>) -> io::Result<()> {
        if off.checked_add(n as u64).is_none_or(|e| e > self.len) {
            return Err(io::ErrorKind::UnexpectedEof.into());
        }
        buf.resize(n, 0);
        self.file.read_exact_at(buf, off)
    }

    /// Opcode and body length of the record at `off`.
    fn record(&mut self, off: u64) -> io::Result<(u8, u64)> {
        let b = self.at(off, RECORD_PREFIX)?;
        Ok((
            b[0],
            u64::from_le_bytes(b[1..9].try_into().expect("8 bytes")),
        ))
    }
}

/// A channel of the part: its topic, and whether the visitor wants it (asked once).
pub(crate) struct Channel {
    topic: String,
    wanted: bool,
}

/// Buffers kept from part to part.
#[derive(Default)]
pub(crate) struct Buffers {
    compressed: Vec<u8>,
    records: Vec<u8>,
    decompressor: Decompressor,
}

/// Where a scan's findings go, in file order.
pub(crate) trait Out {
    /// A channel record outside the chunks (or in the summary), its body.
    fn channel(&mut self, body: &[u8]) -> Result<(), Stop<()>>;
    /// A chunk's records, decompressed and CRC-checked (the buffer may be swapped for another).
    fn records(&mut self, records: &mut Vec<u8>) -> Result<(), Stop<()>>;
    /// A message record outside the chunks, its body.
    fn message(&mut self, body: &[u8]) -> Result<(), Stop<()>>;
    /// A metadata record.
    fn metadata(&mut self, name: &str, map: std::collections::BTreeMap<String, String>);
}

/// Reads one part. `Ok` when it ended cleanly (footer, summary CRC, closing magic).
///
/// `wants` says which topics are read: a chunk holding none of them is passed over when that is
/// safe (see below); `chunks: false` reads only the records outside the chunks.
pub(crate) fn scan_part(
    path: &Path,
    wants: &dyn Fn(&str) -> bool,
    chunks: bool,
    out: &mut dyn Out,
    bufs: &mut Buffers,
) -> Result<(), Stop<()>> {
    type E = ();
    let file = File::open(path).map_err(|e| damage::<E>(e.to_string()))?;
    let len = file
        .metadata()
        .map_err(|e| damage::<E>(e.to_string()))?
        .len();
    let mut pf = PartFile {
        file,
        len,
        win: Vec::with_capacity(WINDOW),
        win_off: 0,
    };
    if pf.at(0, MAGIC.len())? != MAGIC {
        return Err(damage("not an MCAP file (bad magic)"));
    }
    let mut channels: Vec<Option<Channel>> = Vec::new();
    let mut pos = MAGIC.len() as u64;

    // Can a chunk of unwanted channels be passed over? Only when no channel can be defined
    // inside it unseen: the file says its channels are all outside the chunks (this writer), or
    // the summary has listed every channel up front.
    let mut skippable = false;
    if let Ok((op::HEADER, n)) = pf.record(pos) {
        if let Ok(body) = pf.at(pos + RECORD_PREFIX as u64, n as usize) {
            let mut d = Dec::new(body);
            let _profile = d.str();
            skippable = d.str().is_some_and(is_ours);
        }
    }
    if chunks && !skippable {
        skippable = summary_channels(&mut pf, &mut channels, wants, out)?;
    }

    // Where the record being read starts: a damage names it.
    let mut at = pos;
    let result = (|| -> Result<(), Stop<()>> {
        loop {
            let (opcode, n) = {
                at = pos;
                pf.record(pos)?
            };
            let body = pos + RECORD_PREFIX as u64;
            let end = body
                .checked_add(n)
                .filter(|&e| e <= len)
                .ok_or_else(|| damage::<E>(format!("{CUT_SHORT} (a torn record)")))?;
            match opcode {
                op::CHANNEL => {
                    let b = pf.at(body, n as usize)?;
                    add_channel(&mut channels, b, wants)
                        .ok_or_else(|| damage::<E>("a malformed channel record"))?;
                    out.channel(b)?;
                }
                op::METADATA => {
                    let b = pf.at(body, n as usize)?;
                    let (name, map) = parse_metadata(b)
                        .ok_or_else(|| damage::<E>("a malformed metadata record"))?;
                    out.metadata(&name, map);
                }
                op::MESSAGE if chunks => {
                    let b = pf.at(body, n as usize)?;
                    out.message(b)?;
                }
                op::CHUNK => {
                    pos = chunk(&mut pf, body, end, &channels, chunks, out, bufs, skippable)?;
                    continue;
                }
                op::DATA_END | op::FOOTER => {
                    // The summary and footer: checked as the streaming reader checks them.
                    let (from, check_crc) = if opcode == op::DATA_END {
                        (end, true)
                    } else {
                        (pos, false)
                    };
                    return summary_and_footer(&mut pf, from, check_crc);
                }
                _ => {}
            }
            pos = end;
        }
    })();
    result.map_err(|e| match e {
        Stop::Damage(why) => Stop::Damage(format!("{why} (the record at byte {at})")),
        other => other,
    })
}

/// A chunk at `body..end`: decompressed, checked and handed on if it may hold a wanted channel.
/// Returns where the next record starts (after its message indexes).
#[allow(clippy::too_many_arguments)]
fn chunk(
    pf: &mut PartFile,
    body: u64,
    end: u64,
    channels: &[Option<Channel>],
    chunks: bool,
    out: &mut dyn Out,
    bufs: &mut Buffers,
    skippable: bool,
) -> Result<u64, Stop<()>> {
    type E = ();
    const FIXED: usize = 8 + 8 + 8 + 4 + 4;
    let h = pf.at(body, FIXED)?;
    let uncompressed_size = u64::from_le_bytes(h[16..24].try_into().expect("8"));
    let crc = u32::from_le_bytes(h[24..28].try_into().expect("4"));
    let name_len = u32::from_le_bytes(h[28..32].try_into().expect("4")) as u64;
    let data = body + FIXED as u64 + name_len + 8;
    if data > end {
        return Err(damage("a chunk header longer than its record"));
    }
    let name_and_size = pf.at(body + FIXED as u64, name_len as usize + 8)?;
    let name = std::str::from_utf8(&name_and_size[..name_len as usize])
        .map_err(|_| damage::<E>("a chunk compression that is not UTF-8"))?
        .to_owned();
    let compressed_size = u64::from_le_bytes(
        name_and_size[name_len as usize..]
            .try_into()
            .expect("8 bytes"),
    );
    if data.checked_add(compressed_size).is_none_or(|e| e > end) {
        return Err(damage("a chunk's data longer than its record"));
    }

    // Its message indexes, which follow it: which channels it holds. Known only once the
    // record after them is in the file (a file cut among them lists only some).
    let mut next = end;
    let mut indexed: Vec<u16> = Vec::new();
    let mut complete = false;
    while next + RECORD_PREFIX as u64 <= pf.len {
        let (opcode, n) = pf.record(next)?;
        if opcode != op::MESSAGE_INDEX {
            complete = true;
            break;
        }
        // Checked: a length near 2^64 must not wrap to a small end (and loop for ever).
        let rec_end = (next + RECORD_PREFIX as u64).checked_add(n);
        let Some(rec_end) = rec_end.filter(|&e| e <= pf.len && n >= 2) else {
            // Torn: the caller finds it when it reads on from `next`.
            break;
        };
        let id = pf.at(next + RECORD_PREFIX as u64, 2)?;
        indexed.push(u16::from_le_bytes([id[0], id[1]]));
        next = rec_end;
    }
    if !chunks {
        return Ok(next);
    }
    let wanted = !skippable
        || !complete
        || indexed.is_empty()
        || indexed.iter().any(|&id| {
            channels
                .get(usize::from(id))
                .and_then(Option::as_ref)
                .is_none_or(|c| c.wanted)
        });
    if !wanted {
        return Ok(next);
    }

    let size = usize::try_from(uncompressed_size)
        .ok()
        .filter(|_| uncompressed_size <= MAX_CHUNK && compressed_size <= MAX_CHUNK)
        .ok_or_else(|| {
            damage::<E>(format!(
                "a chunk of {uncompressed_size} bytes ({compressed_size} compressed): more than the {} MiB a chunk may hold",
                MAX_CHUNK >> 20
            ))
        })?;
    pf.read_into(data, compressed_size as usize, &mut bufs.compressed)?;
    let mut records = std::mem::take(&mut bufs.records);
    if name.is_empty() {
        std::mem::swap(&mut records, &mut bufs.compressed);
        if records.len() != size {
            bufs.records = records;
            return Err(damage(
                "an uncompressed chunk whose size is not its header's",
            ));
        }
    } else if let Err(e) = bufs
        .decompressor
        .decompress(&name, &bufs.compressed, size, &mut records)
    {
        bufs.records = records;
        return Err(damage(e.to_string()));
    }
    if crc != 0 {
        let calculated = crc32fast::hash(&records);
        if calculated != crc {
            bufs.records = records;
            return Err(damage(format!(
                "chunk CRC mismatch (saved {crc:#x}, calculated {calculated:#x})"
            )));
        }
    }
    let result = out.records(&mut records);
    records.clear();
    bufs.records = records;
    result.map(|()| next)
}

/// Hands `f` the wanted messages of a chunk's records; channel records in it join `channels`.
pub(crate) fn visit_records<E, F>(
    records: &[u8],
    channels: &mut Vec<Option<Channel>>,
    wants: &dyn Fn(&str) -> bool,
    f: &mut F,
) -> Result<(), Stop<E>>
where
    F: FnMut(&MessageRef<'_>) -> Result<(), E>,
{
    let mut i = 0usize;
    while i < records.len() {
        let head = records
            .get(i..i + RECORD_PREFIX)
            .ok_or_else(|| damage::<E>("a record cut short inside a chunk"))?;
        let opcode = head[0];
        let n = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        let start = i + RECORD_PREFIX;
        let stop = usize::try_from(n)
            .ok()
            .and_then(|n| start.checked_add(n))
            .filter(|&e| e <= records.len())
            .ok_or_else(|| damage::<E>("a record cut short inside a chunk"))?;
        let b = &records[start..stop];
        match opcode {
            op::MESSAGE => visit_message(b, channels, f)?,
            op::CHANNEL => add_channel(channels, b, wants)
                .ok_or_else(|| damage::<E>("a malformed channel record"))?,
            _ => {}
        }
        i = stop;
    }
    Ok(())
}

pub(crate) fn visit_message<E, F>(
    b: &[u8],
    channels: &[Option<Channel>],
    f: &mut F,
) -> Result<(), Stop<E>>
where
    F: FnMut(&MessageRef<'_>) -> Result<(), E>,
{
    let h = b
        .get(..MESSAGE_HEADER)
        .ok_or_else(|| damage::<E>("a message record too short"))?;
    let channel_id = u16::from_le_bytes([h[0], h[1]]);
    let c = channels
        .get(usize::from(channel_id))
        .and_then(Option::as_ref)
        .ok_or_else(|| damage::<E>(format!("a message on unknown channel {channel_id}")))?;
    if !c.wanted {
        return Ok(());
    }
    let m = MessageRef {
        topic: &c.topic,
        channel_id,
        sequence: u32::from_le_bytes(h[2..6].try_into().expect("4")),
        log_time_ns: u64::from_le_bytes(h[6..14].try_into().expect("8")),
        publish_time_ns: u64::from_le_bytes(h[14..22].try_into().expect("8")),
        payload: &b[MESSAGE_HEADER..],
    };
    f(&m).map_err(Stop::Visitor)
}

/// The topic and message encoding of a channel record's body.
pub(crate) fn channel_encoding(body: &[u8]) -> Option<(&str, &str)> {
    let mut d = Dec::new(body);
    d.u16()?;
    d.u16()?;
    let topic = d.str()?;
    Some((topic, d.str()?))
}

pub(crate) fn add_channel(
    channels: &mut Vec<Option<Channel>>,
    body: &[u8],
    wants: &dyn Fn(&str) -> bool,
) -> Option<()> {
    let mut d = Dec::new(body);
    let id = usize::from(d.u16()?);
    let _schema = d.u16()?;
    let topic = d.str()?;
    if channels.len() <= id {
        channels.resize_with(id + 1, || None);
    }
    if channels[id].as_ref().is_none_or(|c| c.topic != topic) {
        let wanted = wants(topic);
        channels[id] = Some(Channel {
            topic: topic.to_owned(),
            wanted,
        });
    }
    Some(())
}

fn parse_metadata(body: &[u8]) -> Option<(String, std::collections::BTreeMap<String, String>)> {
    let mut d = Dec::new(body);
    let name = d.str()?.to_owned();
    let mut m = Dec::new(d.prefixed()?);
    let mut map = std::collections::BTreeMap::new();
    while !m.at_end() {
        let k = m.str()?.to_owned();
        let v = m.str()?.to_owned();
        map.insert(k, v);
    }
    Some((name, map))
}

/// The footer at the end of the file, if it is there and its summary's CRC is right: the
/// summary's channels go into `channels` and to `out`. Whether it was.
fn summary_channels(
    pf: &mut PartFile,
    channels: &mut Vec<Option<Channel>>,
    wants: &dyn Fn(&str) -> bool,
    out: &mut dyn Out,
) -> Result<bool, Stop<()>> {
    let Some(found) = summary_channel_records(pf) else {
        return Ok(false);
    };
    for b in found {
        if add_channel(channels, &b, wants).is_none() {
            return Ok(false);
        }
        out.channel(&b)?;
    }
    Ok(true)
}

/// The channel records of the summary, if the footer is there and the summary's CRC is right.
fn summary_channel_records(pf: &mut PartFile) -> Option<Vec<Vec<u8>>> {
    let tail = (RECORD_PREFIX + FOOTER_BODY + MAGIC.len()) as u64;
    let footer_at = pf.len.checked_sub(tail)?;
    let t = pf.at(footer_at, tail as usize).ok()?.to_vec();
    if &t[t.len() - MAGIC.len()..] != MAGIC || t[0] != op::FOOTER {
        return None;
    }
    let mut d = Dec::new(&t[RECORD_PREFIX..]);
    let summary_start = d.u64()?;
    let _offsets = d.u64()?;
    let crc = d.u32()?;
    if summary_start == 0 || summary_start > footer_at {
        return None;
    }
    let mut buf = Vec::new();
    let n = (footer_at - summary_start) as usize;
    pf.read_into(summary_start, n, &mut buf).ok()?;
    if crc != 0 {
        let mut h = crc32fast::Hasher::new();
        h.update(&buf);
        h.update(&t[..RECORD_PREFIX + 16]);
        if h.finalize() != crc {
            return None;
        }
    }
    let mut found = Vec::new();
    let mut i = 0;
    while i < buf.len() {
        let opcode = *buf.get(i)?;
        let n =
            usize::try_from(u64::from_le_bytes(buf.get(i + 1..i + 9)?.try_into().ok()?)).ok()?;
        let end = i.checked_add(RECORD_PREFIX)?.checked_add(n)?;
        let b = buf.get(i + RECORD_PREFIX..end)?;
        if opcode == op::CHANNEL {
            found.push(b.to_vec());
        }
        i = end;
    }
    Some(found)
}

/// From `from` (the summary section, or the footer): records up to the footer, its summary
/// CRC (of everything after the data end), then the closing magic.
fn summary_and_footer(pf: &mut PartFile, from: u64, check_crc: bool) -> Result<(), Stop<()>> {
    type E = ();
    let mut rest = Vec::new();
    pf.read_into(from, (pf.len - from) as usize, &mut rest)?;
    let mut i = 0usize;
    loop {
        let head = rest
            .get(i..i + RECORD_PREFIX)
            .ok_or_else(|| damage::<E>(format!("{CUT_SHORT} (in the summary)")))?;
        let opcode = head[0];
        let n = usize::try_from(u64::from_le_bytes(head[1..9].try_into().expect("8 bytes")))
            .unwrap_or(usize::MAX);
        let stop = (i + RECORD_PREFIX)
            .checked_add(n)
            .filter(|&e| e <= rest.len())
            .ok_or_else(|| damage::<E>(format!("{CUT_SHORT} (in the summary)")))?;
        if opcode == op::FOOTER {
            if n < FOOTER_BODY {
                return Err(damage("a footer too short"));
            }
            let saved = u32::from_le_bytes(
                rest[i + RECORD_PREFIX + 16..i + RECORD_PREFIX + 20]
                    .try_into()
                    .expect("4 bytes"),
            );
            let calculated = crc32fast::hash(&rest[..i + RECORD_PREFIX + 16]);
            if check_crc && saved != 0 && saved != calculated {
                return Err(damage(format!(
                    "summary CRC mismatch (saved {saved:#x}, calculated {calculated:#x})"
                )));
            }
            return match rest.get(stop..stop + MAGIC.len()) {
                Some(m) if m == MAGIC => Ok(()),
                Some(_) => Err(damage("bad magic at the end")),
                None => Err(damage(format!("{CUT_SHORT} (before the closing magic)"))),
            };
        }
        i = stop;
    }
}

/// What the reading thread hands the visiting thread, in file order.
enum Item {
    /// Part `i` begins.
    Part(usize),
    /// A channel record.
    Channel(Vec<u8>),
    /// A chunk's records.
    Records(Vec<u8>),
    /// A message record outside the chunks.
    Message(Vec<u8>),
    /// The part is damaged here: nothing more is read.
    Damage(String),
}

/// The reading side of a pipelined visit: sends what it finds, gets used buffers back.
struct Pipe {
    tx: std::sync::mpsc::SyncSender<Item>,
    free: std::sync::mpsc::Receiver<Vec<u8>>,
}

impl Pipe {
    fn send(&self, item: Item) -> Result<(), Stop<()>> {
        // The visiting side has stopped: so does this one.
        self.tx.send(item).map_err(|_| Stop::Visitor(()))
    }
}

impl Out for Pipe {
    fn channel(&mut self, body: &[u8]) -> Result<(), Stop<()>> {
        self.send(Item::Channel(body.to_vec()))
    }
    fn records(&mut self, records: &mut Vec<u8>) -> Result<(), Stop<()>> {
        let spare = self.free.try_recv().unwrap_or_default();
        self.send(Item::Records(std::mem::replace(records, spare)))
    }
    fn message(&mut self, body: &[u8]) -> Result<(), Stop<()>> {
        self.send(Item::Message(body.to_vec()))
    }
    fn metadata(&mut self, _: &str, _: std::collections::BTreeMap<String, String>) {}
}

/// How a visit of several parts ended.
pub(crate) struct Visited<E> {
    /// Parts begun (their count from the first one given).
    pub begun: usize,
    /// The part (its index among those given) and the reason reading stopped short.
    pub damage: Option<(usize, String)>,
    /// The visitor's error, if it stopped the visit.
    pub error: Option<E>,
}

/// Visits `parts` in order, on two threads: one reads, decompresses and checks the chunks (a
/// few chunks ahead, in bounded memory), this one hands the wanted messages to `f`.
pub(crate) fn visit_parts<E, F>(
    parts: &[std::path::PathBuf],
    wants: &(dyn Fn(&str) -> bool + Sync),
    f: &mut F,
) -> Visited<E>
where
    F: FnMut(&MessageRef<'_>) -> Result<(), E>,
{
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Item>(3);
        let (free_tx, free_rx) = std::sync::mpsc::channel::<Vec<u8>>();
        scope.spawn(move || {
            let mut pipe = Pipe { tx, free: free_rx };
            let mut bufs = Buffers::default();
            for (i, path) in parts.iter().enumerate() {
                if pipe.send(Item::Part(i)).is_err() {
                    return;
                }
                match scan_part(path, wants, true, &mut pipe, &mut bufs) {
                    Ok(()) => {}
                    Err(Stop::Damage(reason)) => {
                        let _ = pipe.send(Item::Damage(reason));
                        return;
                    }
                    Err(Stop::Visitor(())) => return,
                }
            }
        });
        let mut out = Visited {
            begun: 0,
            damage: None,
            error: None,
        };
        let mut channels: Vec<Option<Channel>> = Vec::new();
        for item in rx {
            let part = out.begun.saturating_sub(1);
            let r = match item {
                Item::Part(i) => {
                    out.begun = i + 1;
                    channels.clear();
                    Ok(())
                }
                Item::Channel(b) => add_channel(&mut channels, &b, wants)
                    .ok_or_else(|| damage::<E>("a malformed channel record")),
                Item::Records(b) => {
                    let r = visit_records(&b, &mut channels, wants, f);
                    let _ = free_tx.send(b);
                    r
                }
                Item::Message(b) => visit_message(&b, &channels, f),
                Item::Damage(reason) => Err(Stop::Damage(reason)),
            };
            match r {
                Ok(()) => {}
                Err(Stop::Damage(reason)) => {
                    out.damage = Some((part, reason));
                    break;
                }
                Err(Stop::Visitor(e)) => {
                    out.error = Some(e);
                    break;
                }
            }
        }
        // Leaving drops the receiver: the reading thread stops at its next send.
        out
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_writers_library_is_recognised_whatever_its_version() {
        assert!(super::is_ours(super::LIBRARY));
        assert!(super::is_ours(
            "torqueloop-record/9.9.9 (channels outside chunks)"
        ));
        assert!(!super::is_ours("torqueloop-record/0.1.0"));
        assert!(!super::is_ours("mcap-rs-0.26.0"));
    }
}
