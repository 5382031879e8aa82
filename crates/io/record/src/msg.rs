//! The messages of a recording: one struct per channel, its topic and its JSON Schema.
//!
//! Every struct serializes to one JSON object whose fields are the ones its schema lists. Floats
//! go out in their shortest round-trip form, so they read back bit-exact; a float that is not
//! finite (JSON has no NaN or ∞) goes out as `null` and reads back as NaN. The schemas declare
//! one plain `type` per field (Foxglove's JSON Schema reader takes no type unions) and say in
//! the field's `description` where `null` may appear.

use std::borrow::Cow;
use std::sync::OnceLock;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};

use crate::json::{Out, Parser, Seen};
use torqueloop_control::Variant;
use torqueloop_proto::{
    ControllerStatus, CycleRecord, NoticeKind, SensorSample, SwapNotice, TorqueCommand, JOINTS,
    PARAMS,
};
use torqueloop_report::Stage;

/// The topic of [`SensorMsg`].
pub const SENSOR_TOPIC: &str = "/sensor";
/// The topic of [`CycleMsg`].
pub const CYCLE_TOPIC: &str = "/cycle";
/// The topic of [`EventMsg`].
pub const EVENTS_TOPIC: &str = "/events";
/// The topic of [`LatencyMsg`].
pub const LATENCY_TOPIC: &str = "/latency";

/// The topic of [`CommandMsg`]s from source `source_id`: `/source/<id>/command`.
pub fn command_topic(source_id: u32) -> String {
    format!("/source/{source_id}/command")
}

/// The topic of [`StatusMsg`]s from the controller of source `source_id`:
/// `/controller/<id>/status`.
pub fn status_topic(source_id: u32) -> String {
    format!("/controller/{source_id}/status")
}

/// The name of the law with wire id `variant` (`Variant::wire_id`), as configs and reports spell
/// it (`spd`, `spdhc-exact`, …), `external` for an external law's reserved number; `"—"` for
/// an id this build does not know.
pub fn variant_name(variant: u32) -> &'static str {
    Variant::wire_name(variant).unwrap_or("—")
}

/// Which channel a message goes to, without formatting a topic string per message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Route {
    /// A fixed topic.
    Fixed(&'static str),
    /// `/source/<id>/command`.
    Command(u32),
    /// `/controller/<id>/status`.
    Status(u32),
}

impl Route {
    /// The topic string.
    pub fn topic(self) -> Cow<'static, str> {
        match self {
            Route::Fixed(t) => Cow::Borrowed(t),
            Route::Command(id) => Cow::Owned(command_topic(id)),
            Route::Status(id) => Cow::Owned(status_topic(id)),
        }
    }
}

/// The fields of a [`SensorMsg`] a sample has (serde_json passes over `t` and anything else).
#[derive(Deserialize)]
struct SensorLean {
    seq: u64,
    sample_time_ns: u64,
    publish_ns: u64,
    #[serde(with = "floats")]
    q: [f64; JOINTS],
    #[serde(with = "floats")]
    dq: [f64; JOINTS],
    active_source: u32,
    status: u32,
}

impl SensorLean {
    fn sample(&self) -> SensorSample {
        SensorSample {
            layout_version: torqueloop_proto::LAYOUT_VERSION,
            status: self.status,
            seq: self.seq,
            sample_time_ns: self.sample_time_ns,
            publish_ns: self.publish_ns,
            q: self.q,
            dq: self.dq,
            active_source: self.active_source,
            reserved: 0,
        }
    }
}

/// A message type with a channel of its own: its schema, topic and MCAP sequence number.
pub trait Recordable: Serialize {
    /// The MCAP schema name (`torqueloop.SensorMsg`, …).
    const SCHEMA_NAME: &'static str;
    /// Its JSON Schema (schema encoding `jsonschema`).
    fn schema() -> &'static str;
    /// The channel this message belongs on.
    fn route(&self) -> Route;
    /// The value of the MCAP `sequence` field: the loop's seq (MCAP keeps its low 32 bits), or
    /// `None` for the channel's running message count.
    fn sequence(&self) -> Option<u64>;
    /// Appends the message's JSON to `out`: by default `serde_json::to_writer`. The per-cycle
    /// messages override it with a direct writer that emits the same bytes, several times faster
    /// (no serde machinery, keys as literals).
    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        serde_json::to_writer(out, self)
    }
}

/// Decodes with the fast path `fast`, or, where it gives up, with serde_json (which then gives
/// the value or the error).
fn fast_or_serde<T: serde::de::DeserializeOwned>(
    payload: &[u8],
    fast: impl FnOnce(&mut Parser<'_>) -> Option<T>,
) -> Result<T, serde_json::Error> {
    let mut p = Parser::new(payload);
    match fast(&mut p).filter(|_| p.end().is_some()) {
        Some(v) => Ok(v),
        None => serde_json::from_slice(payload),
    }
}

/// `f64` ↔ JSON number, non-finite ↔ `null` (read back as NaN).
mod float {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// `[f64; N]` ↔ JSON array of N numbers, non-finite ↔ `null`; no allocation either way.
mod floats {
    use std::fmt;

    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serialize, Serializer};

    struct Finite(f64);

    impl Serialize for Finite {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            super::float::serialize(&self.0, s)
        }
    }

    pub fn serialize<S: Serializer, const N: usize>(v: &[f64; N], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(N)?;
        for &x in v {
            t.serialize_element(&Finite(x))?;
        }
        t.end()
    }

    struct ArrayVisitor<const N: usize>;

    impl<'de, const N: usize> Visitor<'de> for ArrayVisitor<N> {
        type Value = [f64; N];

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(f, "an array of {N} numbers (or nulls)")
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; N], A::Error> {
            let mut out = [0.0; N];
            for (i, slot) in out.iter_mut().enumerate() {
                *slot = seq
                    .next_element::<Option<f64>>()?
                    .ok_or_else(|| A::Error::invalid_length(i, &self))?
                    .unwrap_or(f64::NAN);
            }
            if seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                return Err(A::Error::invalid_length(N + 1, &self));
            }
            Ok(out)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<[f64; N], D::Error> {
        d.deserialize_seq(ArrayVisitor::<N>)
    }
}

