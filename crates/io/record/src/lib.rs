//! One-file MCAP recordings of a run: what the loop sampled, commanded and decided, in a file
//! Foxglove opens without a plugin and any MCAP reader decodes.
//!
//! This crate's one job is the recording: the message types, defined once in a `.proto` ([`msg`]),
//! a streaming, rotating writer ([`McapWriter`]) and a reader that survives a cut-short file
//! ([`RecordingReader`]: an iterator over owned messages, and [`RecordingReader::visit`], which
//! lends the payloads of the topics asked for and decompresses only the chunks holding them).
//!
//! # Channels
//!
//! | topic | message | one per |
//! |---|---|---|
//! | `/sensor` | [`SensorMsg`] | sample k |
//! | `/source/<id>/command` | [`CommandMsg`] | command a source sent for k that the plant did not apply (created on first use; the applied one is the cycle's) |
//! | `/controller/<id>/status` | [`StatusMsg`] | controller status for k (created on first use) |
//! | `/cycle` | [`CycleMsg`] | plant cycle k, with its loop stages (ns) |
//! | `/events` | [`EventMsg`] | swap, handover or fallback |
//! | `/latency` | [`LatencyMsg`] | stage and second |
//!
//! Every message is protobuf, defined once in `proto/torqueloop.proto` ([`msg`]): the Rust types
//! are generated from it at build time, and its compiled `FileDescriptorSet` is the schema of
//! every channel (schema and message encoding `protobuf`, MCAP's well-known profile that
//! Foxglove reads natively and PyPI `mcap-protobuf-support` decodes from the file alone).
//! Doubles go on the wire as fixed64, so every value reads back bit-exact, NaN included —
//! which `torqueloop replay` needs to reproduce commands bit for bit from the recorded samples.
//! Compressed chunks ([`Compression`]: zstd by default, lz4 or none) take the bytes to about
//! half. A recording of format 1 (JSON messages, written before) is refused
//! with [`RecordError::Format`], which names both formats.
//! Log times are the caller's (the plant's: the run's start plus k · Ts, in ns).
//!
//! # Files
//!
//! The recording starts at the path given (`run.mcap`). When a rotation limit of
//! [`RecordOptions`] is crossed (bytes, seconds of log time, chunk count) the writer finishes
//! that file (summary and footer) and goes on in `run-0001.mcap`, `run-0002.mcap`, … beside it;
//! each part is a complete MCAP file with its own schemas, channels and every metadata record
//! ([`McapWriter::metadata`]; [`build_identity`] and the resolved config are the ones to give).
//! [`parts`] lists them in order.
//!
//! # Crashes
//!
//! Messages go into chunks that reach the file whole once closed (every topic shares the open
//! chunk); [`McapWriter::flush`], once a second, closes it and hands the bytes to the kernel. A `kill -9` therefore
//! loses at most the last second: the file then lacks its summary and footer and may end in a
//! torn chunk. [`RecordingReader`] yields every message of every complete (CRC-checked) chunk
//! and then reports [`truncated`](RecordingReader::truncated) instead of failing.
#![deny(missing_docs)]

use std::collections::BTreeMap;
use std::path::Path;

mod codec;
mod format;
pub mod layout;
pub mod msg;
mod reader;
mod scan;
mod writer;

pub use codec::{Compression, ZSTD_LEVEL};
pub use layout::{foxglove_layout, foxglove_layout_text, LayoutArm, LayoutError, LAYOUT_FILE};
pub use msg::{
    command_topic, status_topic, variant_name, CommandMsg, CycleMsg, CycleStages, EventMsg,
    LatencyMsg, Recordable, ReplayMsg, Route, SensorMsg, StageLatencies, StatusMsg, StatusStep,
    CYCLE_TOPIC, EVENTS_TOPIC, FILE_DESCRIPTOR_SET, FORMAT, LATENCY_TOPIC, MESSAGE_ENCODING,
    REPLAY_TOPIC, SCHEMA_ENCODING, SENSOR_TOPIC,
};
pub use reader::{
    check_format, decode, metadata, part_path, parts, Damage, Recorded, RecordingReader,
};
pub use scan::MessageRef;
pub use writer::{McapWriter, RecordOptions};

