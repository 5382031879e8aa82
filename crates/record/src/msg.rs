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
        let kind = match NoticeKind::from_wire(n.kind) {
            Some(NoticeKind::Swap) => "swap",
            Some(NoticeKind::Handover) => "handover",
            Some(NoticeKind::Fallback) => "fallback",
            None => "—",
        };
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
