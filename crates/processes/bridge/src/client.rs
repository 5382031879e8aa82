//! The command line over Zenoh: `fleet`, `watch`, and the remote `switch` and `handover`
//! (`torqueloop fleet …` and `torqueloop switch --connect …` run these through the
//! `torqueloop-bridge` binary). A client session is a Zenoh client connected to one endpoint
//! (a bridge, or a router the bridges connect to), no scouting.
//!
//! Every answer is weighed by who sent it (the replier's Zenoh id): a host's bridge is
//! believed only when it is the one session answering for that host in its own name, a live
//! line only from that bridge for an instance it announces, and a switch or handover answer
//! only from that bridge's session. What is not believed is set apart and named, never acted
//! on (docs/fleet.md, "Who answers").

use crate::control::{Answered, Failed, HandoverQuery, SwitchQuery};
use crate::keys;
use crate::security;
use anyhow::{bail, Context};
use serde_json::Value;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use torqueloop_proto::request::{handover_answer, switch_answer};
use torqueloop_proto::NoticeKind;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::Wait;

/// A Zenoh error's text without the source location it ends with (`… at /…/orchestrator.rs:447.`).
pub fn zenoh_error(e: impl std::fmt::Display) -> String {
    let text = e.to_string();
    match text.find("  at /").or_else(|| text.find(" at /")) {
        Some(i) => text[..i].trim_end().to_owned(),
        None => text,
    }
}

/// How a client reaches the fleet.
#[derive(Debug, Clone)]
pub struct Connection {
    /// The endpoint (`tcp/127.0.0.1:7447`).
    pub endpoint: String,
    /// Log in as.
    pub user: Option<String>,
    /// With.
    pub password: Option<String>,
    /// A Zenoh configuration file to start from (TLS client certificate, …).
    pub zenoh_config: Option<std::path::PathBuf>,
}

impl Connection {
    /// Opens the session; a refused login or an unreachable endpoint says which and what to do.
    pub fn open(&self) -> anyhow::Result<zenoh::Session> {
        let cfg = security::client_config(
            &self.endpoint,
            self.user.as_deref(),
            self.password.as_deref(),
            self.zenoh_config.as_deref(),
        )?;
        zenoh::open(cfg).wait().map_err(|e| {
            let login = match &self.user {
                Some(u) => format!("the bridge refused the login of `{u}` (wrong password, or a user its --auth-file does not have)"),
                None => "the bridge requires a login (it runs with --auth-file): pass --user and --password".to_owned(),
            };
            anyhow::anyhow!(
                "cannot connect to {}: {}; either nothing listens there, or {login}",
                self.endpoint,
                zenoh_error(e)
            )
        })
    }

    fn who(&self) -> String {
        match &self.user {
            Some(u) => format!("authenticated as `{u}`"),
            None => "not authenticated".to_owned(),
        }
    }
}

/// One answer to a query: the key it came on, its JSON (or the error payload's text), and the
/// Zenoh session that sent it (every reply carries its replier's id).
#[derive(Debug, Clone)]
pub struct Answer {
    /// The reply's key (empty for an error reply).
    pub key: String,
    /// Its payload as JSON, or why not (an error reply's text).
    pub body: Result<Value, String>,
    /// The Zenoh id of the session that replied.
    pub from: Option<String>,
}

/// Every reply to `key` within `timeout`.
fn get_all(
    session: &zenoh::Session,
    key: &str,
    payload: Option<String>,
    timeout: Duration,
) -> anyhow::Result<Vec<Answer>> {
    let mut get = session
        .get(key)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout);
    if let Some(p) = payload {
        get = get.payload(p);
    }
    let replies = get
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot query {key}: {}", zenoh_error(e)))?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv() {
        let from = reply.replier_id().map(|id| id.zid().to_string());
        let answer = match reply.result() {
            Ok(sample) => {
                let text = sample
                    .payload()
                    .try_to_string()
                    .unwrap_or_default()
                    .into_owned();
                let key = sample.key_expr().as_str().to_owned();
                let body = serde_json::from_str(&text).map_err(|e| format!("{key}: not JSON: {e}"));
                Answer { key, body, from }
            }
            Err(err) => {
                let text = err
                    .payload()
                    .try_to_string()
                    .unwrap_or_default()
                    .into_owned();
                Answer {
                    key: String::new(),
                    body: Err(serde_json::from_str::<Failed>(&text).map_or(text, |f| f.error)),
                    from,
                }
            }
        };
        out.push(answer);
    }
    Ok(out)
}