/// The metadata name for the run's resolved configuration (key [`CONFIG_TOML_KEY`]).
pub const CONFIG_METADATA: &str = "config";
/// The key of the TOML text in the [`CONFIG_METADATA`] record.
pub const CONFIG_TOML_KEY: &str = "toml";
/// The key, in the [`CONFIG_METADATA`] record, of the run's identity (the writer's pid and its
/// start time): every part of one recording has the same, so a part of another run is told.
pub const RUN_KEY: &str = "run";
/// The metadata name for the arm a recording is of: `dof` (its joints), `joints` (their names,
/// base to tip, comma-separated) and `params` (the laws' parameter count).
pub const ARM_METADATA: &str = "arm";
/// The metadata name for [`build_identity`].
pub const BUILD_METADATA: &str = "build";

/// What failed while recording or reading a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file could not be created, opened, removed or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP writer failed (an I/O error underneath, usually: disk full).
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// The file.
        path: String,
        /// Why.
        source: mcap::McapError,
    },
    /// A payload did not decode as the message asked for.
    #[error("protobuf: {0}")]
    Decode(#[from] prost::DecodeError),
    /// A message's joint array does not have the message's joint count, or has none, or more
    /// than the wire's 8.
    #[error(
        "a {schema}: its {field} has {len} elements where {expected} are expected (an arm of 1 to 8 joints, as many in each of a message's joint arrays): the message is damaged or not torqueloop's"
    )]
    Shape {
        /// The message's schema name.
        schema: &'static str,
        /// The array.
        field: &'static str,
        /// Its length in the message.
        len: usize,
        /// The length expected.
        expected: usize,
    },
    /// The recording is of another format than this build reads ([`msg::FORMAT`]).
    #[error(
        "{path}: its channel {topic:?} has {encoding:?} messages: it is a recording of format {found} ({what}), and this build reads formats 2 and {} (protobuf messages); replay it with the torqueloop that wrote it (its `build` metadata names the version), or record the run again",
        msg::FORMAT
    )]
    Format {
        /// The file.
        path: String,
        /// The first channel that told.
        topic: String,
        /// Its message encoding.
        encoding: String,
        /// The format it is (1: JSON), or 0 when unknown.
        found: u32,
        /// That format in words.
        what: &'static str,
    },
    /// The writer was finished (or its next part could not be opened): nothing more is written.
    #[error("the recording is finished (or its next file could not be opened)")]
    Closed,
}

impl RecordError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Which build wrote a recording, for its [`BUILD_METADATA`] record: `package`, `version`,
/// `target` (`<arch>-<os>`, from `std::env::consts`), `target_family`, `profile`
/// (`debug`/`release`), `mcap_library` (the writer's MCAP library string, this crate's), and
/// `git_commit` when `TORQUELOOP_GIT_COMMIT` was set while this crate was built.
pub fn build_identity() -> BTreeMap<String, String> {
    use std::env::consts;
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_owned(), v);
    };
    put("package", env!("CARGO_PKG_NAME").to_owned());
    put("version", env!("CARGO_PKG_VERSION").to_owned());
    put("target", format!("{}-{}", consts::ARCH, consts::OS));
    put("target_family", consts::FAMILY.to_owned());
    let profile = if cfg!(debug_assertions) {
        "debug"
    } else {
        "release"
    };
    put("profile", profile.to_owned());
    put("mcap_library", writer::LIBRARY.to_owned());
    put("recording_format", msg::FORMAT.to_string());
    if let Some(commit) = option_env!("TORQUELOOP_GIT_COMMIT") {
        put("git_commit", commit.to_owned());
    }
    m
}