/// Sample k as the plant published it. Topic [`SENSOR_TOPIC`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorMsg {
    /// k.
    pub seq: u64,
    /// k · Ts (s).
    #[serde(with = "float")]
    pub t: f64,
    /// The sample instant (ns): k · Ts in lockstep, the ideal tick in realtime.
    pub sample_time_ns: u64,
    /// CLOCK_MONOTONIC at publication (ns).
    pub publish_ns: u64,
    /// Measured joint positions (rad).
    #[serde(with = "floats")]
    pub q: [f64; JOINTS],
    /// Measured or estimated joint velocities (rad/s).
    #[serde(with = "floats")]
    pub dq: [f64; JOINTS],
    /// The source the plant applies as it takes this sample.
    pub active_source: u32,
    /// `sensor_status` bits.
    pub status: u32,
}

impl SensorMsg {
    /// Decodes a `/sensor` payload: a fast path for the fields as this crate writes them (in
    /// any order, unknown fields skipped), serde_json for anything else. Bit-exact either way.
    pub fn from_json(payload: &[u8]) -> Result<Self, serde_json::Error> {
        // As this crate writes it: the keys in order, no whitespace.
        let mut p = Parser::new(payload);
        let ordered = (|| {
            p.lit(b"{\"seq\":")?;
            let seq = p.u64()?;
            p.lit(b",\"t\":")?;
            let t = p.f64()?;
            p.lit(b",\"sample_time_ns\":")?;
            let sample_time_ns = p.u64()?;
            p.lit(b",\"publish_ns\":")?;
            let publish_ns = p.u64()?;
            p.lit(b",\"q\":")?;
            let q = p.f64s()?;
            p.lit(b",\"dq\":")?;
            let dq = p.f64s()?;
            p.lit(b",\"active_source\":")?;
            let active_source = p.u32()?;
            p.lit(b",\"status\":")?;
            let status = p.u32()?;
            p.lit(b"}")?;
            p.end()?;
            Some(SensorMsg {
                seq,
                t,
                sample_time_ns,
                publish_ns,
                q,
                dq,
                active_source,
                status,
            })
        })();
        if let Some(m) = ordered {
            return Ok(m);
        }
        fast_or_serde(payload, |p| {
            let mut m = SensorMsg {
                seq: 0,
                t: 0.0,
                sample_time_ns: 0,
                publish_ns: 0,
                q: [0.0; JOINTS],
                dq: [0.0; JOINTS],
                active_source: 0,
                status: 0,
            };
            let mut seen = Seen::default();
            p.object(|p, key| {
                match key {
                    b"seq" => (seen.mark(0)?, m.seq = p.u64()?),
                    b"t" => (seen.mark(1)?, m.t = p.f64()?),
                    b"sample_time_ns" => (seen.mark(2)?, m.sample_time_ns = p.u64()?),
                    b"publish_ns" => (seen.mark(3)?, m.publish_ns = p.u64()?),
                    b"q" => (seen.mark(4)?, m.q = p.f64s()?),
                    b"dq" => (seen.mark(5)?, m.dq = p.f64s()?),
                    b"active_source" => (seen.mark(6)?, m.active_source = p.u32()?),
                    b"status" => (seen.mark(7)?, m.status = p.u32()?),
                    _ => ((), p.skip()?),
                };
                Some(())
            })?;
            seen.all(8).then_some(m)
        })
    }

    /// Decodes a `/sensor` payload straight into the sample a controller steps on (`t`, which
    /// the sample does not have, is passed over unread): what a replay needs. The same fast
    /// path and fallback as [`SensorMsg::from_json`], bit-exact.
    pub fn sample_from_json(payload: &[u8]) -> Result<SensorSample, serde_json::Error> {
        let mut p = Parser::new(payload);
        let ordered = (|| {
            p.lit(b"{\"seq\":")?;
            let seq = p.u64()?;
            p.lit(b",\"t\":")?;
            p.skip()?;
            p.lit(b",\"sample_time_ns\":")?;
            let sample_time_ns = p.u64()?;
            p.lit(b",\"publish_ns\":")?;
            let publish_ns = p.u64()?;
            p.lit(b",\"q\":")?;
            let q = p.f64s()?;
            p.lit(b",\"dq\":")?;
            let dq = p.f64s()?;
            p.lit(b",\"active_source\":")?;
            let active_source = p.u32()?;
            p.lit(b",\"status\":")?;
            let status = p.u32()?;
            p.lit(b"}")?;
            p.end()?;
            Some(SensorSample {
                layout_version: torqueloop_proto::LAYOUT_VERSION,
                status,
                seq,
                sample_time_ns,
                publish_ns,
                q,
                dq,
                active_source,
                reserved: 0,
            })
        })();
        match ordered {
            Some(s) => Ok(s),
            None => serde_json::from_slice::<SensorLean>(payload).map(|m| m.sample()),
        }
    }

    /// The sample this message records.
    pub fn sample(&self) -> SensorSample {
        SensorSample {
            layout_version: torqueloop_proto::LAYOUT_VERSION,
            status: self.status,
            seq: self.seq,
            sample_time_ns: self.sample_time_ns,
            publish_ns: self.publish_ns,
            q: self.q,
            dq: self.dq,
            active_source: self.active_source,
            reserved: 0,
        }
    }

    /// The message for `s`, with the loop period `period_s` (for `t`).
    pub fn new(s: &SensorSample, period_s: f64) -> Self {
        Self {
            seq: s.seq,
            t: s.seq as f64 * period_s,
            sample_time_ns: s.sample_time_ns,
            publish_ns: s.publish_ns,
            q: s.q,
            dq: s.dq,
            active_source: s.active_source,
            status: s.status,
        }
    }
}