/// A bridge that answered `torqueloop/<host>/bridge`, and whether it may be believed.
#[derive(Debug, Clone)]
pub struct BridgeSeen {
    /// The host it speaks for.
    pub host: String,
    /// The Zenoh id of the session that answered.
    pub zid: String,
    /// Its description.
    pub info: Value,
    /// Why it is not believed (`None`: believed).
    pub doubt: Option<String>,
}

/// Whether `chunk` is a plain key chunk (no wildcard, nothing Zenoh reads specially).
fn concrete(chunk: &str) -> bool {
    keys::check_chunk("host", chunk).is_ok()
}

/// The bridges that answered, each believed or not: a description counts only if it came on
/// its host's own concrete key, names the session that sent it as its `zid`, and is the only
/// one for its host (two sessions that claim one host are both doubted: one of them lies, and
/// the client cannot tell which). With `logged_in`, a bridge that neither authenticates the
/// sessions it serves nor logs in where it connects is doubted too.
pub fn bridges_seen(answers: Vec<Answer>, logged_in: bool) -> Vec<BridgeSeen> {
    let mut seen: Vec<BridgeSeen> = answers
        .into_iter()
        .filter_map(|a| {
            let info = a.body.ok()?;
            let zid = a.from.unwrap_or_default();
            let host = a
                .key
                .strip_prefix("torqueloop/")
                .and_then(|rest| rest.strip_suffix("/bridge"))
                .unwrap_or("")
                .to_owned();
            let doubt = if !concrete(&host) {
                Some(format!("it answered on `{}`, not on one host's key", a.key))
            } else if info["host"].as_str() != Some(host.as_str()) {
                Some(format!("its answer names host {} on {host}'s key", info["host"]))
            } else if zid.is_empty() || info["zid"].as_str() != Some(zid.as_str()) {
                Some(format!(
                    "it says it is Zenoh session {}, but session `{zid}` sent it",
                    info["zid"]
                ))
            } else if logged_in
                && info["authentication"] != true
                && info["login"].as_str().is_none()
            {
                Some("it neither authenticates its sessions nor logs in where it connects, and this client is logged in".to_owned())
            } else {
                None
            };
            Some(BridgeSeen {
                host,
                zid,
                info,
                doubt,
            })
        })
        .collect();
    seen.sort_by(|a, b| (&a.host, &a.zid).cmp(&(&b.host, &b.zid)));
    // One host, one bridge: when several sessions claim a host, none is believed.
    let claims: Vec<Vec<String>> = seen
        .iter()
        .map(|b| {
            seen.iter()
                .filter(|o| o.host == b.host)
                .map(|o| o.zid.clone())
                .collect()
        })
        .collect();
    for (b, zids) in seen.iter_mut().zip(claims) {
        if zids.len() > 1 {
            b.doubt = Some(format!(
                "{} Zenoh sessions answer as the bridge of host `{}` ({}); at most one is torqueloop's",
                zids.len(),
                b.host,
                zids.join(", ")
            ));
        }
    }
    seen
}

/// The bridge believed for `host`, or why there is none.
fn owner<'a>(seen: &'a [BridgeSeen], host: &str, endpoint: &str) -> Result<&'a BridgeSeen, String> {
    match seen.iter().find(|b| b.host == host) {
        None => Err(format!(
            "no bridge of host `{host}` answers through {endpoint} (is the host name right? `torqueloop fleet` lists the hosts)"
        )),
        Some(b) => match &b.doubt {
            None => Ok(b),
            Some(doubt) => Err(format!("the bridge of host `{host}` is not believed: {doubt}")),
        },
    }
}

/// Live lines sorted into those announced by their host's bridge and the rest, with why.
#[derive(Debug, Default)]
pub struct LiveLines {
    /// Sent by the believed bridge of their host, for an instance it announces.
    pub verified: Vec<Value>,
    /// Everything else: `{"key", "from", "why", "line"}`.
    pub unverified: Vec<Value>,
}

