//! The messages of a recording: one protobuf message per channel, defined once in
//! `proto/torqueloop.proto`.
//!
//! The Rust types are generated from that file at build time (prost), and the same file,
//! compiled to a `FileDescriptorSet` ([`FILE_DESCRIPTOR_SET`]), is the schema every channel of
//! a recording and of the live view carries: a reader needs nothing but the file. This module
//! adds what the `.proto` cannot say: each message's channel ([`Recordable`]), how it is made
//! from the loop's records, and how a replay turns one back into the loop's types, refusing a
//! message whose arrays do not have the arm's length ([`RecordError::Shape`]).

use std::borrow::Cow;

use hdrhistogram::Histogram;
use prost::Message;

use crate::RecordError;
use torqueloop_control::Variant;
use torqueloop_proto::{
    padded, used, ControllerStatus, CycleRecord, KeptCommand, NoticeKind, SensorSample, SwapNotice,
    TorqueCommand, MAX_JOINTS,
};
use torqueloop_report::Stage;

#[allow(missing_docs, clippy::all)]
mod generated {
    include!(concat!(env!("OUT_DIR"), "/torqueloop.rs"));
}

pub use generated::{
    CommandMsg, CycleMsg, EventMsg, LatencyMsg, ReplayMsg, SensorMsg, StageLatencies, StatusMsg,
};

/// `proto/torqueloop.proto` compiled: the `FileDescriptorSet` (without comments) that every
/// schema record of a recording, and every channel of the live view, carries.
pub static FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/torqueloop.fds"));

/// The schema encoding of every channel (MCAP's well-known `protobuf`: the schema is a
/// `FileDescriptorSet`, its name the message's full name).
pub const SCHEMA_ENCODING: &str = "protobuf";
/// The message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "protobuf";

/// The recording format this build writes (its `build` metadata's `recording_format`): 3,
/// protobuf messages, each value once (the applied command is its cycle's; `/source/<id>/command`
/// holds the commands not applied). This build also reads format 2 (protobuf, every command
/// on its source's channel; no `recording_format` key), whose messages are the same types with
/// more of them. Format 1 (JSON messages with JSON Schemas) was written before; a reader
/// refuses it, naming both.
pub const FORMAT: u32 = 3;

/// The topic of [`SensorMsg`].
pub const SENSOR_TOPIC: &str = "/sensor";
/// The topic of [`CycleMsg`].
pub const CYCLE_TOPIC: &str = "/cycle";
/// The topic of [`EventMsg`].
pub const EVENTS_TOPIC: &str = "/events";
/// The topic of [`LatencyMsg`].
pub const LATENCY_TOPIC: &str = "/latency";
/// The topic of [`ReplayMsg`] (in a replay's file).
pub const REPLAY_TOPIC: &str = "/replay/command";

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

/// A message type with a channel of its own: its schema name, topic and MCAP sequence number.
pub trait Recordable: Message + Default {
    /// The MCAP schema name: the message's full protobuf name (`torqueloop.SensorMsg`, …).
    const SCHEMA_NAME: &'static str;
    /// The channel this message belongs on.
    fn route(&self) -> Route;
    /// The value of the MCAP `sequence` field: the loop's seq (MCAP keeps its low 32 bits), or
    /// `None` for the channel's running message count.
    fn sequence(&self) -> Option<u64>;
}

macro_rules! recordable {
    ($t:ty, $name:literal, $route:expr, $sequence:expr) => {
        impl Recordable for $t {
            const SCHEMA_NAME: &'static str = concat!("torqueloop.", $name);
            fn route(&self) -> Route {
                $route(self)
            }
            fn sequence(&self) -> Option<u64> {
                $sequence(self)
            }
        }
    };
}

recordable!(
    SensorMsg,
    "SensorMsg",
    |_| Route::Fixed(SENSOR_TOPIC),
    |m: &Self| Some(m.seq)
);
recordable!(
    CommandMsg,
    "CommandMsg",
    |m: &Self| Route::Command(m.source_id),
    |m: &Self| Some(m.seq)
);
recordable!(
    StatusMsg,
    "StatusMsg",
    |m: &Self| Route::Status(m.source_id),
    |m: &Self| Some(m.seq)
);
recordable!(
    CycleMsg,
    "CycleMsg",
    |_| Route::Fixed(CYCLE_TOPIC),
    |m: &Self| Some(m.seq)
);
// Events and latency summaries are numbered by their channel's running count.
recordable!(EventMsg, "EventMsg", |_| Route::Fixed(EVENTS_TOPIC), |_| {
    None
});
recordable!(
    LatencyMsg,
    "LatencyMsg",
    |_| Route::Fixed(LATENCY_TOPIC),
    |_| None
);
recordable!(
    ReplayMsg,
    "ReplayMsg",
    |_| Route::Fixed(REPLAY_TOPIC),
    |m: &Self| Some(m.seq)
);

