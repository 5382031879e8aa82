//! What the bridge makes of one instance's records, statuses and notices: the JSON payloads
//! it publishes and the per-second summaries (latency per stage with
//! `torqueloop_report::{Stage, histogram}`, the live line). Pure: fed records, no ports.
//!
//! Payloads are JSON: a remote reader in any language (or `z_sub`) reads them without
//! torqueloop's `#[repr(C)]` layouts, so a `LAYOUT_VERSION` bump changes nothing off the host;
//! at the decimated rates the bridge publishes (50 records/s and one summary per second per
//! instance by default) the encoding costs a few µs per message.

use hdrhistogram::Histogram;
use serde_json::{json, Value};
use torqueloop_control::Variant;
use torqueloop_proto::{
    cycle_flags, get_text, norm, used, ControllerStatus, CycleRecord, NoticeKind, SwapNotice,
};
use torqueloop_report::{histogram, record, LoopCounts, Percentiles, Stage};

/// The short name of a wire variant id (`—` for one torqueloop does not know, `none` for
/// `u32::MAX`: no command applied).
pub fn variant_name(id: u32) -> String {
    if id == u32::MAX {
        return "none".into();
    }
    u8::try_from(id)
        .ok()
        .and_then(Variant::from_wire_id)
        .map_or_else(|| "—".to_owned(), |v| v.id().to_owned())
}

/// A number for JSON: `null` when not finite (JSON has no NaN).
fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

fn nums(xs: &[f64]) -> Value {
    Value::Array(xs.iter().map(|&x| num(x)).collect())
}

/// One cycle record, its fields named as in docs/protocol.md.
pub fn cycle_json(r: &CycleRecord) -> Value {
    json!({
        "seq": r.seq,
        "flags": r.flags,
        "ideal_tick_ns": r.ideal_tick_ns,
        "actual_tick_ns": r.actual_tick_ns,
        "sample_publish_ns": r.sample_publish_ns,
        "command_arrival_ns": r.command_arrival_ns,
        "controller_receive_ns": r.controller_receive_ns,
        "controller_send_ns": r.controller_send_ns,
        "active_source": r.active_source,
        "variant": variant_name(r.variant),
        "rejected": r.rejected,
        "rejected_count": r.rejected_count,
        "saturated": r.saturated,
        "standby_commands": r.standby_commands,
        "q": nums(used(&r.q, r.dof)),
        "error": nums(used(&r.error, r.dof)),
        "u": nums(used(&r.u, r.dof)),
        "tau": nums(used(&r.tau, r.dof)),
        "theta_hat": nums(used(&r.theta_hat, r.params)),
    })
}

/// One controller status.
pub fn status_json(s: &ControllerStatus) -> Value {
    json!({
        "source_id": s.source_id,
        "seq": s.seq,
        "variant": variant_name(s.variant),
        "compute_ns": s.compute_ns,
        "error": nums(used(&s.error, s.dof)),
        "u": nums(used(&s.u, s.dof)),
        "theta_hat": nums(used(&s.theta_hat, s.params)),
    })
}

/// One swap, handover or fallback notice. `past`: it was in the publisher's history when the
/// bridge subscribed (it happened before, not now).
pub fn notice_json(n: &SwapNotice, past: bool) -> Value {
    // A kind this build does not know is said as such, never taken for another.
    let kind = n.kind().map_or("unknown", NoticeKind::name);
    let accepted = n.accepted == 1;
    json!({
        "kind": kind,
        "accepted": accepted,
        "requested_seq": n.requested_seq,
        "effective_seq": accepted.then_some(n.effective_seq),
        "latency_ns": n.latency_ns,
        "variant": variant_name(n.variant),
        "from_source": n.from_source,
        "to_source": n.to_source,
        "bump": nums(used(&n.bump, n.dof)),
        "message": get_text(&n.message, n.message_len),
        "past": past,
    })
}

/// One stage's figures over a second (ns).
fn stage_json(p: &Percentiles) -> Value {
    json!({"count": p.count, "p50": p.p50, "p99": p.p99, "max": p.max})
}