/// Why a live line on `key` from session `from` is not believed (`None`: it is).
fn doubt_live(
    key: &str,
    from: &str,
    line: &Value,
    seen: &[BridgeSeen],
    endpoint: &str,
) -> Option<String> {
    let Some((h, i, "live")) = keys::parse(key).filter(|(h, i, _)| concrete(h) && concrete(i))
    else {
        return Some(format!(
            "it came on `{key}`, not on one instance's live key"
        ));
    };
    let b = match owner(seen, h, endpoint) {
        Ok(b) => b,
        Err(e) => return Some(e),
    };
    if b.zid != from {
        Some(format!(
            "sent by Zenoh session `{from}`, not by the bridge of host `{h}` (`{}`)",
            b.zid
        ))
    } else if line["host"].as_str() != Some(h) || line["instance"].as_str() != Some(i) {
        Some(format!(
            "its line names {}/{} on the key of {h}/{i}",
            line["host"], line["instance"]
        ))
    } else if !b.info["instances"]
        .as_array()
        .is_some_and(|l| l.contains(&Value::from(i)))
    {
        Some(format!(
            "the bridge of host `{h}` does not announce instance `{i}`"
        ))
    } else {
        None
    }
}

/// Sorts live-line answers by provenance against the bridges seen.
pub fn sort_live(answers: Vec<Answer>, seen: &[BridgeSeen], endpoint: &str) -> LiveLines {
    let mut out = LiveLines::default();
    for a in answers {
        let Ok(line) = a.body else { continue };
        let from = a.from.unwrap_or_default();
        match doubt_live(&a.key, &from, &line, seen, endpoint) {
            None => out.verified.push(line),
            Some(why) => out.unverified.push(serde_json::json!({
                "key": a.key, "from": from, "why": why, "line": line,
            })),
        }
    }
    let by_name = |v: &Value| {
        (
            v["host"].as_str().map(str::to_owned),
            v["instance"].as_str().map(str::to_owned),
        )
    };
    out.verified.sort_by_key(by_name);
    out.unverified
        .sort_by(|a, b| a["key"].as_str().cmp(&b["key"].as_str()));
    out
}

/// The bridges that answer through `session`, each believed or not (see [`bridges_seen`]).
pub fn bridges(
    session: &zenoh::Session,
    timeout: Duration,
    logged_in: bool,
) -> anyhow::Result<Vec<BridgeSeen>> {
    Ok(bridges_seen(
        get_all(session, &keys::bridge("*"), None, timeout)?,
        logged_in,
    ))
}

/// What answers through the connection: the bridges, and the live lines of `host`/`instance`
/// (`*` for all), each sorted by provenance. The live lines are asked first, so an instance
/// that starts between the two questions is already in its bridge's list.
pub fn survey(
    session: &zenoh::Session,
    conn: &Connection,
    host: &str,
    instance: &str,
    timeout: Duration,
) -> anyhow::Result<(Vec<BridgeSeen>, LiveLines)> {
    let live = get_all(session, &keys::live(host, instance), None, timeout)?;
    let seen = bridges(session, timeout, conn.user.is_some())?;
    let lines = sort_live(live, &seen, &conn.endpoint);
    Ok((seen, lines))
}

fn fmt_f(v: &Value, digits: usize) -> String {
    v.as_f64()
        .map_or("—".to_owned(), |x| format!("{x:.digits$}"))
}

/// One live line as text.
pub fn live_text(v: &Value) -> String {
    format!(
        "{:<12} {:<20} {:<9} {:<11} ‖q̄‖ {:>9} rad  misses {:>3}/s (seen {:>5})  rtt p99 {:>8} µs  seq {}",
        v["host"].as_str().unwrap_or("?"),
        v["instance"].as_str().unwrap_or("?"),
        v["mode"].as_str().unwrap_or("?"),
        v["variant"].as_str().unwrap_or("?"),
        fmt_f(&v["tracking_error_rad"], 5),
        v["misses_last_s"],
        v["misses"],
        fmt_f(&v["round_trip_p99_us"], 1),
        v["seq"],
    )
}

