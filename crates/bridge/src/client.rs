//! The command line over Zenoh: `fleet`, `watch`, and the remote `switch` and `handover`
//! (`torqueloop fleet …` and `torqueloop switch --connect …` run these through the
//! `torqueloop-bridge` binary). A client session is a Zenoh client connected to one endpoint
//! (a bridge, or a router the bridges connect to), no scouting.

use crate::control::{Answered, Failed, HandoverQuery, SwitchQuery};
use crate::keys;
use crate::security;
use anyhow::{bail, Context};
use serde_json::Value;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use torqueloop_proto::request::{handover_answer, switch_answer};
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

/// Every reply to `key` within `timeout`, as (key, JSON) or the error payload's text.
fn get_all(
    session: &zenoh::Session,
    key: &str,
    payload: Option<String>,
    timeout: Duration,
) -> anyhow::Result<Vec<Result<(String, Value), String>>> {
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
        match reply.result() {
            Ok(sample) => {
                let text = sample
                    .payload()
                    .try_to_string()
                    .unwrap_or_default()
                    .into_owned();
                match serde_json::from_str(&text) {
                    Ok(v) => out.push(Ok((sample.key_expr().as_str().to_owned(), v))),
                    Err(e) => out.push(Err(format!("{}: not JSON: {e}", sample.key_expr()))),
                }
            }
            Err(err) => {
                let text = err
                    .payload()
                    .try_to_string()
                    .unwrap_or_default()
                    .into_owned();
                out.push(Err(
                    serde_json::from_str::<Failed>(&text).map_or(text, |f| f.error)
                ));
            }
        }
    }
    Ok(out)
}