/// A command the plant collected from a source for seq k. Topic `/source/<id>/command`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandMsg {
    /// The sample it answers.
    pub seq: u64,
    /// The source that sent it.
    pub source_id: u32,
    /// The law that computed it (wire id).
    pub variant: u32,
    /// The law's name ([`variant_name`]).
    pub variant_name: Cow<'static, str>,
    /// `command_flags` bits.
    pub flags: u32,
    /// u (N·m).
    #[serde(with = "floats")]
    pub u: [f64; JOINTS],
    /// θ̂ after this step's adaptation.
    #[serde(with = "floats")]
    pub theta_hat: [f64; PARAMS],
    /// CLOCK_MONOTONIC when the controller received the sample (ns).
    pub receive_ns: u64,
    /// CLOCK_MONOTONIC just before the controller sent it (ns).
    pub send_ns: u64,
    /// Whether the plant applied it.
    pub applied: bool,
}

impl CommandMsg {
    /// The message for `c`; `applied`: whether the plant applied it.
    pub fn new(c: &TorqueCommand, applied: bool) -> Self {
        Self {
            seq: c.seq,
            source_id: c.source_id,
            variant: c.variant,
            variant_name: Cow::Borrowed(variant_name(c.variant)),
            flags: c.flags,
            u: c.u,
            theta_hat: c.theta_hat,
            receive_ns: c.receive_ns,
            send_ns: c.send_ns,
            applied,
        }
    }
}

/// A controller's view of cycle k. Topic `/controller/<id>/status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusMsg {
    /// k.
    pub seq: u64,
    /// The active law (wire id).
    pub variant: u32,
    /// The law's name ([`variant_name`]).
    pub variant_name: Cow<'static, str>,
    /// The controller's source id.
    pub source_id: u32,
    /// Time spent computing u (ns).
    pub compute_ns: u64,
    /// q̄ (rad).
    #[serde(with = "floats")]
    pub error: [f64; JOINTS],
    /// u (N·m).
    #[serde(with = "floats")]
    pub u: [f64; JOINTS],
    /// θ̂.
    #[serde(with = "floats")]
    pub theta_hat: [f64; PARAMS],
    /// Seqs since the previous sample this controller stepped on (1: none missed; 0: its first).
    pub gap: u32,
}

impl From<&ControllerStatus> for StatusMsg {
    fn from(s: &ControllerStatus) -> Self {
        Self {
            seq: s.seq,
            variant: s.variant,
            variant_name: Cow::Borrowed(variant_name(s.variant)),
            source_id: s.source_id,
            compute_ns: s.compute_ns,
            error: s.error,
            u: s.u,
            theta_hat: s.theta_hat,
            gap: s.gap,
        }
    }
}

/// The fields of a [`StatusMsg`] a replay steps with, decoded without the others
/// ([`StatusStep::from_json`]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct StatusStep {
    /// k.
    pub seq: u64,
    /// The law (wire id; `Variant::EXTERNAL_WIRE_ID` for a law outside torqueloop).
    #[serde(default)]
    pub variant: u32,
    /// The controller's source id.
    pub source_id: u32,
    /// u (N·m).
    #[serde(with = "floats")]
    pub u: [f64; JOINTS],
    /// Seqs since the previous sample this controller stepped on (1: none missed; 0: its first).
    pub gap: u32,
}

impl StatusStep {
    /// Decodes the replay's fields of a `/controller/<id>/status` payload: a fast path that
    /// passes over the other fields, serde_json (ignoring them) for anything it does not expect.
    pub fn from_json(payload: &[u8]) -> Result<Self, serde_json::Error> {
        // As this crate writes it: the keys in order, no whitespace; the fields not read are
        // passed over without being looked at.
        let mut p = Parser::new(payload);
        let ordered = (|| {
            p.lit(b"{\"seq\":")?;
            let seq = p.u64()?;
            p.lit(b",\"variant\":")?;
            let variant = p.u32()?;
            p.lit(b",\"variant_name\":\"")?;
            p.past(b'"')?;
            p.lit(b",\"source_id\":")?;
            let source_id = p.u32()?;
            p.lit(b",\"compute_ns\":")?;
            p.digits()?;
            p.lit(b",\"error\":[")?;
            p.past(b']')?;
            p.lit(b",\"u\":")?;
            let u = p.f64s()?;
            p.lit(b",\"theta_hat\":[")?;
            p.past(b']')?;
            p.lit(b",\"gap\":")?;
            let gap = p.u32()?;
            p.lit(b"}")?;
            p.end()?;
            Some(StatusStep {
                seq,
                variant,
                source_id,
                u,
                gap,
            })
        })();
        if let Some(m) = ordered {
            return Ok(m);
        }
        fast_or_serde(payload, |p| {
            let mut m = StatusStep {
                seq: 0,
                variant: 0,
                source_id: 0,
                u: [0.0; JOINTS],
                gap: 0,
            };
            let mut seen = Seen::default();
            p.object(|p, key| {
                match key {
                    b"seq" => (seen.mark(0)?, m.seq = p.u64()?),
                    b"source_id" => (seen.mark(1)?, m.source_id = p.u32()?),
                    b"u" => (seen.mark(2)?, m.u = p.f64s()?),
                    b"gap" => (seen.mark(3)?, m.gap = p.u32()?),
                    b"variant" => ((), m.variant = p.u32()?),
                    _ => ((), p.skip()?),
                };
                Some(())
            })?;
            seen.all(4).then_some(m)
        })
    }
}

impl From<&StatusMsg> for StatusStep {
    fn from(s: &StatusMsg) -> Self {
        Self {
            seq: s.seq,
            variant: s.variant,
            source_id: s.source_id,
            u: s.u,
            gap: s.gap,
        }
    }
}

/// The loop stages of one cycle (ns), one per [`Stage`], `None` where the cycle has none (a
/// lockstep cycle's tick lateness, an unapplied cycle's round trip, …).
///
/// Serialized as `{stage_name: ns or null}` over [`Stage::ALL`], so it follows the report's
/// stages without a field list of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageLatencies(pub [Option<u64>; Stage::ALL.len()]);