/// One bridge as text.
pub fn bridge_text(seen: &BridgeSeen) -> String {
    let b = &seen.info;
    let mode = if b["remote_control"] == true {
        "remote control"
    } else {
        "read-only"
    };
    let auth = if b["authentication"] == true {
        ", sessions authenticated"
    } else {
        ""
    };
    let doubt = seen
        .doubt
        .as_ref()
        .map_or(String::new(), |d| format!(" — NOT BELIEVED: {d}"));
    format!(
        "bridge {} (zenoh {}): {mode}{auth}; {} instance(s); {} records in, {} lost, {} puts{doubt}",
        seen.host,
        seen.zid,
        b["instances"].as_array().map_or(0, Vec::len),
        b["stats"]["records_in"],
        b["stats"]["records_lost"],
        b["stats"]["puts"],
    )
}

/// A bridge's description with what the client made of it (`zid_seen`, `doubt`).
fn bridge_json(seen: &BridgeSeen) -> Value {
    let mut v = seen.info.clone();
    if let Some(o) = v.as_object_mut() {
        o.insert("zid_seen".into(), seen.zid.clone().into());
        o.insert("doubt".into(), seen.doubt.clone().into());
    }
    v
}

/// `fleet`: the instances and their live lines, and the bridges that serve them.
pub fn fleet(conn: &Connection, json: bool, timeout: Duration) -> anyhow::Result<ExitCode> {
    let session = conn.open()?;
    let (seen, lines) = survey(&session, conn, "*", "*", timeout)?;
    if json {
        let bridges: Vec<Value> = seen.iter().map(bridge_json).collect();
        println!(
            "{}",
            serde_json::json!({ "instances": lines.verified, "bridges": bridges, "unverified": lines.unverified })
        );
    } else {
        if lines.verified.is_empty() {
            println!("no torqueloop instance answers through {}", conn.endpoint);
        }
        for v in &lines.verified {
            println!("{}", live_text(v));
        }
        for b in &seen {
            println!("{}", bridge_text(b));
        }
        for u in &lines.unverified {
            println!(
                "NOT VERIFIED {} from zenoh session {}: {}",
                u["key"].as_str().unwrap_or("?"),
                u["from"].as_str().unwrap_or("?"),
                u["why"].as_str().unwrap_or("?")
            );
        }
    }
    if !lines.unverified.is_empty() || seen.iter().any(|b| b.doubt.is_some()) {
        eprintln!("torqueloop: warning: answers that no believed bridge sent were set apart (docs/fleet.md, \"Who answers\")");
    }
    let _ = session.close().wait();
    Ok(ExitCode::SUCCESS)
}

/// One event as text.
pub fn event_text(host: &str, instance: &str, e: &Value) -> String {
    let kind = e["kind"].as_str().and_then(NoticeKind::from_name);
    let what = match (kind, e["accepted"].as_bool()) {
        (Some(NoticeKind::Swap), Some(true)) => format!(
            "swap of source {} to {}, effective at seq {} (requested at {})",
            e["to_source"],
            e["variant"].as_str().unwrap_or("?"),
            e["effective_seq"],
            e["requested_seq"]
        ),
        (Some(NoticeKind::Swap), _) => format!(
            "swap of source {} to {} refused: {}",
            e["to_source"],
            e["variant"].as_str().unwrap_or("?"),
            e["message"].as_str().unwrap_or("")
        ),
        (Some(NoticeKind::Handover), Some(true)) => format!(
            "handover {} → {}, effective at seq {}",
            e["from_source"], e["to_source"], e["effective_seq"]
        ),
        (Some(NoticeKind::Handover), _) => format!(
            "handover {} → {} refused: {}",
            e["from_source"],
            e["to_source"],
            e["message"].as_str().unwrap_or("")
        ),
        (Some(NoticeKind::Fallback), _) => format!(
            "fallback: source {} missed its deadline, source {} is active",
            e["from_source"], e["to_source"]
        ),
        (None, _) => format!("an event of kind {} (unknown to this build)", e["kind"]),
    };
    let past = if e["past"].as_bool() == Some(true) {
        " (before the bridge started)"
    } else {
        ""
    };
    format!("{host}/{instance} event: {what}{past}")
}