/// A message's joint array as a wire vector, or [`RecordError::Shape`] naming the field when
/// its length is not `expected` (the message's own joint count).
fn joints(
    schema: &'static str,
    field: &'static str,
    values: &[f64],
    expected: usize,
) -> Result<[f64; MAX_JOINTS], RecordError> {
    if values.len() != expected {
        return Err(RecordError::Shape {
            schema,
            field,
            len: values.len(),
            expected,
        });
    }
    Ok(padded(values))
}

/// The joint count of a message whose first joint array is `values`: 1 to [`MAX_JOINTS`], or
/// [`RecordError::Shape`].
fn dof_of(schema: &'static str, field: &'static str, values: &[f64]) -> Result<u32, RecordError> {
    if values.is_empty() || values.len() > MAX_JOINTS {
        return Err(RecordError::Shape {
            schema,
            field,
            len: values.len(),
            expected: values.len().clamp(1, MAX_JOINTS),
        });
    }
    Ok(values.len() as u32)
}

/// `v` made a copy of `x`, in the capacity it has (no allocation once it has held as many).
fn put(v: &mut Vec<f64>, x: &[f64]) {
    v.clear();
    v.extend_from_slice(x);
}

/// `s` made `x`, in the capacity it has.
fn put_str(s: &mut String, x: &str) {
    s.clear();
    s.push_str(x);
}

impl SensorMsg {
    /// The message of sample `s`.
    pub fn new(s: &SensorSample) -> Self {
        let mut m = Self::default();
        m.set(s);
        m
    }

    /// This message made that of sample `s`, reusing its arrays (the recorder's way: no
    /// allocation per cycle).
    pub fn set(&mut self, s: &SensorSample) {
        self.seq = s.seq;
        self.sample_time_ns = s.sample_time_ns;
        self.publish_ns = s.publish_ns;
        put(&mut self.q, used(&s.q, s.dof));
        put(&mut self.dq, used(&s.dq, s.dof));
        self.active_source = s.active_source;
        self.status = s.status;
    }

    /// The sample as the plant published it (this build's layout version), its `dof` the
    /// length of `q`.
    pub fn sample(&self) -> Result<SensorSample, RecordError> {
        let dof = dof_of(Self::SCHEMA_NAME, "q", &self.q)?;
        Ok(SensorSample {
            layout_version: torqueloop_proto::LAYOUT_VERSION,
            status: self.status,
            seq: self.seq,
            sample_time_ns: self.sample_time_ns,
            publish_ns: self.publish_ns,
            active_source: self.active_source,
            dof,
            q: joints(Self::SCHEMA_NAME, "q", &self.q, dof as usize)?,
            dq: joints(Self::SCHEMA_NAME, "dq", &self.dq, dof as usize)?,
        })
    }

    /// Decodes a `/sensor` payload straight into the sample.
    pub fn decode_sample(payload: &[u8]) -> Result<SensorSample, RecordError> {
        Self::default().read_sample(payload)
    }

    /// Decodes a `/sensor` payload into this message, reusing its arrays, and gives the sample
    /// (a replay's way: no allocation per step).
    pub fn read_sample(&mut self, payload: &[u8]) -> Result<SensorSample, RecordError> {
        self.clear();
        self.merge(payload)?;
        self.sample()
    }
}

impl CommandMsg {
    /// The message of command `c`, one the plant collected and did not apply.
    pub fn new(c: &TorqueCommand) -> Self {
        let mut m = Self::default();
        m.set(&KeptCommand::from(c));
        m
    }

    /// This message made that of command `c` (as the plant keeps it), reusing its arrays.
    pub fn set(&mut self, c: &KeptCommand) {
        self.seq = c.seq;
        self.source_id = c.source_id;
        self.variant = c.variant;
        put_str(&mut self.variant_name, variant_name(c.variant));
        self.flags = c.flags;
        put(&mut self.u, used(&c.u, c.dof));
        self.receive_ns = c.receive_ns;
        self.send_ns = c.send_ns;
    }
}

impl From<&ControllerStatus> for StatusMsg {
    fn from(s: &ControllerStatus) -> Self {
        let mut m = Self::default();
        m.set(s);
        m
    }
}