impl StageLatencies {
    /// The stages of `r`, given the record before it (the period needs it).
    pub fn of(r: &CycleRecord, previous: Option<&CycleRecord>) -> Self {
        Self(Stage::ALL.map(|s| s.value(r, previous)))
    }

    /// The value of `stage`.
    pub fn get(&self, stage: Stage) -> Option<u64> {
        Stage::ALL
            .iter()
            .position(|&s| s == stage)
            .and_then(|i| self.0[i])
    }
}

impl Serialize for StageLatencies {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(Stage::ALL.len()))?;
        for (stage, v) in Stage::ALL.iter().zip(&self.0) {
            m.serialize_entry(stage.name(), v)?;
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for StageLatencies {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // Names this build does not know (a newer recording) are skipped.
        let map = std::collections::BTreeMap::<String, Option<u64>>::deserialize(d)?;
        Ok(Self(
            Stage::ALL.map(|s| map.get(s.name()).copied().flatten()),
        ))
    }
}

/// What the plant did in cycle k. Topic [`CYCLE_TOPIC`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleMsg {
    /// k.
    pub seq: u64,
    /// k · Ts (s).
    #[serde(with = "float")]
    pub t: f64,
    /// `cycle_flags` bits.
    pub flags: u32,
    /// The source whose command was applied (with none applied: the active source).
    pub active_source: u32,
    /// The variant of the applied command (wire id).
    pub variant: u32,
    /// The law's name ([`variant_name`]).
    pub variant_name: Cow<'static, str>,
    /// `reject_reason` bits of the commands refused this cycle.
    pub rejected: u32,
    /// How many commands were refused this cycle.
    pub rejected_count: u32,
    /// Bit i set when |u_i| ≥ T_i.
    pub saturated: u32,
    /// Commands seen this cycle from standby or backup sources.
    pub standby_commands: u32,
    /// Measured q at the tick (rad).
    #[serde(with = "floats")]
    pub q: [f64; JOINTS],
    /// q̄ = q − qd at the tick (rad).
    #[serde(with = "floats")]
    pub error: [f64; JOINTS],
    /// u of the applied command, or the held / zero torque (N·m).
    #[serde(with = "floats")]
    pub u: [f64; JOINTS],
    /// τ the drives applied (N·m).
    #[serde(with = "floats")]
    pub tau: [f64; JOINTS],
    /// θ̂ of the applied command.
    #[serde(with = "floats")]
    pub theta_hat: [f64; PARAMS],
    /// The loop stages of this cycle (ns).
    pub latency_ns: StageLatencies,
}

impl CycleMsg {
    /// The message for `r`, given the record before it (for the period stage; see
    /// [`CycleStages`], which keeps it) and the loop period `period_s` (for `t`).
    pub fn new(r: &CycleRecord, previous: Option<&CycleRecord>, period_s: f64) -> Self {
        Self {
            seq: r.seq,
            t: r.seq as f64 * period_s,
            flags: r.flags,
            active_source: r.active_source,
            variant: r.variant,
            variant_name: Cow::Borrowed(variant_name(r.variant)),
            rejected: r.rejected,
            rejected_count: r.rejected_count,
            saturated: r.saturated,
            standby_commands: r.standby_commands,
            q: r.q,
            error: r.error,
            u: r.u,
            tau: r.tau,
            theta_hat: r.theta_hat,
            latency_ns: StageLatencies::of(r, previous),
        }
    }
}

/// Turns a stream of [`CycleRecord`]s into [`CycleMsg`]s, keeping the record before each one
/// (the period stage is read off two consecutive records; the message stays self-contained).
#[derive(Debug, Clone, Default)]
pub struct CycleStages {
    period_s: f64,
    previous: Option<CycleRecord>,
}

impl CycleStages {
    /// A converter for a loop of period `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self {
            period_s,
            previous: None,
        }
    }

    /// The message for `r`; `r` becomes the previous record.
    pub fn message(&mut self, r: &CycleRecord) -> CycleMsg {
        let m = CycleMsg::new(r, self.previous.as_ref(), self.period_s);
        self.previous = Some(*r);
        m
    }
}

/// One swap, handover or fallback. Topic [`EVENTS_TOPIC`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventMsg {
    /// `"swap"`, `"handover"` or `"fallback"` (`"—"` for a kind this build does not know).
    pub kind: Cow<'static, str>,
    /// Whether it was carried out.
    pub accepted: bool,
    /// The seq it was requested for.
    pub requested_seq: u64,
    /// The first seq under the new law or source; `None` if refused.
    pub effective_seq: Option<u64>,
    /// From the request reaching the controller (or plant) to the swap (ns); 0 if unknown.
    pub latency_ns: u64,
    /// The new law (wire id).
    pub variant: u32,
    /// The law's name ([`variant_name`]).
    pub variant_name: Cow<'static, str>,
    /// The source that was active (handover, fallback) or that swapped (swap).
    pub from_source: u32,
    /// The source now active (handover, fallback) or that swapped (swap).
    pub to_source: u32,
    /// |u_new − u_old| per joint on the switching cycle; `None` where unknown.
    pub bump: [Option<f64>; JOINTS],
    /// Cycles of output blending (0: at once).
    pub blend_cycles: u32,
    /// Why it was refused, or the warnings of an accepted law.
    pub message: String,
}

impl From<&SwapNotice> for EventMsg {
    fn from(n: &SwapNotice) -> Self {
        let kind = NoticeKind::from_wire(n.kind).map_or("—", NoticeKind::name);
        let accepted = n.accepted != 0;
        Self {
            kind: Cow::Borrowed(kind),
            accepted,
            requested_seq: n.requested_seq,
            effective_seq: (accepted && n.effective_seq != u64::MAX).then_some(n.effective_seq),
            latency_ns: n.latency_ns,
            variant: n.variant,
            variant_name: Cow::Borrowed(variant_name(n.variant)),
            from_source: n.from_source,
            to_source: n.to_source,
            bump: n.bump.map(|b| b.is_finite().then_some(b)),
            blend_cycles: n.blend_cycles,
            message: torqueloop_proto::get_text(&n.message, n.message_len),
        }
    }
}