/// The live lines of every instance the fleet serves, sorted by host and instance.
pub fn live_lines(
    session: &zenoh::Session,
    host: &str,
    instance: &str,
    timeout: Duration,
) -> anyhow::Result<Vec<Value>> {
    let key = keys::live(host, instance);
    let mut lines: Vec<Value> = get_all(session, &key, None, timeout)?
        .into_iter()
        .filter_map(Result::ok)
        .map(|(_, v)| v)
        .collect();
    lines.sort_by(|a, b| {
        (a["host"].as_str(), a["instance"].as_str())
            .cmp(&(b["host"].as_str(), b["instance"].as_str()))
    });
    Ok(lines)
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

/// The bridges that answer, by host: what each serves and enforces, and its counters.
pub fn bridges(session: &zenoh::Session, timeout: Duration) -> anyhow::Result<Vec<Value>> {
    let mut out: Vec<Value> = get_all(session, &keys::bridge("*"), None, timeout)?
        .into_iter()
        .filter_map(Result::ok)
        .map(|(_, v)| v)
        .collect();
    out.sort_by(|a, b| a["host"].as_str().cmp(&b["host"].as_str()));
    Ok(out)
}

/// One bridge as text.
pub fn bridge_text(b: &Value) -> String {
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
    format!(
        "bridge {}: {mode}{auth}; {} instance(s); {} records in, {} lost, {} puts",
        b["host"].as_str().unwrap_or("?"),
        b["instances"].as_array().map_or(0, Vec::len),
        b["stats"]["records_in"],
        b["stats"]["records_lost"],
        b["stats"]["puts"],
    )
}

/// `fleet`: the instances and their live lines, and the bridges that serve them.
pub fn fleet(conn: &Connection, json: bool, timeout: Duration) -> anyhow::Result<ExitCode> {
    let session = conn.open()?;
    let lines = live_lines(&session, "*", "*", timeout)?;
    let bridges = bridges(&session, timeout)?;
    if json {
        println!(
            "{}",
            serde_json::json!({ "instances": lines, "bridges": bridges })
        );
    } else {
        if lines.is_empty() {
            println!("no torqueloop instance answers through {}", conn.endpoint);
        }
        for v in &lines {
            println!("{}", live_text(v));
        }
        for b in &bridges {
            println!("{}", bridge_text(b));
        }
    }
    let _ = session.close().wait();
    Ok(ExitCode::SUCCESS)
}

/// One event as text.
pub fn event_text(host: &str, instance: &str, e: &Value) -> String {
    let what = match (e["kind"].as_str(), e["accepted"].as_bool()) {
        (Some("swap"), Some(true)) => format!(
            "swap of source {} to {}, effective at seq {} (requested at {})",
            e["to_source"],
            e["variant"].as_str().unwrap_or("?"),
            e["effective_seq"],
            e["requested_seq"]
        ),
        (Some("swap"), _) => format!(
            "swap of source {} to {} refused: {}",
            e["to_source"],
            e["variant"].as_str().unwrap_or("?"),
            e["message"].as_str().unwrap_or("")
        ),
        (Some("handover"), Some(true)) => format!(
            "handover {} → {}, effective at seq {}",
            e["from_source"], e["to_source"], e["effective_seq"]
        ),
        (Some("handover"), _) => format!(
            "handover {} → {} refused: {}",
            e["from_source"],
            e["to_source"],
            e["message"].as_str().unwrap_or("")
        ),
        _ => format!(
            "fallback: source {} missed its deadline, source {} is active",
            e["from_source"], e["to_source"]
        ),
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
    while count.is_none_or(|n| printed < n) && !shutdown.requested() {
        while let Ok(Some(s)) = events.try_recv() {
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

/// The host running `instance`: `host` if given, else the one host whose bridge serves it.
fn resolve_host(
    session: &zenoh::Session,
    conn: &Connection,
    host: Option<&str>,
    instance: &str,
) -> anyhow::Result<String> {
    if let Some(h) = host {
        keys::check_chunk("host", h).map_err(anyhow::Error::msg)?;
        return Ok(h.to_owned());
    }
    let lines = live_lines(session, "*", instance, Duration::from_secs(3))?;
    let mut hosts: Vec<String> = lines
        .iter()
        .filter_map(|v| v["host"].as_str().map(str::to_owned))
        .collect();
    hosts.dedup();
    match hosts.len() {
        1 => Ok(hosts.remove(0)),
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

/// Why a control request got no reply: asks the bridge what it is.
fn why_no_reply(
    session: &zenoh::Session,
    conn: &Connection,
    host: &str,
    instance: &str,
    leaf: &str,
) -> String {
    let info = get_all(session, &keys::bridge(host), None, Duration::from_secs(3))
        .ok()
        .and_then(|r| r.into_iter().find_map(Result::ok))
        .map(|(_, v)| v);
    match info {
        None => format!(
            "no bridge of host `{host}` answers through {} (is the host name right? `torqueloop fleet` lists the hosts)",
            conn.endpoint
        ),
        Some(v) if v["remote_control"] != true => format!(
            "the bridge of host `{host}` is read-only: it was started without --allow-remote-control, so it serves no {leaf}"
        ),
        Some(_) => format!(
            "the bridge of host `{host}` did not let this session ({}) {leaf} instance `{instance}`: its access control lets only its --control-user users query torqueloop/{host}/{instance}/{leaf}",
            conn.who()
        ),
    }
}

/// Sends one control request and returns the answer's fields.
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
    let host = resolve_host(&session, conn, host, instance)?;
    let key = keys::instance_key(&host, instance, leaf);
    let replies = get_all(&session, &key, Some(payload), wait)?;
    let outcome = match replies.into_iter().next() {
        Some(Ok((_, v))) => serde_json::from_value::<Answered>(v)
            .map_err(|e| anyhow::anyhow!("the bridge's answer is not one: {e}")),
        Some(Err(error)) => Err(anyhow::Error::msg(error)),
        None => Err(anyhow::Error::msg(why_no_reply(
            &session, conn, &host, instance, leaf,
        ))),
    };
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
