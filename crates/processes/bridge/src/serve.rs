//! The bridge process: finds the instances of this host, subscribes to each one's `cycle`,
//! `status` and `swap-events` services (fan-out services with safe overflow, published from
//! the loop's helper threads: a subscriber that comes, lags or dies never blocks or disturbs
//! a hard thread), and republishes them on Zenoh; serves the read-only queries and, with
//! `--allow-remote-control`, switch and handover.

use crate::control::{self, ControlContext};
use crate::discover::{self, Filter};
use crate::keys;
use crate::monitor::{self, Summary};
use crate::security::{self, Enforced, SessionOptions};
use serde_json::{json, Value};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use torqueloop_proto::ipc::{self, Subscriber};
use torqueloop_proto::{ControllerStatus, CycleRecord, SwapNotice};
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::Wait;

/// Everything the bridge is started with.
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    /// This host's name in the keys.
    pub host: String,
    /// The Zenoh session's set-up and security.
    pub session: SessionOptions,
    /// Cycle records (and statuses) published per second and instance; 0: none.
    pub rate_hz: f64,
    /// Which instances to serve.
    pub instances: Filter,
    /// The loop's cores (`rt.plant_core`, `rt.controller_core`; negative: not pinned), which
    /// the bridge keeps off.
    pub loop_cores: Vec<i64>,
    /// The period assumed for an instance before its records tell it (s).
    pub default_period_s: f64,
    /// How often the instances are looked for.
    pub scan_every: Duration,
    /// No line per instance found or gone.
    pub quiet: bool,
}

/// The node name the bridge uses on each instance.
pub const NODE: &str = "torqueloop-bridge";

/// What the queryables read: one view per instance, and the bridge's own description.
#[derive(Debug, Default)]
pub struct Shared {
    /// The instances served now.
    pub instances: BTreeMap<String, InstanceView>,
    /// Counters since start.
    pub stats: Stats,
}

/// The last figures of one instance.
#[derive(Debug, Clone, Default)]
pub struct InstanceView {
    /// The last live line (`null` before the first second closed).
    pub live: Value,
    /// The last latency summary.
    pub latency: Value,
    /// The loop period learned from its records (s).
    pub period_s: Option<f64>,
}

/// The bridge's counters.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Stats {
    /// Cycle records received, all instances.
    pub records_in: u64,
    /// Records missing between the ones received (the bridge's subscriber lagged).
    pub records_lost: u64,
    /// Messages put on Zenoh.
    pub puts: u64,
    /// Remote switch/handover requests answered.
    pub control_requests: u64,
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// One watched instance: its iceoryx2 ports and what the bridge made of them so far.
struct Watched {
    name: String,
    _node: iceoryx2::node::Node<ipc::Service>,
    cycle: Subscriber<CycleRecord>,
    status: Subscriber<ControllerStatus>,
    notices: Subscriber<SwapNotice>,
    summary: Summary,
    latest: Option<CycleRecord>,
    latest_published: Option<u64>,
    statuses: HashMap<u32, (ControllerStatus, bool)>,
    next_publish: Instant,
    cycle_pub: zenoh::pubsub::Publisher<'static>,
    events_pub: zenoh::pubsub::Publisher<'static>,
    latency_pub: zenoh::pubsub::Publisher<'static>,
    live_pub: zenoh::pubsub::Publisher<'static>,
}

fn publisher(
    session: &zenoh::Session,
    key: String,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    session
        .declare_publisher(key.clone())
        .encoding(Encoding::APPLICATION_JSON)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot declare the Zenoh publisher {key}: {e}"))
}

impl Watched {
    fn open(session: &zenoh::Session, host: &str, instance: &str) -> anyhow::Result<Self> {
        let node = ipc::node(instance, NODE)?;
        let status = ipc::subscriber(&ipc::status(&node, instance)?)?;
        let cycle = ipc::subscriber(&ipc::cycle(&node, instance)?)?;
        let notices = ipc::subscriber(&ipc::swap_events(&node, instance)?)?;
        Ok(Self {
            name: instance.to_owned(),
            _node: node,
            cycle,
            status,
            notices,
            summary: Summary::new(),
            latest: None,
            latest_published: None,
            statuses: HashMap::new(),
            next_publish: Instant::now(),
            cycle_pub: publisher(session, keys::cycle(host, instance))?,
            events_pub: publisher(session, keys::events(host, instance))?,
            latency_pub: publisher(session, keys::latency(host, instance))?,
            live_pub: publisher(session, keys::live(host, instance))?,
        })
    }