/// One stage's latency over one interval (a second). Topic [`LATENCY_TOPIC`]. The figures
/// are `None` for an interval without values.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LatencyMsg {
    /// The stage ([`Stage::name`]).
    pub stage: Cow<'static, str>,
    /// The interval's start (ns, the clock of the run's stamps).
    pub interval_start_ns: u64,
    /// Values in the interval.
    pub count: u64,
    /// Smallest (ns).
    pub min: Option<u64>,
    /// Median (ns).
    pub p50: Option<u64>,
    /// 90th percentile (ns).
    pub p90: Option<u64>,
    /// 99th percentile (ns).
    pub p99: Option<u64>,
    /// 99.9th percentile (ns).
    pub p999: Option<u64>,
    /// Largest (ns).
    pub max: Option<u64>,
}

impl LatencyMsg {
    /// The figures of `h` (ns values) for `stage` over the interval starting at
    /// `interval_start_ns`.
    pub fn from_histogram(stage: Stage, interval_start_ns: u64, h: &Histogram<u64>) -> Self {
        let some = |v: u64| (!h.is_empty()).then_some(v);
        Self {
            stage: Cow::Borrowed(stage.name()),
            interval_start_ns,
            count: h.len(),
            min: some(h.min()),
            p50: some(h.value_at_quantile(0.5)),
            p90: some(h.value_at_quantile(0.9)),
            p99: some(h.value_at_quantile(0.99)),
            p999: some(h.value_at_quantile(0.999)),
            max: some(h.max()),
        }
    }
}

// ---- JSON Schemas ----------------------------------------------------------------------------

fn int(description: &str) -> Value {
    json!({ "type": "integer", "description": description })
}

fn num(description: &str) -> Value {
    json!({ "type": "number", "description": format!("{description}; null if not finite") })
}

fn nums(n: usize, description: &str) -> Value {
    json!({
        "type": "array",
        "description": format!("{description}; an element is null if not finite"),
        "items": { "type": "number" },
        "minItems": n,
        "maxItems": n,
    })
}

fn string(description: &str) -> Value {
    json!({ "type": "string", "description": description })
}

fn boolean(description: &str) -> Value {
    json!({ "type": "boolean", "description": description })
}

fn object(title: &str, description: &str, fields: Vec<(&str, Value)>) -> String {
    let required: Vec<&str> = fields.iter().map(|(k, _)| *k).collect();
    let properties: Map<String, Value> =
        fields.into_iter().map(|(k, v)| (k.to_owned(), v)).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    })
    .to_string()
}

const VARIANT: &str = "the law's wire id (Variant::wire_id)";
const VARIANT_NAME: &str = "the law's id (spsd, spd, spdhc, …); — if unknown";

impl Recordable for SensorMsg {
    const SCHEMA_NAME: &'static str = "torqueloop.SensorMsg";
    fn schema() -> &'static str {
        static S: OnceLock<String> = OnceLock::new();
        S.get_or_init(|| {
            object(
                Self::SCHEMA_NAME,
                "sample k as the plant published it",
                vec![
                    ("seq", int("k")),
                    ("t", num("k · Ts (s)")),
                    ("sample_time_ns", int("the sample instant (ns)")),
                    ("publish_ns", int("CLOCK_MONOTONIC at publication (ns)")),
                    ("q", nums(JOINTS, "joint positions (rad)")),
                    ("dq", nums(JOINTS, "joint velocities (rad/s)")),
                    ("active_source", int("the source the plant applies")),
                    ("status", int("sensor_status bits")),
                ],
            )
        })
    }
    fn route(&self) -> Route {
        Route::Fixed(SENSOR_TOPIC)
    }
    fn sequence(&self) -> Option<u64> {
        Some(self.seq)
    }
    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        Out(out)
            .raw(b"{\"seq\":")
            .u64(self.seq)
            .raw(b",\"t\":")
            .f64(self.t)
            .raw(b",\"sample_time_ns\":")
            .u64(self.sample_time_ns)
            .raw(b",\"publish_ns\":")
            .u64(self.publish_ns)
            .raw(b",\"q\":")
            .f64s(&self.q)
            .raw(b",\"dq\":")
            .f64s(&self.dq)
            .raw(b",\"active_source\":")
            .u32(self.active_source)
            .raw(b",\"status\":")
            .u32(self.status)
            .raw(b"}");
        Ok(())
    }
}

impl Recordable for CommandMsg {
    const SCHEMA_NAME: &'static str = "torqueloop.CommandMsg";
    fn schema() -> &'static str {
        static S: OnceLock<String> = OnceLock::new();
        S.get_or_init(|| {
            object(
                Self::SCHEMA_NAME,
                "a command the plant collected from a source for seq k",
                vec![
                    ("seq", int("the sample it answers")),
                    ("source_id", int("the source that sent it")),
                    ("variant", int(VARIANT)),
                    ("variant_name", string(VARIANT_NAME)),
                    ("flags", int("command_flags bits")),
                    ("u", nums(JOINTS, "u (N·m)")),
                    ("theta_hat", nums(PARAMS, "θ̂ after this step")),
                    ("receive_ns", int("controller receive stamp (ns)")),
                    ("send_ns", int("controller send stamp (ns)")),
                    ("applied", boolean("whether the plant applied it")),
                ],
            )
        })
    }
    fn route(&self) -> Route {
        Route::Command(self.source_id)
    }
    fn sequence(&self) -> Option<u64> {
        Some(self.seq)
    }
    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        Out(out)
            .raw(b"{\"seq\":")
            .u64(self.seq)
            .raw(b",\"source_id\":")
            .u32(self.source_id)
            .raw(b",\"variant\":")
            .u32(self.variant)
            .raw(b",\"variant_name\":")
            .str(&self.variant_name)
            .raw(b",\"flags\":")
            .u32(self.flags)
            .raw(b",\"u\":")
            .f64s(&self.u)
            .raw(b",\"theta_hat\":")
            .f64s(&self.theta_hat)
            .raw(b",\"receive_ns\":")
            .u64(self.receive_ns)
            .raw(b",\"send_ns\":")
            .u64(self.send_ns)
            .raw(b",\"applied\":")
            .bool(self.applied)
            .raw(b"}");
        Ok(())
    }
}