/// `watch`: one line per second (and one per event) of one instance, `count` lines at most.
pub fn watch(
    conn: &Connection,
    host: &str,
    instance: &str,
    json: bool,
    count: Option<u64>,
) -> anyhow::Result<ExitCode> {
    keys::check_chunk("instance", instance).map_err(anyhow::Error::msg)?;
    let session = conn.open()?;
    let live = session
        .declare_subscriber(keys::live(host, instance))
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot subscribe: {}", zenoh_error(e)))?;
    let events = session
        .declare_subscriber(keys::events(host, instance))
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot subscribe: {}", zenoh_error(e)))?;
    let shutdown = torqueloop_rt::Shutdown::install()?;
    let mut printed = 0u64;
    let mut quiet_since = Instant::now();
    // A sample counts only on one instance's own concrete key: a peer's put on a wildcard
    // (`torqueloop/*/x/live`) reaches this subscriber past any bridge's access control.
    let mut set_apart = 0u64;
    let mut plain = |key: &str, leaf: &str| {
        let ok = keys::parse(key).is_some_and(|(h, i, l)| {
            concrete(h) && (host == "*" || h == host) && i == instance && l == leaf
        });
        if !ok {
            set_apart += 1;
            if set_apart == 1 {
                eprintln!("torqueloop: warning: a sample on `{key}` is not on one instance's own key: set apart (docs/fleet.md, \"Who answers\")");
            }
        }
        ok
    };
    while count.is_none_or(|n| printed < n) && !shutdown.requested() {
        while let Ok(Some(s)) = events.try_recv() {
            if !plain(s.key_expr().as_str(), "events") {
                continue;
            }
            let text = s.payload().try_to_string().unwrap_or_default().into_owned();
            let Ok(e) = serde_json::from_str::<Value>(&text) else {
                continue;
            };
            if json {
                println!(
                    "{}",
                    serde_json::json!({ "event": e, "key": s.key_expr().as_str() })
                );
            } else {
                let (h, i) =
                    keys::parse(s.key_expr().as_str()).map_or(("?", "?"), |(h, i, _)| (h, i));
                println!("{}", event_text(h, i, &e));
            }
        }
        match live.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(s)) if !plain(s.key_expr().as_str(), "live") => {}
            Ok(Some(s)) => {
                let text = s.payload().try_to_string().unwrap_or_default().into_owned();
                let Ok(v) = serde_json::from_str::<Value>(&text) else {
                    continue;
                };
                if json {
                    println!("{v}");
                } else if v["up"] == false {
                    println!(
                        "{}/{} is gone",
                        v["host"].as_str().unwrap_or("?"),
                        v["instance"].as_str().unwrap_or("?")
                    );
                } else {
                    println!("{}", live_text(&v));
                }
                printed += 1;
                quiet_since = Instant::now();
            }
            Ok(None) => {
                if quiet_since.elapsed() > Duration::from_secs(5) {
                    eprintln!("torqueloop: no live line of {host}/{instance} for 5 s (is its bridge up? `torqueloop fleet` lists what answers)");
                    quiet_since = Instant::now();
                }
            }
            Err(e) => bail!("the subscription ended: {e}"),
        }
    }
    let _ = session.close().wait();
    Ok(ExitCode::SUCCESS)
}

/// The host running `instance` and its believed bridge: `host` if given, else the one host
/// whose believed bridge announces it.
fn resolve_owner(
    session: &zenoh::Session,
    conn: &Connection,
    host: Option<&str>,
    instance: &str,
) -> anyhow::Result<BridgeSeen> {
    if let Some(h) = host {
        keys::check_chunk("host", h).map_err(anyhow::Error::msg)?;
    }
    let (seen, lines) = survey(
        session,
        conn,
        host.unwrap_or("*"),
        instance,
        Duration::from_secs(3),
    )?;
    let host = match host {
        Some(h) => h.to_owned(),
        None => {
            let mut hosts: Vec<String> = lines
                .verified
                .iter()
                .filter_map(|v| v["host"].as_str().map(str::to_owned))
                .collect();
            hosts.dedup();
            match hosts.len() {
                1 => hosts.remove(0),
                0 if !lines.unverified.is_empty() => bail!(
                    "instance `{instance}` is announced only by sessions that are not a believed bridge ({}); nothing was sent",
                    lines
                        .unverified
                        .iter()
                        .filter_map(|u| u["why"].as_str())
                        .collect::<Vec<_>>()
                        .join("; ")
                ),
                0 => bail!(
                    "no bridge reachable through {} serves instance `{instance}` (`torqueloop fleet --connect {}` lists what does)",
                    conn.endpoint, conn.endpoint
                ),
                _ => bail!(
                    "instance `{instance}` runs on several hosts ({}); pick one with --host",
                    hosts.join(", ")
                ),
            }
        }
    };
    owner(&seen, &host, &conn.endpoint)
        .cloned()
        .map_err(|e| anyhow::anyhow!("{e}; nothing was sent"))
}