impl StatusMsg {
    /// This message made that of status `s`, reusing its arrays.
    pub fn set(&mut self, s: &ControllerStatus) {
        self.seq = s.seq;
        self.variant = s.variant;
        put_str(&mut self.variant_name, variant_name(s.variant));
        self.source_id = s.source_id;
        self.compute_ns = s.compute_ns;
        put(&mut self.error, used(&s.error, s.dof));
        put(&mut self.u, used(&s.u, s.dof));
        put(&mut self.theta_hat, used(&s.theta_hat, s.params));
        self.gap = s.gap;
    }
}

/// What a replay needs of a [`StatusMsg`]: which step it was and what it commanded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusStep {
    /// The sample the step answered.
    pub seq: u64,
    /// The law's wire id.
    pub variant: u32,
    /// The controller's source id.
    pub source_id: u32,
    /// The arm's joints (the entries of `u`).
    pub dof: u32,
    /// The commanded torque (N m).
    pub u: [f64; MAX_JOINTS],
    /// Seqs since the controller's previous step (0 on its first).
    pub gap: u32,
}

impl StatusStep {
    /// The step of status `s`, or [`RecordError::Shape`] when its `u` has no joints, more than
    /// [`MAX_JOINTS`], or another number than its `error`.
    pub fn of(s: &StatusMsg) -> Result<Self, RecordError> {
        let dof = dof_of(StatusMsg::SCHEMA_NAME, "u", &s.u)?;
        if !s.error.is_empty() {
            joints(StatusMsg::SCHEMA_NAME, "error", &s.error, dof as usize)?;
        }
        Ok(Self {
            seq: s.seq,
            variant: s.variant,
            source_id: s.source_id,
            dof,
            u: joints(StatusMsg::SCHEMA_NAME, "u", &s.u, dof as usize)?,
            gap: s.gap,
        })
    }

    /// Decodes a status payload straight into its step.
    pub fn decode(payload: &[u8]) -> Result<Self, RecordError> {
        Self::read(&mut StatusMsg::default(), payload)
    }

    /// Decodes a status payload into `scratch`, reusing its arrays, and gives its step (a
    /// replay's way: no allocation per step).
    pub fn read(scratch: &mut StatusMsg, payload: &[u8]) -> Result<Self, RecordError> {
        scratch.clear();
        scratch.merge(payload)?;
        Self::of(scratch)
    }
}

impl StageLatencies {
    /// The stages of cycle `r` (`previous`, the cycle before, gives the period).
    pub fn of(r: &CycleRecord, previous: Option<&CycleRecord>) -> Self {
        // By name, not by Stage::ALL's order.
        let value = |stage: Stage| stage.value(r, previous);
        Self {
            tick_lateness: value(Stage::TickLateness),
            period: value(Stage::Period),
            sample_to_controller: value(Stage::SampleToController),
            compute: value(Stage::Compute),
            round_trip: value(Stage::RoundTrip),
        }
    }

    /// The value of `stage`, if the cycle measured it.
    pub fn get(&self, stage: Stage) -> Option<u64> {
        match stage {
            Stage::TickLateness => self.tick_lateness,
            Stage::Period => self.period,
            Stage::SampleToController => self.sample_to_controller,
            Stage::Compute => self.compute,
            Stage::RoundTrip => self.round_trip,
        }
    }
}

impl CycleMsg {
    /// The message of cycle `r` (`previous`: the cycle before it, for the period stage).
    pub fn new(r: &CycleRecord, previous: Option<&CycleRecord>) -> Self {
        let mut m = Self::default();
        m.set(r, previous);
        m
    }

    /// This message made that of cycle `r`, reusing its arrays.
    pub fn set(&mut self, r: &CycleRecord, previous: Option<&CycleRecord>) {
        self.seq = r.seq;
        self.flags = r.flags;
        self.active_source = r.active_source;
        self.variant = r.variant;
        put_str(&mut self.variant_name, variant_name(r.variant));
        self.rejected = r.rejected;
        self.rejected_count = r.rejected_count;
        self.saturated = r.saturated;
        self.standby_commands = r.standby_commands;
        put(&mut self.error, used(&r.error, r.dof));
        put(&mut self.u, used(&r.u, r.dof));
        put(&mut self.tau, used(&r.tau, r.dof));
        put(&mut self.theta_hat, used(&r.theta_hat, r.params));
        self.latency_ns = Some(StageLatencies::of(r, previous));
    }

    /// The cycle's stage `stage`, if measured.
    pub fn stage(&self, stage: Stage) -> Option<u64> {
        self.latency_ns.as_ref().and_then(|l| l.get(stage))
    }
}

/// Turns cycle records into [`CycleMsg`]s, keeping the previous record for the period stage.
#[derive(Debug, Clone, Default)]
pub struct CycleStages {
    previous: Option<CycleRecord>,
}

impl CycleStages {
    /// Before the first cycle.
    pub fn new() -> Self {
        Self::default()
    }