impl Recordable for StatusMsg {
    const SCHEMA_NAME: &'static str = "torqueloop.StatusMsg";
    fn schema() -> &'static str {
        static S: OnceLock<String> = OnceLock::new();
        S.get_or_init(|| {
            object(
                Self::SCHEMA_NAME,
                "a controller's view of cycle k",
                vec![
                    ("seq", int("k")),
                    ("variant", int(VARIANT)),
                    ("variant_name", string(VARIANT_NAME)),
                    ("source_id", int("the controller's source id")),
                    ("compute_ns", int("time spent computing u (ns)")),
                    ("error", nums(JOINTS, "q̄ (rad)")),
                    ("u", nums(JOINTS, "u (N·m)")),
                    ("theta_hat", nums(PARAMS, "θ̂")),
                    (
                        "gap",
                        int("seqs since the previous sample this controller stepped on"),
                    ),
                ],
            )
        })
    }
    fn route(&self) -> Route {
        Route::Status(self.source_id)
    }
    fn sequence(&self) -> Option<u64> {
        Some(self.seq)
    }
    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        Out(out)
            .raw(b"{\"seq\":")
            .u64(self.seq)
            .raw(b",\"variant\":")
            .u32(self.variant)
            .raw(b",\"variant_name\":")
            .str(&self.variant_name)
            .raw(b",\"source_id\":")
            .u32(self.source_id)
            .raw(b",\"compute_ns\":")
            .u64(self.compute_ns)
            .raw(b",\"error\":")
            .f64s(&self.error)
            .raw(b",\"u\":")
            .f64s(&self.u)
            .raw(b",\"theta_hat\":")
            .f64s(&self.theta_hat)
            .raw(b",\"gap\":")
            .u32(self.gap)
            .raw(b"}");
        Ok(())
    }
}

impl Recordable for CycleMsg {
    const SCHEMA_NAME: &'static str = "torqueloop.CycleMsg";
    fn schema() -> &'static str {
        static S: OnceLock<String> = OnceLock::new();
        S.get_or_init(|| {
            let stages: Map<String, Value> = Stage::ALL
                .iter()
                .map(|s| {
                    let d = format!("{} (ns); null where the cycle has none", s.name());
                    (s.name().to_owned(), int(&d))
                })
                .collect();
            let latency = json!({
                "type": "object",
                "description": "the loop stages of this cycle (ns)",
                "properties": stages,
            });
            object(
                Self::SCHEMA_NAME,
                "what the plant did in cycle k",
                vec![
                    ("seq", int("k")),
                    ("t", num("k · Ts (s)")),
                    ("flags", int("cycle_flags bits")),
                    ("active_source", int("the source whose command was applied")),
                    ("variant", int(VARIANT)),
                    ("variant_name", string(VARIANT_NAME)),
                    ("rejected", int("reject_reason bits")),
                    ("rejected_count", int("commands refused this cycle")),
                    ("saturated", int("bit i set when |u_i| ≥ T_i")),
                    (
                        "standby_commands",
                        int("commands seen from standby sources"),
                    ),
                    ("q", nums(JOINTS, "q at the tick (rad)")),
                    ("error", nums(JOINTS, "q̄ = q − qd (rad)")),
                    ("u", nums(JOINTS, "u applied (N·m)")),
                    ("tau", nums(JOINTS, "τ the drives applied (N·m)")),
                    ("theta_hat", nums(PARAMS, "θ̂ of the applied command")),
                    ("latency_ns", latency),
                ],
            )
        })
    }
    fn route(&self) -> Route {
        Route::Fixed(CYCLE_TOPIC)
    }
    fn sequence(&self) -> Option<u64> {
        Some(self.seq)
    }
    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        let mut o = Out(out);
        o.raw(b"{\"seq\":")
            .u64(self.seq)
            .raw(b",\"t\":")
            .f64(self.t)
            .raw(b",\"flags\":")
            .u32(self.flags)
            .raw(b",\"active_source\":")
            .u32(self.active_source)
            .raw(b",\"variant\":")
            .u32(self.variant)
            .raw(b",\"variant_name\":")
            .str(&self.variant_name)
            .raw(b",\"rejected\":")
            .u32(self.rejected)
            .raw(b",\"rejected_count\":")
            .u32(self.rejected_count)
            .raw(b",\"saturated\":")
            .u32(self.saturated)
            .raw(b",\"standby_commands\":")
            .u32(self.standby_commands)
            .raw(b",\"q\":")
            .f64s(&self.q)
            .raw(b",\"error\":")
            .f64s(&self.error)
            .raw(b",\"u\":")
            .f64s(&self.u)
            .raw(b",\"tau\":")
            .f64s(&self.tau)
            .raw(b",\"theta_hat\":")
            .f64s(&self.theta_hat)
            .raw(b",\"latency_ns\":{");
        for (i, (stage, v)) in Stage::ALL.iter().zip(&self.latency_ns.0).enumerate() {
            if i > 0 {
                o.raw(b",");
            }
            o.str(stage.name()).raw(b":").opt_u64(*v);
        }
        o.raw(b"}}");
        Ok(())
    }
}

