//! One-file MCAP recordings of a run: what the loop sampled, commanded and decided, in a file
//! Foxglove opens without a plugin and any MCAP reader decodes.
//!
//! This crate's one job is the recording: the message types and their JSON Schemas ([`msg`]),
//! a streaming, rotating writer ([`McapWriter`]) and a reader that survives a cut-short file
//! ([`RecordingReader`]: an iterator over owned messages, and [`RecordingReader::visit`], which
//! lends the payloads of the topics asked for and decompresses only the chunks holding them).
//!
//! # Channels
//!
//! | topic | message | one per |
//! |---|---|---|
//! | `/sensor` | [`SensorMsg`] | sample k |
//! | `/source/<id>/command` | [`CommandMsg`] | command a source sent for k (created on first use) |
//! | `/controller/<id>/status` | [`StatusMsg`] | controller status for k (created on first use) |
//! | `/cycle` | [`CycleMsg`] | plant cycle k, with its loop stages (ns) |
//! | `/events` | [`EventMsg`] | swap, handover or fallback |
//! | `/latency` | [`LatencyMsg`] | stage and second |
//!
//! Every channel has message encoding `json` and schema encoding `jsonschema`. Why JSON:
//! Foxglove plots the fields of JSON messages natively (no plugin, no generated code); JSON
//! decodes in any language (Python's `mcap` reader plus `json.loads`); and floats are written in
//! their shortest round-trip form and parsed back exactly (serde_json's `float_roundtrip`), so
//! every value reads back bit-exact — which `torqueloop replay` needs to reproduce commands bit
//! for bit from the recorded samples. JSON has no NaN or ∞: a non-finite float is written as
//! `null` and reads back as NaN (the swap bump as `None`), so serialization never fails.
//! The per-cycle messages are written by a direct JSON writer that emits exactly serde_json's
//! bytes ([`Recordable::write_json`]); the fields a replay reads have fast decoders
//! ([`SensorMsg::from_json`], [`StatusStep::from_json`]) that fall back to serde_json on
//! anything unexpected. Compressed chunks ([`Compression`]: zstd by default, lz4 or none) take
//! back most of what the text costs.
//! Log times are the caller's (CLOCK_MONOTONIC, or k · Ts in lockstep, in ns). Foxglove reads
//! JSON integers as doubles: ns stamps stay exact there up to 2^53 ns (about 104 days).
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
//! Messages go into chunks that reach the file whole once closed — the messages a replay reads
//! (`/sensor`, the statuses, `/events`) in chunks of their own, the others in theirs;
//! [`McapWriter::flush`], once a second, closes the open chunks and hands the bytes to the
//! kernel. A `kill -9` therefore
//! loses at most the last second: the file then lacks its summary and footer and may end in a
//! torn chunk. [`RecordingReader`] yields every message of every complete (CRC-checked) chunk
//! and then reports [`truncated`](RecordingReader::truncated) instead of failing.
#![deny(missing_docs)]

use std::collections::BTreeMap;
use std::path::Path;

mod codec;
mod format;
mod json;
pub mod msg;
mod reader;
mod scan;
mod writer;

pub use codec::{Compression, ZSTD_LEVEL};
pub use msg::{
    command_topic, status_topic, variant_name, CommandMsg, CycleMsg, CycleStages, EventMsg,
    LatencyMsg, Recordable, Route, SensorMsg, StageLatencies, StatusMsg, StatusStep, CYCLE_TOPIC,
    EVENTS_TOPIC, LATENCY_TOPIC, SENSOR_TOPIC,
};
pub use reader::{decode, metadata, part_path, parts, Damage, Recorded, RecordingReader};
pub use scan::MessageRef;
pub use writer::{McapWriter, RecordOptions};

/// The metadata name for the run's resolved configuration (key [`CONFIG_TOML_KEY`]).
pub const CONFIG_METADATA: &str = "config";
/// The key of the TOML text in the [`CONFIG_METADATA`] record.
pub const CONFIG_TOML_KEY: &str = "toml";
/// The key, in the [`CONFIG_METADATA`] record, of the run's identity (the writer's pid and its
/// start time): every part of one recording has the same, so a part of another run is told.
pub const RUN_KEY: &str = "run";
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
    /// A message did not serialize, or a payload did not decode as the type asked for.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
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
    if let Some(commit) = option_env!("TORQUELOOP_GIT_COMMIT") {
        put("git_commit", commit.to_owned());
    }
    m
}