/// Why the instance's bridge sent no answer to a control request.
fn why_no_reply(conn: &Connection, bridge: &BridgeSeen, instance: &str, leaf: &str) -> String {
    let host = &bridge.host;
    if bridge.info["remote_control"] != true {
        format!(
            "the bridge of host `{host}` is read-only: it was started without --allow-remote-control, so it serves no {leaf}"
        )
    } else {
        format!(
            "the bridge of host `{host}` did not let this session ({}) {leaf} instance `{instance}`: its access control lets only its --control-user users query torqueloop/{host}/{instance}/{leaf}",
            conn.who()
        )
    }
}

/// Sends one control request and returns the answer's fields. Only an answer from the
/// instance's believed bridge counts (its Zenoh session, on the request's own key); any other
/// is ignored, and named when nothing else came.
fn control(
    conn: &Connection,
    host: Option<&str>,
    instance: &str,
    leaf: &str,
    payload: String,
    wait: Duration,
) -> anyhow::Result<Answered> {
    keys::check_chunk("instance", instance).map_err(anyhow::Error::msg)?;
    let session = conn.open()?;
    let outcome = (|| {
        let bridge = resolve_owner(&session, conn, host, instance)?;
        let key = keys::instance_key(&bridge.host, instance, leaf);
        let mut ignored = Vec::new();
        let mut answer = None;
        for a in get_all(&session, &key, Some(payload), wait)? {
            // An error reply carries no key; a sample must come on the request's own key.
            let on_key = a.key == key || (a.key.is_empty() && a.body.is_err());
            if a.from.as_deref() != Some(bridge.zid.as_str()) || !on_key {
                ignored.push(a.from.unwrap_or_else(|| "?".into()));
            } else if answer.is_none() {
                answer = Some(a.body);
            }
        }
        match answer {
            Some(Ok(v)) => serde_json::from_value::<Answered>(v)
                .map_err(|e| anyhow::anyhow!("the bridge's answer is not one: {e}")),
            Some(Err(error)) => Err(anyhow::Error::msg(error)),
            None => {
                let mut why = why_no_reply(conn, &bridge, instance, leaf);
                if !ignored.is_empty() {
                    why.push_str(&format!(
                        "; {} answer(s) from other Zenoh sessions ({}) were ignored: only the bridge of host `{}` (session `{}`) answers for its instances",
                        ignored.len(),
                        ignored.join(", "),
                        bridge.host,
                        bridge.zid
                    ));
                }
                Err(anyhow::Error::msg(why))
            }
        }
    })();
    let _ = session.close().wait();
    outcome
}

/// `switch --connect`: the remote swap; prints and exits as the local `torqueloop switch`.
pub fn switch(
    conn: &Connection,
    host: Option<&str>,
    instance: &str,
    q: &SwitchQuery,
    json: bool,
) -> anyhow::Result<ExitCode> {
    // Checked here as the local command checks it, before anything travels.
    let (variant, _) = crate::control::switch_request(q)?;
    let wait = Duration::from_secs_f64(q.timeout_s) + Duration::from_secs(5);
    let payload = serde_json::to_string(q).context("switch request")?;
    let answered = control(conn, host, instance, "switch", payload, wait)?;
    let answer = switch_answer(variant.id(), variant.title(), &answered.to_switch());
    answer.print(json);
    Ok(ExitCode::from(answer.exit_code()))
}