impl Recordable for EventMsg {
    const SCHEMA_NAME: &'static str = "torqueloop.EventMsg";
    fn schema() -> &'static str {
        static S: OnceLock<String> = OnceLock::new();
        S.get_or_init(|| {
            object(
                Self::SCHEMA_NAME,
                "one swap, handover or fallback",
                vec![
                    ("kind", string("swap, handover or fallback")),
                    ("accepted", boolean("whether it was carried out")),
                    ("requested_seq", int("the seq it was requested for")),
                    (
                        "effective_seq",
                        int("the first seq under the new law or source; null if refused"),
                    ),
                    ("latency_ns", int("request to swap (ns); 0 if unknown")),
                    ("variant", int(VARIANT)),
                    ("variant_name", string(VARIANT_NAME)),
                    ("from_source", int("the source that was active or swapped")),
                    ("to_source", int("the source now active or that swapped")),
                    (
                        "bump",
                        nums(JOINTS, "|u_new − u_old| per joint; null if unknown"),
                    ),
                    ("blend_cycles", int("cycles of output blending")),
                    ("message", string("why it was refused, or warnings")),
                ],
            )
        })
    }
    fn route(&self) -> Route {
        Route::Fixed(EVENTS_TOPIC)
    }
    fn sequence(&self) -> Option<u64> {
        None
    }
}