    /// The message of `r`, the next cycle.
    pub fn message(&mut self, r: &CycleRecord) -> CycleMsg {
        let mut m = CycleMsg::default();
        self.set(&mut m, r);
        m
    }

    /// `m` made the message of `r`, the next cycle, reusing its arrays.
    pub fn set(&mut self, m: &mut CycleMsg, r: &CycleRecord) {
        m.set(r, self.previous.as_ref());
        self.previous = Some(*r);
    }
}

impl From<&SwapNotice> for EventMsg {
    fn from(n: &SwapNotice) -> Self {
        let accepted = n.accepted != 0;
        Self {
            kind: NoticeKind::from_wire(n.kind)
                .map_or("—", NoticeKind::name)
                .to_owned(),
            accepted,
            requested_seq: n.requested_seq,
            effective_seq: (accepted && n.effective_seq != u64::MAX).then_some(n.effective_seq),
            latency_ns: n.latency_ns,
            variant: n.variant,
            variant_name: variant_name(n.variant).to_owned(),
            from_source: n.from_source,
            to_source: n.to_source,
            bump: used(&n.bump, n.dof).to_vec(),
            blend_cycles: n.blend_cycles,
            message: torqueloop_proto::get_text(&n.message, n.message_len),
        }
    }
}

impl EventMsg {
    /// The event's kind, if this build knows it.
    pub fn notice_kind(&self) -> Option<NoticeKind> {
        NoticeKind::from_name(&self.kind)
    }
}

impl LatencyMsg {
    /// The summary of `h`, the values of `stage` in the interval starting at
    /// `interval_start_ns`; an empty interval has only its count.
    pub fn from_histogram(stage: Stage, interval_start_ns: u64, h: &Histogram<u64>) -> Self {
        let some = |v: u64| (!h.is_empty()).then_some(v);
        Self {
            stage: stage.name().to_owned(),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_descriptor_set_holds_every_recorded_message() {
        let set = prost_types::FileDescriptorSet::decode(FILE_DESCRIPTOR_SET).unwrap();
        let file = &set.file[0];
        assert_eq!(file.package(), "torqueloop");
        assert!(file.source_code_info.is_none(), "comments are not carried");
        let names: Vec<String> = file
            .message_type
            .iter()
            .map(|m| format!("torqueloop.{}", m.name()))
            .collect();
        for name in [
            SensorMsg::SCHEMA_NAME,
            CommandMsg::SCHEMA_NAME,
            StatusMsg::SCHEMA_NAME,
            CycleMsg::SCHEMA_NAME,
            EventMsg::SCHEMA_NAME,
            LatencyMsg::SCHEMA_NAME,
            ReplayMsg::SCHEMA_NAME,
        ] {
            assert!(names.iter().any(|n| n == name), "{name} in {names:?}");
        }
    }

    #[test]
    fn doubles_read_back_bit_for_bit_nan_and_infinities_too() {
        let values = [
            0.1 + 0.2,
            -0.0,
            f64::MIN_POSITIVE / 3.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let m = EventMsg {
            bump: values.to_vec(),
            ..EventMsg::default()
        };
        let back = EventMsg::decode(m.encode_to_vec().as_slice()).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.bump), bits(&values));
    }

    #[test]
    fn a_sample_with_the_wrong_number_of_joints_is_refused_naming_the_field() {
        let m = SensorMsg {
            q: vec![0.0; 3],
            dq: vec![0.0; 2],
            ..SensorMsg::default()
        };
        let e = m.sample().unwrap_err().to_string();
        assert!(
            e.contains("torqueloop.SensorMsg")
                && e.contains("dq has 2 elements")
                && e.contains("where 3 are expected"),
            "{e}"
        );
        let wide = SensorMsg {
            q: vec![0.0; MAX_JOINTS + 1],
            dq: vec![0.0; MAX_JOINTS + 1],
            ..SensorMsg::default()
        };
        let e = wide.sample().unwrap_err().to_string();
        assert!(e.contains("q has 9 elements"), "{e}");
    }

    #[test]
    fn a_six_joint_sample_reads_back_with_its_dof_and_only_its_joints_are_recorded() {
        let s = SensorSample {
            seq: 4,
            dof: 6,
            q: padded(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
            dq: padded(&[-1.0; 6]),
            ..SensorSample::default()
        };
        let m = SensorMsg::new(&s);
        assert_eq!(m.q.len(), 6, "the entries beyond dof are not recorded");
        let back = SensorMsg::decode_sample(&m.encode_to_vec()).unwrap();
        assert_eq!((back.dof, back.q, back.dq), (6, s.q, s.dq));
    }
}