/// An instance's figures, fed one record at a time and closed once a second.
pub struct Summary {
    stages: Vec<(Stage, Histogram<u64>)>,
    previous: Option<CycleRecord>,
    /// Counts since the bridge subscribed.
    pub total: LoopCounts,
    /// Counts in the current second.
    pub second: LoopCounts,
    /// The last applied variant (`u32::MAX`: none yet).
    pub variant: u32,
    /// ‖q̄‖ of the last record (rad).
    pub error: f64,
    /// The last record's seq and source.
    pub seq: u64,
    active_source: u32,
    lockstep: bool,
    /// The loop period, learned from consecutive records (s); `None` before two.
    pub period_s: Option<f64>,
    /// The first seq this subscription saw.
    pub first_seq: Option<u64>,
    last_second: Vec<(Stage, Percentiles)>,
}

impl Default for Summary {
    fn default() -> Self {
        Self::new()
    }
}

impl Summary {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self {
            stages: Stage::ALL.iter().map(|&s| (s, histogram())).collect(),
            previous: None,
            total: LoopCounts::default(),
            second: LoopCounts::default(),
            variant: u32::MAX,
            error: f64::NAN,
            seq: 0,
            active_source: 0,
            lockstep: false,
            period_s: None,
            first_seq: None,
            last_second: Stage::ALL
                .iter()
                .map(|&s| (s, Percentiles::default()))
                .collect(),
        }
    }

    /// Counts one record.
    pub fn push(&mut self, r: &CycleRecord) {
        for (stage, h) in &mut self.stages {
            if let Some(v) = stage.value(r, self.previous.as_ref()) {
                record(h, v);
            }
        }
        let previous_seq = self.previous.map(|p| p.seq);
        self.total.push(r, previous_seq);
        self.second.push(r, previous_seq);
        if let Some(p) = self.previous.filter(|p| p.seq + 1 == r.seq) {
            let ns = r.ideal_tick_ns.saturating_sub(p.ideal_tick_ns);
            if ns > 0 {
                self.period_s = Some(ns as f64 * 1e-9);
            }
        }
        if r.flags & cycle_flags::APPLIED != 0 {
            self.variant = r.variant;
        }
        self.error = norm(used(&r.error, r.dof));
        self.seq = r.seq;
        self.active_source = r.active_source;
        self.lockstep = r.flags & cycle_flags::LOCKSTEP != 0;
        self.first_seq.get_or_insert(r.seq);
        self.previous = Some(*r);
    }

    /// Closes the current second: its latency summary (per stage count, p50, p99, max in ns)
    /// and the live line; the second's histograms and counts start again.
    pub fn close_second(&mut self, host: &str, instance: &str, unix_ms: u64) -> (Value, Value) {
        for ((_, h), (_, last)) in self.stages.iter_mut().zip(self.last_second.iter_mut()) {
            *last = Percentiles::of(h);
            h.reset();
        }
        let stages: serde_json::Map<String, Value> = self
            .last_second
            .iter()
            .map(|(s, p)| (s.name().to_owned(), stage_json(p)))
            .collect();
        let latency = json!({
            "host": host,
            "instance": instance,
            "unix_ms": unix_ms,
            "interval_s": 1.0,
            "stages": stages,
        });
        let rtt = self
            .last_second
            .iter()
            .find(|(s, _)| *s == Stage::RoundTrip)
            .map_or(Percentiles::default(), |(_, p)| *p);
        let live = json!({
            "host": host,
            "instance": instance,
            "up": true,
            "unix_ms": unix_ms,
            "mode": if self.lockstep { "lockstep" } else { "realtime" },
            "seq": self.seq,
            "active_source": self.active_source,
            "variant": variant_name(self.variant),
            "tracking_error_rad": num(self.error),
            "cycles_last_s": self.second.cycles,
            "misses_last_s": self.second.deadline_misses,
            "misses": self.total.deadline_misses,
            "rejected": self.total.rejected_commands,
            "safe_torque_cycles": self.total.safe_torque_cycles,
            "round_trip_p99_us": (rtt.count > 0).then(|| rtt.p99 as f64 / 1e3),
            "records_seen": self.total.cycles,
            "records_lost": self.total.records_lost,
        });
        self.second = LoopCounts::default();
        (latency, live)
    }
}