impl Recordable for LatencyMsg {
    const SCHEMA_NAME: &'static str = "torqueloop.LatencyMsg";
    fn schema() -> &'static str {
        static S: OnceLock<String> = OnceLock::new();
        S.get_or_init(|| {
            let figure = |name: &str| int(&format!("{name} (ns); null for an empty interval"));
            object(
                Self::SCHEMA_NAME,
                "one stage's latency over one interval",
                vec![
                    ("stage", string("the stage's name")),
                    ("interval_start_ns", int("the interval's start (ns)")),
                    ("count", int("values in the interval")),
                    ("min", figure("smallest")),
                    ("p50", figure("median")),
                    ("p90", figure("90th percentile")),
                    ("p99", figure("99th percentile")),
                    ("p999", figure("99.9th percentile")),
                    ("max", figure("largest")),
                ],
            )
        })
    }
    fn route(&self) -> Route {
        Route::Fixed(LATENCY_TOPIC)
    }
    fn sequence(&self) -> Option<u64> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// xorshift64*: reproducible values without a dependency.
    struct Rng(u64);

    impl Rng {
        fn u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
        fn u32(&mut self) -> u32 {
            match self.u64() % 4 {
                0 => 0,
                1 => u32::MAX,
                _ => self.u64() as u32,
            }
        }
        fn big(&mut self) -> u64 {
            match self.u64() % 4 {
                0 => 0,
                1 => u64::MAX,
                2 => self.u64() % 1000,
                _ => self.u64(),
            }
        }
        /// Any float: every bit pattern (NaN, ∞, subnormals), loop-like values, edge cases.
        fn f64(&mut self) -> f64 {
            match self.u64() % 8 {
                0 => f64::from_bits(self.u64()),
                1 => [
                    0.0,
                    -0.0,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NAN,
                    f64::MIN_POSITIVE,
                    f64::MAX,
                    f64::MIN,
                    5e-324,
                    1e16,
                    1e-7,
                    0.1 + 0.2,
                ][(self.u64() % 12) as usize],
                2 => (self.u64() % 100_000) as f64 * 0.0025,
                3 => (self.u64() % 2000) as f64 - 1000.0,
                _ => {
                    (self.u64() as f64 / u64::MAX as f64 - 0.5)
                        * 10f64.powi((self.u64() % 40) as i32 - 20)
                }
            }
        }
        fn f64s<const N: usize>(&mut self) -> [f64; N] {
            std::array::from_fn(|_| self.f64())
        }
        fn name(&mut self) -> Cow<'static, str> {
            match self.u64() % 4 {
                0 => Cow::Borrowed("spd"),
                1 => Cow::Borrowed("—"),
                2 => Cow::Borrowed("spdhc-exact"),
                _ => {
                    let pool = [
                        '"', '\\', '\n', '\t', '\u{1}', '\u{1f}', '\u{7f}', 'é', '—', 'a', '\r',
                        '\u{8}', '\u{c}',
                    ];
                    let n = self.u64() % 8;
                    Cow::Owned(
                        (0..n)
                            .map(|_| pool[(self.u64() % pool.len() as u64) as usize])
                            .collect(),
                    )
                }
            }
        }
    }

    fn sensor(r: &mut Rng) -> SensorMsg {
        SensorMsg {
            seq: r.big(),
            t: r.f64(),
            sample_time_ns: r.big(),
            publish_ns: r.big(),
            q: r.f64s(),
            dq: r.f64s(),
            active_source: r.u32(),
            status: r.u32(),
        }
    }

    fn status(r: &mut Rng) -> StatusMsg {
        StatusMsg {
            seq: r.big(),
            variant: r.u32(),
            variant_name: r.name(),
            source_id: r.u32(),
            compute_ns: r.big(),
            error: r.f64s(),
            u: r.f64s(),
            theta_hat: r.f64s(),
            gap: r.u32(),
        }
    }

    fn same<T: Recordable>(m: &T) {
        let mut fast = Vec::new();
        m.write_json(&mut fast).unwrap();
        let serde = serde_json::to_vec(m).unwrap();
        assert_eq!(
            String::from_utf8_lossy(&fast),
            String::from_utf8_lossy(&serde)
        );
    }

    #[test]
    fn the_fast_writer_writes_what_serde_json_writes() {
        let mut r = Rng(0x9e37_79b9_7f4a_7c15);
        for _ in 0..20_000 {
            same(&sensor(&mut r));
            same(&status(&mut r));
            same(&CommandMsg {
                seq: r.big(),
                source_id: r.u32(),
                variant: r.u32(),
                variant_name: r.name(),
                flags: r.u32(),
                u: r.f64s(),
                theta_hat: r.f64s(),
                receive_ns: r.big(),
                send_ns: r.big(),
                applied: r.u64() % 2 == 0,
            });
            same(&CycleMsg {
                seq: r.big(),
                t: r.f64(),
                flags: r.u32(),
                active_source: r.u32(),
                variant: r.u32(),
                variant_name: r.name(),
                rejected: r.u32(),
                rejected_count: r.u32(),
                saturated: r.u32(),
                standby_commands: r.u32(),
                q: r.f64s(),
                error: r.f64s(),
                u: r.f64s(),
                tau: r.f64s(),
                theta_hat: r.f64s(),
                latency_ns: StageLatencies(std::array::from_fn(|_| {
                    (r.u64() % 3 != 0).then(|| r.big())
                })),
            });
        }
    }

    fn bits<const N: usize>(v: &[f64; N]) -> [u64; N] {
        v.map(f64::to_bits)
    }

    fn sensor_bits(m: &SensorMsg) -> (u64, u64, u64, u64, [u64; 2], [u64; 2], u32, u32) {
        (
            m.seq,
            m.t.to_bits(),
            m.sample_time_ns,
            m.publish_ns,
            bits(&m.q),
            bits(&m.dq),
            m.active_source,
            m.status,
        )
    }

    /// The fast decoders give serde_json's answer, bit for bit, value or error.
    fn decodes_as_serde(payload: &[u8]) {
        let sample = |s: SensorSample| {
            (
                s.seq,
                s.sample_time_ns,
                s.publish_ns,
                bits(&s.q),
                bits(&s.dq),
                s.active_source,
                s.status,
            )
        };
        let lean = SensorMsg::sample_from_json(payload).map(sample);
        let whole = serde_json::from_slice::<SensorLean>(payload).map(|m| sample(m.sample()));
        match (&lean, &whole) {
            (Ok(a), Ok(b)) => assert_eq!(a, b, "{}", String::from_utf8_lossy(payload)),
            (Err(_), Err(_)) => {}
            _ => panic!(
                "{lean:?} vs {whole:?}: {}",
                String::from_utf8_lossy(payload)
            ),
        }
        let fast = SensorMsg::from_json(payload).map(|m| sensor_bits(&m));
        let slow = serde_json::from_slice::<SensorMsg>(payload).map(|m| sensor_bits(&m));
        match (&fast, &slow) {
            (Ok(a), Ok(b)) => assert_eq!(a, b, "{}", String::from_utf8_lossy(payload)),
            (Err(_), Err(_)) => {}
            _ => panic!("{fast:?} vs {slow:?}: {}", String::from_utf8_lossy(payload)),
        }
    }

    fn status_decodes_as_serde(payload: &[u8]) {
        let key = |s: StatusStep| (s.seq, s.source_id, bits(&s.u), s.gap);
        let fast = StatusStep::from_json(payload).map(key);
        let slow = serde_json::from_slice::<StatusStep>(payload).map(key);
        match (&fast, &slow) {
            (Ok(a), Ok(b)) => assert_eq!(a, b, "{}", String::from_utf8_lossy(payload)),
            (Err(_), Err(_)) => {}
            _ => panic!("{fast:?} vs {slow:?}: {}", String::from_utf8_lossy(payload)),
        }
    }

    #[test]
    fn the_fast_decoders_read_what_serde_json_reads() {
        let mut r = Rng(0x0123_4567_89ab_cdef);
        for _ in 0..20_000 {
            let s = sensor(&mut r);
            let mut p = Vec::new();
            s.write_json(&mut p).unwrap();
            decodes_as_serde(&p);
            // Other spellings of the same message: the generic path or serde_json.
            decodes_as_serde(&serde_json::to_vec_pretty(&s).unwrap());
            let sorted: Value = serde_json::from_slice(&p).unwrap();
            decodes_as_serde(&serde_json::to_vec(&sorted).unwrap());
            let st = status(&mut r);
            let mut p = Vec::new();
            st.write_json(&mut p).unwrap();
            status_decodes_as_serde(&p);
            let mut expected = StatusStep::from(&st);
            expected.u = expected.u.map(|x| if x.is_finite() { x } else { f64::NAN });
            let got = StatusStep::from_json(&p).unwrap();
            assert_eq!(
                (got.seq, got.source_id, bits(&got.u), got.gap),
                (
                    expected.seq,
                    expected.source_id,
                    bits(&expected.u),
                    expected.gap
                )
            );
            status_decodes_as_serde(&serde_json::to_vec_pretty(&st).unwrap());
        }
        for odd in [
            &br#"{"seq":1,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1,2],"dq":[0.5,0.25],"active_source":1,"status":0}"#[..],
            br#"{"seq":1,"t":1e400,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0}"#,
            br#"{"seq":1,"t":1e-400,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0}"#,
            br#"{"seq":1,"seq":1,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0}"#,
            br#"{"seq":1,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1}"#,
            br#"{"seq":1,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0,3.0],"dq":[0.5,0.25],"active_source":1,"status":0}"#,
            br#"{"seq":-1,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0}"#,
            br#"{"seq":1.0,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0}"#,
            br#"{"seq":01,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0}"#,
            br#"{"seq":1,"t":-0.0,"sample_time_ns":2,"publish_ns":3,"q":[null,2E5],"dq":[0.5,-0],"active_source":4294967296,"status":0}"#,
            br#"{"seq":1,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0,"extra":[1,"x"]} "#,
            br#"{"seq":1,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0}x"#,
            br#"{"seq":18446744073709551616,"t":0.5,"sample_time_ns":2,"publish_ns":3,"q":[1.0,2.0],"dq":[0.5,0.25],"active_source":1,"status":0}"#,
        ] {
            decodes_as_serde(odd);
        }
        for odd in [
            &br#"{"seq":1,"variant":2,"variant_name":"a\"b","source_id":1,"compute_ns":5,"error":[0.5,0.5],"u":[1.5,2.5],"theta_hat":[1.0],"gap":1}"#[..],
            br#"{"seq":1,"variant":2,"variant_name":"ab","source_id":1,"compute_ns":5,"error":[0.5,0.5],"u":[1.5,2.5],"theta_hat":[1.0],"gap":1,"gap":2}"#,
            br#"{"seq":1,"variant":2,"variant_name":"ab","source_id":1,"compute_ns":5,"error":[0.5,0.5],"u":[1,2.5],"theta_hat":[1.0],"gap":1}"#,
            br#"{"gap":1,"u":[1.5,2.5],"source_id":1,"seq":1}"#,
            br#"{"seq":1,"source_id":1,"u":[1.5,2.5]}"#,
        ] {
            status_decodes_as_serde(odd);
        }
    }
}