/// `handover --connect`: the remote handover; prints and exits as the local `torqueloop
/// handover`. `period_s`: the loop period of the client's configuration (how long the window
/// may take).
pub fn handover(
    conn: &Connection,
    host: Option<&str>,
    instance: &str,
    q: &HandoverQuery,
    period_s: f64,
    max_window_cycles: u32,
    json: bool,
) -> anyhow::Result<ExitCode> {
    crate::control::handover_request(q, [0; 16])?;
    let window = q.window_cycles.min(max_window_cycles);
    let wait = Duration::from_secs_f64(q.timeout_s + f64::from(window) * period_s)
        + Duration::from_secs(5);
    let payload = serde_json::to_string(q).context("handover request")?;
    let answered = control(conn, host, instance, "handover", payload, wait)?;
    let answer = handover_answer(q.to_source, &answered.to_handover());
    answer.print(json);
    Ok(ExitCode::from(answer.exit_code()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn answer(key: &str, body: Value, from: &str) -> Answer {
        Answer {
            key: key.into(),
            body: Ok(body),
            from: Some(from.into()),
        }
    }

    fn bridge(host: &str, zid: &str, instances: &[&str]) -> Answer {
        answer(
            &keys::bridge(host),
            json!({"host": host, "zid": zid, "instances": instances, "authentication": false}),
            zid,
        )
    }

    /// Why the first bridge seen is doubted (panics if it is believed).
    fn doubt(seen: &[BridgeSeen]) -> &str {
        seen[0].doubt.as_deref().expect("doubted")
    }

    fn line(host: &str, instance: &str) -> Value {
        json!({"host": host, "instance": instance, "up": true})
    }

    #[test]
    fn a_bridge_is_believed_only_on_its_own_key_in_its_own_name_and_alone() {
        let seen = bridges_seen(vec![bridge("rig1", "aa", &["x"])], false);
        assert_eq!(seen[0].doubt, None);
        // Logged in, a bridge that authenticates nobody and logs in nowhere is doubted.
        let seen = bridges_seen(vec![bridge("rig1", "aa", &["x"])], true);
        assert!(doubt(&seen).contains("authenticates"));
        // Claiming another session's id.
        let forged = answer(
            &keys::bridge("rig1"),
            json!({"host": "rig1", "zid": "aa", "instances": ["x"]}),
            "bb",
        );
        let seen = bridges_seen(vec![forged], false);
        assert!(doubt(&seen).contains("session `bb` sent it"));
        // Two sessions for one host: neither is believed.
        let seen = bridges_seen(
            vec![bridge("rig1", "aa", &["x"]), bridge("rig1", "cc", &["x"])],
            false,
        );
        assert!(seen
            .iter()
            .all(|b| b.doubt.as_deref().unwrap().contains("2 Zenoh sessions")));
        // A wildcard key.
        let wild = answer(
            "torqueloop/*/bridge",
            json!({"host": "*", "zid": "dd", "instances": []}),
            "dd",
        );
        let seen = bridges_seen(vec![wild], false);
        assert!(doubt(&seen).contains("not on one host's key"));
    }

    #[test]
    fn a_live_line_is_verified_only_from_the_bridge_that_announces_its_instance() {
        let seen = bridges_seen(vec![bridge("rig1", "aa", &["x"])], false);
        let lines = sort_live(
            vec![
                answer(&keys::live("rig1", "x"), line("rig1", "x"), "aa"),
                answer(&keys::live("rig1", "x"), line("rig1", "x"), "ee"),
                answer(&keys::live("rig1", "ghost"), line("rig1", "ghost"), "aa"),
                answer(&keys::live("rig9", "y"), line("rig9", "y"), "ee"),
                answer(&keys::live("rig1", "x"), line("rig1", "other"), "aa"),
                answer("torqueloop/*/x/live", line("rig1", "x"), "ee"),
            ],
            &seen,
            "tcp/127.0.0.1:7447",
        );
        assert_eq!(lines.verified, vec![line("rig1", "x")]);
        let why: Vec<&str> = lines
            .unverified
            .iter()
            .map(|u| u["why"].as_str().unwrap())
            .collect();
        assert_eq!(why.len(), 5, "{why:?}");
        for expected in [
            "not by the bridge of host `rig1` (`aa`)",
            "does not announce instance `ghost`",
            "no bridge of host `rig9`",
            "names \"rig1\"/\"other\"",
            "not on one instance's live key",
        ] {
            assert!(
                why.iter().any(|w| w.contains(expected)),
                "{expected}: {why:?}"
            );
        }
    }
}