/// The live line of an instance that went away.
pub fn gone_json(host: &str, instance: &str, unix_ms: u64) -> Value {
    json!({"host": host, "instance": instance, "up": false, "unix_ms": unix_ms})
}

#[cfg(test)]
mod tests {
    use super::*;
    use torqueloop_proto::notice_kind;

    fn rec(seq: u64) -> CycleRecord {
        let ideal = seq * 2_500_000;
        CycleRecord {
            seq,
            flags: cycle_flags::APPLIED
                | if seq == 3 {
                    cycle_flags::DEADLINE_MISSED
                } else {
                    0
                },
            ideal_tick_ns: ideal,
            actual_tick_ns: ideal + 10_000,
            sample_publish_ns: ideal + 11_000,
            controller_receive_ns: ideal + 20_000,
            controller_send_ns: ideal + 25_000,
            command_arrival_ns: ideal + 40_000,
            variant: u32::from(Variant::Spdhc.wire_id()),
            active_source: 1,
            dof: 2,
            error: torqueloop_proto::padded(&[0.003, 0.004]),
            ..Default::default()
        }
    }

    #[test]
    fn a_second_of_records_makes_the_live_line_and_the_latency_summary() {
        let mut s = Summary::new();
        for k in 0..10 {
            s.push(&rec(k));
        }
        s.push(&rec(12)); // 10 and 11 were lost on the way
        let (latency, live) = s.close_second("rig", "lab", 7);
        assert_eq!(live["variant"], "spdhc");
        assert_eq!(live["misses"], 1);
        assert_eq!(live["misses_last_s"], 1);
        assert_eq!(live["cycles_last_s"], 11);
        assert_eq!(live["records_lost"], 2);
        assert_eq!(live["mode"], "realtime");
        assert!((live["tracking_error_rad"].as_f64().unwrap() - 0.005).abs() < 1e-12);
        let rtt = live["round_trip_p99_us"].as_f64().unwrap();
        assert!((rtt - 29.0).abs() < 0.1, "{rtt}");
        let round_trip = &latency["stages"]["round_trip"];
        assert_eq!(round_trip["count"], 11);
        assert_eq!(latency["stages"]["compute"]["count"], 11);
        assert!((s.period_s.unwrap() - 0.0025).abs() < 1e-12);
        // The next second starts empty; the totals go on.
        let (latency, live) = s.close_second("rig", "lab", 8);
        assert_eq!(live["cycles_last_s"], 0);
        assert_eq!(live["misses"], 1);
        assert_eq!(live["round_trip_p99_us"], Value::Null);
        assert_eq!(latency["stages"]["round_trip"]["count"], 0);
    }

    #[test]
    fn payloads_name_the_fields_and_turn_nan_into_null() {
        let j = cycle_json(&rec(4));
        assert_eq!(j["seq"], 4);
        assert_eq!(j["variant"], "spdhc");
        assert_eq!(j["error"][1], 0.004);
        let n = SwapNotice {
            kind: notice_kind::HANDOVER,
            accepted: 0,
            dof: 2,
            ..Default::default()
        };
        let j = notice_json(&n, true);
        assert_eq!(j["kind"], "handover");
        assert_eq!(j["effective_seq"], Value::Null);
        assert_eq!(j["bump"], json!([null, null]));
        assert_eq!(j["past"], true);
        assert_eq!(variant_name(u32::MAX), "none");
        assert_eq!(variant_name(99), "—");
        // A kind this build does not know is not taken for a fallback.
        let n = SwapNotice {
            kind: 7,
            ..Default::default()
        };
        let j = notice_json(&n, false);
        assert_eq!(j["kind"], "unknown");
        let text = crate::client::event_text("h", "i", &j);
        assert!(text.contains("unknown to this build"), "{text}");
    }
}
