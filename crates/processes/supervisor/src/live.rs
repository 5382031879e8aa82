//! The live view: the supervisor's feeds served over the Foxglove WebSocket protocol
//! ([`torqueloop_live`]), with the recording's channels and protobuf messages ([`torqueloop_record`]),
//! so Foxglove's Plot panel shows the same fields live as it does in a recording.
//!
//! `/cycle` and `/controller/<id>/status` are decimated to `live.rate_hz` messages a second
//! (wall time); `/events` and `/latency` (per stage and second) are sent whole. Nothing is
//! serialised for a channel no client subscribes to. It all runs on the supervisor's thread,
//! after the records are taken, so it never touches the loop.

use std::net::SocketAddr;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use torqueloop_config::Config;
use torqueloop_live::{ChannelId, ChannelSpec, LiveOptions, LiveServer, Schema};
use torqueloop_proto::{ControllerStatus, CycleRecord, SwapNotice};
use torqueloop_record::{
    status_topic, CycleMsg, EventMsg, LatencyMsg, Recordable, StatusMsg, CYCLE_TOPIC, EVENTS_TOPIC,
    FILE_DESCRIPTOR_SET, LATENCY_TOPIC,
};
use torqueloop_report::Stage;

fn spec<T: Recordable>(topic: &str) -> ChannelSpec {
    ChannelSpec {
        topic: topic.to_owned(),
        schema_name: T::SCHEMA_NAME.to_owned(),
        schema: Schema::Protobuf(FILE_DESCRIPTOR_SET.to_vec()),
    }
}

/// Encodes `msg` into `scratch` and publishes it on `channel`.
fn publish<T: Recordable>(server: &LiveServer, scratch: &mut Vec<u8>, channel: ChannelId, msg: &T) {
    scratch.clear();
    msg.encode_raw(scratch);
    server.publish(channel, now_ns(), scratch);
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The server and what it sent last.
pub struct LiveView {
    server: LiveServer,
    cycle: ChannelId,
    events: ChannelId,
    latency: ChannelId,
    statuses: Vec<(u32, ChannelId, Option<Instant>)>,
    every: Duration,
    last_cycle: Option<Instant>,
    /// The encoded message, and one message of each per-cycle kind, refilled in place.
    scratch: Vec<u8>,
    cycle_msg: CycleMsg,
    status_msg: StatusMsg,
}

impl LiveView {
    /// Serves on `addr`: `/cycle`, `/events`, `/latency` and the status of each configured
    /// source (`ipc.sources`).
    pub fn bind(addr: SocketAddr, cfg: &Config) -> anyhow::Result<Self> {
        let mut specs = vec![
            spec::<CycleMsg>(CYCLE_TOPIC),
            spec::<EventMsg>(EVENTS_TOPIC),
            spec::<LatencyMsg>(LATENCY_TOPIC),
        ];
        for &source in &cfg.ipc.sources {
            specs.push(spec::<StatusMsg>(&status_topic(source)));
        }
        let options = LiveOptions {
            server_name: format!("torqueloop {}", cfg.ipc.instance),
            allow_remote: cfg.live.allow_remote,
            ..LiveOptions::default()
        };
        let server = LiveServer::bind(addr, specs, options).map_err(|e| match e {
            torqueloop_live::LiveError::NotLoopback { .. } => anyhow::anyhow!(
                "{e}; the live view has no authentication: to serve it beyond this host anyway, set live.allow_remote = true"
            ),
            e => anyhow::Error::from(e),
        })?;
        let id = |topic: &str| server.channel(topic).expect("advertised above");
        let (cycle, events, latency) = (id(CYCLE_TOPIC), id(EVENTS_TOPIC), id(LATENCY_TOPIC));
        let statuses = cfg
            .ipc
            .sources
            .iter()
            .map(|&s| (s, id(&status_topic(s)), None))
            .collect();
        Ok(Self {
            server,
            cycle,
            events,
            latency,
            statuses,
            every: Duration::from_secs_f64(1.0 / cfg.live.rate_hz),
            last_cycle: None,
            scratch: Vec::with_capacity(4096),
            cycle_msg: CycleMsg::default(),
            status_msg: StatusMsg::default(),
        })
    }

    /// Where it listens.
    pub fn local_addr(&self) -> SocketAddr {
        self.server.local_addr()
    }

    fn send<T: Recordable>(&mut self, channel: ChannelId, msg: &T) {
        publish(&self.server, &mut self.scratch, channel, msg);
    }

    fn due(last: &mut Option<Instant>, every: Duration) -> bool {
        let now = Instant::now();
        if last.is_some_and(|t| now.duration_since(t) < every) {
            return false;
        }
        *last = Some(now);
        true
    }

    /// A cycle record (and the one before it, for the period stage); sent if one is due.
    pub fn cycle(&mut self, r: &CycleRecord, previous: Option<&CycleRecord>) {
        if !self.server.wanted(self.cycle) || !Self::due(&mut self.last_cycle, self.every) {
            return;
        }
        self.cycle_msg.set(r, previous);
        publish(&self.server, &mut self.scratch, self.cycle, &self.cycle_msg);
    }

    /// A controller's status; sent if one of its source is due.
    pub fn status(&mut self, s: &ControllerStatus) {
        let every = self.every;
        let Some(slot) = self
            .statuses
            .iter_mut()
            .find(|(id, _, _)| *id == s.source_id)
        else {
            return;
        };
        let channel = slot.1;
        if !self.server.wanted(channel) || !Self::due(&mut slot.2, every) {
            return;
        }
        self.status_msg.set(s);
        publish(&self.server, &mut self.scratch, channel, &self.status_msg);
    }

    /// A swap, handover or fallback.
    pub fn notice(&mut self, n: &SwapNotice) {
        if self.server.wanted(self.events) {
            self.send(self.events, &EventMsg::from(n));
        }
    }

    /// The closed second of one stage, which began at `start`.
    pub fn latency(&mut self, stage: Stage, start: SystemTime, h: &hdrhistogram::Histogram<u64>) {
        if self.server.wanted(self.latency) {
            let start_ns = start
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64);
            self.send(
                self.latency,
                &LatencyMsg::from_histogram(stage, start_ns, h),
            );
        }
    }
}