    /// Drains the subscribers; publishes what is due. Returns (records, puts).
    fn poll(&mut self, session: &zenoh::Session, host: &str, rate_hz: f64) -> (u64, u64) {
        let mut records = 0u64;
        let mut puts = 0u64;
        while let Ok(Some(r)) = self.cycle.receive() {
            let r = *r;
            self.summary.push(&r);
            self.latest = Some(r);
            records += 1;
        }
        while let Ok(Some(s)) = self.status.receive() {
            self.statuses.insert(s.source_id, (*s, true));
        }
        while let Ok(Some(n)) = self.notices.receive() {
            // A notice from before the bridge subscribed (the publisher's history) says so.
            // (Carried out: took effect before; refused: was asked before.)
            let past = match self.summary.first_seq {
                None => true,
                Some(first) if n.accepted == 1 => n.effective_seq < first,
                Some(first) => n.requested_seq < first,
            };
            let payload = monitor::notice_json(&n, past).to_string();
            puts += u64::from(self.events_pub.put(payload).wait().is_ok());
        }
        let now = Instant::now();
        if rate_hz > 0.0 && now >= self.next_publish {
            if let Some(r) = self.latest.filter(|r| Some(r.seq) != self.latest_published) {
                let payload = monitor::cycle_json(&r).to_string();
                puts += u64::from(self.cycle_pub.put(payload).wait().is_ok());
                self.latest_published = Some(r.seq);
            }
            for (source, (s, fresh)) in self.statuses.iter_mut() {
                if std::mem::take(fresh) {
                    let payload = monitor::status_json(s).to_string();
                    let put = session
                        .put(keys::status(host, &self.name, *source), payload)
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait();
                    puts += u64::from(put.is_ok());
                }
            }
            let step = Duration::from_secs_f64(1.0 / rate_hz);
            self.next_publish += step;
            if self.next_publish < now {
                self.next_publish = now + step;
            }
        }
        (records, puts)
    }
}

/// Logs a line unless quiet.
macro_rules! note {
    ($quiet:expr, $($t:tt)*) => {
        if !$quiet {
            eprintln!("torqueloop-bridge: {}", format!($($t)*));
        }
    };
}

/// The bridge's description (`torqueloop/<host>/bridge`). `zid`: its Zenoh session's id,
/// which every answer it sends carries, so that a client can tell its answers from a peer's.
pub fn describe(
    host: &str,
    zid: &str,
    remote_control: bool,
    enforced: &Enforced,
    shared: &Shared,
) -> Value {
    json!({
        "host": host,
        "zid": zid,
        "login": enforced.login,
        "own_keys_guarded": enforced.own_keys_guarded,
        "version": env!("CARGO_PKG_VERSION"),
        "remote_control": remote_control,
        "authentication": enforced.authentication,
        "access_control": if enforced.control_users.is_some() { "auth-file" } else if remote_control { "zenoh-config" } else { "none" },
        "instances": shared.instances.keys().collect::<Vec<_>>(),
        "stats": shared.stats,
    })
}

/// Runs the bridge until `shutdown`.
pub fn run(o: &BridgeOptions, shutdown: &torqueloop_rt::Shutdown) -> anyhow::Result<()> {
    keys::check_chunk("host", &o.host).map_err(anyhow::Error::msg)?;
    // Before any thread exists (Zenoh's runtime threads inherit this affinity): never on the
    // loop's cores.
    match torqueloop_rt::host::keep_off(&o.loop_cores) {
        Ok(true) => note!(o.quiet, "running off the loop's cores {:?}", o.loop_cores),
        Ok(false) => {}
        Err(e) => anyhow::bail!(
            "cannot keep off the loop's cores {:?}: {e}; the bridge never runs on them",
            o.loop_cores
        ),
    }
    let (cfg, enforced) = security::bridge_config(&o.session, &o.host)?;
    let session = zenoh::open(cfg).wait().map_err(|e| {
        anyhow::anyhow!(
            "cannot open the Zenoh session: {} (is another process listening on {:?}?)",
            crate::client::zenoh_error(e),
            o.session.listen
        )
    })?;
    let shared = Arc::new(Mutex::new(Shared::default()));
    let host = o.host.clone();

    // Read-only queries: live lines and latency summaries of the instances, the bridge itself.
    let mut queryables = Vec::new();
    for leaf in ["live", "latency"] {
        let shared = shared.clone();
        let host2 = host.clone();
        let q = session
            .declare_queryable(keys::instance_key(&host, "*", leaf))
            .callback(move |query| {
                let views: Vec<(String, Value)> = {
                    let s = shared.lock().unwrap_or_else(|p| p.into_inner());
                    s.instances
                        .iter()
                        .map(|(name, v)| {
                            (
                                name.clone(),
                                if leaf == "live" {
                                    v.live.clone()
                                } else {
                                    v.latency.clone()
                                },
                            )
                        })
                        .collect()
                };
                for (name, value) in views {
                    let key = keys::instance_key(&host2, &name, leaf);
                    let matches = KeyExpr::try_from(key.as_str())
                        .is_ok_and(|k| k.intersects(query.key_expr()));
                    if matches && !value.is_null() {
                        let _ = query
                            .reply(key, value.to_string())
                            .encoding(Encoding::APPLICATION_JSON)
                            .wait();
                    }
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot declare the {leaf} queryable: {e}"))?;
        queryables.push(q);
    }
    {
        let shared = shared.clone();
        let host2 = host.clone();
        let enforced2 = enforced.clone();
        let remote = o.session.allow_remote_control;
        let zid = session.zid().to_string();
        let q = session
            .declare_queryable(keys::bridge(&host))
            .callback(move |query| {
                let text = {
                    let s = shared.lock().unwrap_or_else(|p| p.into_inner());
                    describe(&host2, &zid, remote, &enforced2, &s).to_string()
                };
                let _ = query
                    .reply(keys::bridge(&host2), text)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait();
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot declare the bridge queryable: {e}"))?;
        queryables.push(q);
    }
    if o.session.allow_remote_control {
        let ctx = ControlContext {
            host: host.clone(),
            shared: shared.clone(),
            default_period_s: o.default_period_s,
            in_flight: Arc::new(std::sync::atomic::AtomicUsize::new(0)),
            quiet: o.quiet,
        };
        queryables.extend(control::declare(&session, &ctx)?);
    }
    let security = match (&enforced.control_users, o.session.allow_remote_control) {
        (_, false) => "read-only".to_owned(),
        (Some(users), true) => format!("remote control for {}", users.join(", ")),
        (None, true) => "remote control as the zenoh configuration's access control allows".into(),
    };
    note!(
        o.quiet,
        "host {host}, zenoh id {}, {security}{}",
        session.zid(),
        if enforced.authentication {
            ", sessions authenticated"
        } else {
            ""
        }
    );

    let mut watched: BTreeMap<String, Watched> = BTreeMap::new();
    let mut refused: BTreeSet<String> = BTreeSet::new();
    let mut next_scan = Instant::now();
    let mut next_second = Instant::now() + Duration::from_secs(1);
    let mut stats = Stats::default();
    while !shutdown.requested() {
        let now = Instant::now();
        if now >= next_scan {
            next_scan = now + o.scan_every;
            let present = discover::instances_with_services();
            let wanted: BTreeSet<String> = present
                .into_iter()
                .filter(|i| o.instances.matches(i) && keys::check_chunk("instance", i).is_ok())
                .filter(|i| discover::is_up(i))
                .collect();
            let gone: Vec<String> = watched
                .keys()
                .filter(|i| !wanted.contains(*i))
                .cloned()
                .collect();
            for name in gone {
                if let Some(w) = watched.remove(&name) {
                    let _ = w
                        .live_pub
                        .put(monitor::gone_json(&host, &name, unix_ms()).to_string())
                        .wait();
                }
                shared
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .instances
                    .remove(&name);
                note!(o.quiet, "instance {name} is gone");
            }
            for name in wanted {
                if watched.contains_key(&name) {
                    continue;
                }
                match Watched::open(&session, &host, &name) {
                    Ok(w) => {
                        refused.remove(&name);
                        note!(o.quiet, "serving instance {name}");
                        shared
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .instances
                            .insert(name.clone(), InstanceView::default());
                        watched.insert(name, w);
                    }
                    Err(e) => {
                        if refused.insert(name.clone()) {
                            note!(o.quiet, "cannot serve instance {name}: {e:#}");
                        }
                    }
                }
            }
        }
        for w in watched.values_mut() {
            let (records, puts) = w.poll(&session, &host, o.rate_hz);
            stats.records_in += records;
            stats.puts += puts;
        }
        if now >= next_second {
            next_second += Duration::from_secs(1);
            if next_second < now {
                next_second = now + Duration::from_secs(1);
            }
            let ms = unix_ms();
            let mut views = Vec::new();
            let mut lost = 0;
            for w in watched.values_mut() {
                let (latency, live) = w.summary.close_second(&host, &w.name, ms);
                stats.puts += u64::from(w.latency_pub.put(latency.to_string()).wait().is_ok());
                stats.puts += u64::from(w.live_pub.put(live.to_string()).wait().is_ok());
                lost += w.summary.total.records_lost;
                views.push((
                    w.name.clone(),
                    InstanceView {
                        live,
                        latency,
                        period_s: w.summary.period_s,
                    },
                ));
            }
            let mut s = shared.lock().unwrap_or_else(|p| p.into_inner());
            for (name, view) in views {
                s.instances.insert(name, view);
            }
            s.stats.records_in = stats.records_in;
            s.stats.records_lost = lost;
            s.stats.puts = stats.puts;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    drop(watched);
    drop(queryables);
    let _ = session.close().wait();
    Ok(())
}
