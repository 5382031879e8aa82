//! The Zenoh bridge (`torqueloop-bridge`, docs/fleet.md) with the real binaries, on loopback
//! only: every bridge listens on `tcp/127.0.0.1:<a free port>` with scouting off and serves
//! only this test's instances (`--instances t<pid>…*`), so tests never see each other or
//! another loop of the host. No assertion on wall-clock figures: deadlines are generous.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};
use torqueloop_system_tests::{
    binary, closed_loop_figures, json, read_json_file, temp_dir, wait_with_timeout, KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}br{tag}", std::process::id())
}

/// A port nobody listens on now (the OS's pick; the bridge takes it right after).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// A bridge process and how to reach it.
struct Bridge {
    child: Child,
    endpoint: String,
    log: PathBuf,
}

impl Bridge {
    /// Starts `torqueloop-bridge` on a fresh loopback port for the instances matching
    /// `pattern`, host name `host`, with `extra` arguments.
    fn start(dir: &Path, tag: &str, pattern: &str, host: &str, extra: &[&str]) -> Self {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let log = dir.join(format!("bridge-{tag}.log"));
        let child = binary("torqueloop-bridge")
            .args([
                "--listen",
                &endpoint,
                "--host",
                host,
                "--instances",
                pattern,
            ])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log file"))
            .spawn()
            .expect("the bridge starts");
        Self {
            child,
            endpoint,
            log,
        }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Bridge {
    /// A bridge lives as long as its test needs it.
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `torqueloop <args>` (through the CLI, which runs the bridge binary for the remote commands).
fn torqueloop(args: &[&str]) -> Output {
    binary("torqueloop")
        .args(args)
        .output()
        .expect("torqueloop starts")
}

/// `torqueloop fleet --connect … --json` with `login`, its instances by name (none if it
/// could not answer).
fn fleet(endpoint: &str, login: &[&str]) -> Vec<Value> {
    let mut args = vec!["fleet", "--connect", endpoint, "--json"];
    args.extend(login);
    let out = torqueloop(&args);
    if !out.status.success() {
        return Vec::new();
    }
    json(&out)["instances"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

/// `torqueloop watch --connect endpoint <args> --json` (which must succeed): its live lines.
fn watch_live(endpoint: &str, args: &[&str]) -> Vec<Value> {
    let out = torqueloop(&[&["watch", "--connect", endpoint][..], args, &["--json"]].concat());
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v.get("event").is_none())
        .collect()
}

/// Polls `fleet` until `ready` holds of the instances it lists; panics with `context()` after
/// `limit`.
fn wait_for_fleet(
    endpoint: &str,
    login: &[&str],
    limit: Duration,
    ready: impl Fn(&[Value]) -> bool,
    context: impl Fn() -> String,
) -> Vec<Value> {
    let until = Instant::now() + limit;
    loop {
        let lines = fleet(endpoint, login);
        if ready(&lines) {
            return lines;
        }
        if Instant::now() > until {
            panic!(
                "fleet through {endpoint} never got there; last answer: {lines:?}\n{}",
                context()
            );
        }
        std::thread::sleep(Duration::from_millis(300));
    }
}

fn live<'a>(lines: &'a [Value], inst: &str) -> Option<&'a Value> {
    lines.iter().find(|l| l["instance"] == inst)
}

/// A live line with figures from a second of cycles, commands applied in it.
fn has_figures(lines: &[Value], inst: &str) -> bool {
    live(lines, inst).is_some_and(|l| {
        l["up"] == true
            && l["cycles_last_s"].as_u64() >= Some(100)
            && l["round_trip_p99_us"].is_number()
    })
}

/// `torqueloop run` on `inst` in the background (its report on stdout).
fn launch(inst: &str, args: &[&str]) -> Child {
    binary("torqueloop")
        .args(["run", "--quiet", "--json", "--set"])
        .arg(format!("ipc.instance={inst}"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the launcher starts")
}

/// Stops a launcher with SIGINT (a clean stop) and returns its report.
fn stop(mut launcher: Child) -> Value {
    torqueloop_rt::signal_process(launcher.id(), true).expect("SIGINT");
    finish(&mut launcher)
}

/// Waits for a launcher to end by itself and returns its report.
fn finish(launcher: &mut Child) -> Value {
    let status = wait_with_timeout(launcher, Duration::from_secs(60));
    let mut stdout = Vec::new();
    let mut stderr = Vec::new();
    use std::io::Read as _;
    let _ = launcher.stdout.take().unwrap().read_to_end(&mut stdout);
    let _ = launcher.stderr.take().unwrap().read_to_end(&mut stderr);
    assert!(
        status.success(),
        "the run failed: {}",
        String::from_utf8_lossy(&stderr)
    );
    serde_json::from_slice(&stdout).unwrap_or_else(|e| {
        panic!(
            "the run's report is not JSON ({e}): {}",
            String::from_utf8_lossy(&stdout)
        )
    })
}

/// The text with every run of digits replaced by `#`: the shape of an answer whose numbers
/// (seqs, latencies, bumps) differ from run to run.
fn shape(text: &str) -> String {
    let mut out = String::new();
    let mut in_digits = false;
    for c in text.chars() {
        if c.is_ascii_digit() {
            if !in_digits {
                out.push('#');
            }
            in_digits = true;
        } else {
            in_digits = false;
            out.push(c);
        }
    }
    out
}

/// Each key of a JSON object with the kind of its value (null, bool, number, string, array).
fn structure(v: &Value) -> Vec<(String, &'static str)> {
    v.as_object()
        .expect("a JSON object")
        .iter()
        .map(|(k, v)| {
            let kind = match v {
                Value::Null => "null",
                Value::Bool(_) => "bool",
                Value::Number(_) => "number",
                Value::String(_) => "string",
                Value::Array(_) => "array",
                Value::Object(_) => "object",
            };
            (k.clone(), kind)
        })
        .collect()
}

fn text(out: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn fleet_over_zenoh_lists_two_instances_with_live_figures_and_forgets_one_that_stops() {
    let dir = temp_dir("bridge-fleet");
    let (a, b) = (instance("fleeta"), instance("fleetb"));
    let bridge = Bridge::start(&dir, "fleet", &instance("fleet*"), "rig-a", &[]);
    let run_a = launch(&a, &["--duration", "0", "--no-supervisor"]);
    let run_b = launch(&b, &["--duration", "0", "--no-supervisor"]);
    let _reaper = KillOnDrop(vec![bridge.child.id(), run_a.id(), run_b.id()]);

    let lines = wait_for_fleet(
        &bridge.endpoint,
        &[],
        Duration::from_secs(60),
        |l| has_figures(l, &a) && has_figures(l, &b),
        || bridge.log(),
    );
    for inst in [&a, &b] {
        let l = live(&lines, inst).unwrap();
        assert_eq!(l["host"], "rig-a", "{l}");
        assert_eq!(l["mode"], "realtime", "{l}");
        assert_eq!(l["variant"], "spd", "{l}");
        assert!(
            l["tracking_error_rad"].as_f64().is_some_and(f64::is_finite),
            "{l}"
        );
        assert!(l["misses"].is_u64() && l["misses_last_s"].is_u64(), "{l}");
        assert!(l["seq"].as_u64() > Some(0), "{l}");
        // Realtime: the round trip of the applied commands of the last second.
        assert!(
            l["round_trip_p99_us"].as_f64().is_some_and(|x| x > 0.0),
            "{l}"
        );
    }
    // The text form lists both, one line each.
    let out = torqueloop(&["fleet", "--connect", &bridge.endpoint]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains(&a) && stdout.contains(&b), "{stdout}");
    // `watch` follows one: a live line per second, here two, then it stops.
    let watched = watch_live(&bridge.endpoint, &["--instance", &a, "--count", "2"]);
    assert_eq!(watched.len(), 2, "{watched:?}");
    assert!(
        watched.iter().all(|v| v["instance"] == a.as_str()),
        "{watched:?}"
    );

    // An instance that stops disappears from the fleet; the other goes on.
    let report_a = stop(run_a);
    assert!(report_a["cycles"].as_u64() > Some(0));
    wait_for_fleet(
        &bridge.endpoint,
        &[],
        Duration::from_secs(30),
        |l| live(l, &a).is_none() && has_figures(l, &b),
        || bridge.log(),
    );
    stop(run_b);
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_remote_switch_answers_as_the_local_one_and_an_unauthenticated_or_disallowed_one_is_refused() {
    let dir = temp_dir("bridge-switch");
    let inst = instance("sw");
    let auth = dir.join("users");
    std::fs::write(&auth, "op:secret\nviewer:look\n").unwrap();
    let auth_arg = auth.display().to_string();
    let bridge = Bridge::start(
        &dir,
        "switch",
        &inst,
        "rig-s",
        &[
            "--allow-remote-control",
            "--auth-file",
            &auth_arg,
            "--control-user",
            "op",
        ],
    );
    let run = launch(&inst, &["--duration", "0", "--no-supervisor"]);
    let _reaper = KillOnDrop(vec![bridge.child.id(), run.id()]);
    let viewer = ["--user", "viewer", "--password", "look"];
    let op = ["--user", "op", "--password", "secret"];
    wait_for_fleet(
        &bridge.endpoint,
        &viewer,
        Duration::from_secs(60),
        |l| has_figures(l, &inst),
        || bridge.log(),
    );
    let remote = |extra: &[&str], login: &[&str]| {
        let mut args = vec!["switch", "--connect", &bridge.endpoint, "--instance", &inst];
        args.extend(extra);
        args.extend(login);
        torqueloop(&args)
    };
    let local = |extra: &[&str]| {
        let mut args = vec!["switch", "--instance", &inst];
        args.extend(extra);
        torqueloop(&args)
    };

    // Carried out: the same JSON object (keys and kinds of value), exit 0, both times.
    let l = local(&["--variant", "spdhc", "--json"]);
    let r = remote(&["--variant", "spd", "--json"], &op);
    assert_eq!(l.status.code(), Some(0), "{:?}", text(&l));
    assert_eq!(r.status.code(), Some(0), "{:?}\n{}", text(&r), bridge.log());
    let (lj, rj) = (json(&l), json(&r));
    assert_eq!(structure(&lj), structure(&rj), "{lj}\n{rj}");
    assert_eq!(
        (lj["accepted"].clone(), rj["accepted"].clone()),
        (true.into(), true.into())
    );
    // And the same sentence, numbers aside.
    let l = local(&["--variant", "spdhc"]);
    let r = remote(&["--variant", "spdhc"], &op);
    assert_eq!((l.status.code(), r.status.code()), (Some(0), Some(0)));
    assert_eq!(shape(&text(&l).0), shape(&text(&r).0));
    assert!(text(&r).0.contains("took effect at seq"), "{:?}", text(&r));

    // Refused by the controller (a blend past its limit): the very same words and exit 3.
    let bad = ["--variant", "spd", "--blend-cycles", "4294967295"];
    let l = local(&bad);
    let r = remote(&bad, &op);
    assert_eq!((l.status.code(), r.status.code()), (Some(3), Some(3)));
    assert_eq!(text(&l), text(&r));
    assert!(
        text(&r).1.contains("limit of 100000 cycles"),
        "{:?}",
        text(&r)
    );
    let l = local(&[&bad[..], &["--json"]].concat());
    let r = remote(&[&bad[..], &["--json"]].concat(), &op);
    assert_eq!(
        l.stdout, r.stdout,
        "the refusal's JSON is the same byte for byte"
    );

    // The law is spdhc now. No login: refused before anything is read, saying why.
    let r = remote(&["--variant", "spd"], &[]);
    assert_eq!(r.status.code(), Some(2));
    assert!(text(&r).1.contains("requires a login"), "{:?}", text(&r));
    // A wrong password: refused likewise.
    let r = remote(
        &["--variant", "spd"],
        &["--user", "op", "--password", "guess"],
    );
    assert_eq!(r.status.code(), Some(2));
    assert!(
        text(&r).1.contains("refused the login of `op`"),
        "{:?}",
        text(&r)
    );
    // Logged in, but not a control user: Zenoh's access control stops the query at the
    // bridge; the client says who it was and what the bridge admits.
    let r = remote(&["--variant", "spd"], &viewer);
    assert_eq!(r.status.code(), Some(2));
    let why = text(&r).1;
    assert!(
        why.contains("authenticated as `viewer`") && why.contains("--control-user"),
        "{why}"
    );
    // Untouched: the live line still says spdhc, and the run lists exactly the swaps above.
    std::thread::sleep(Duration::from_millis(1500));
    let lines = fleet(&bridge.endpoint, &viewer);
    assert_eq!(
        live(&lines, &inst).map(|l| l["variant"].clone()),
        Some("spdhc".into())
    );
    let report = stop(run);
    let swaps = report["swaps"].as_array().cloned().unwrap_or_default();
    let carried: Vec<&str> = swaps
        .iter()
        .filter(|s| s["refused"].is_null())
        .filter_map(|s| s["variant"].as_str())
        .collect();
    assert_eq!(carried, ["spdhc", "spd", "spdhc", "spdhc"], "{swaps:?}");
    let refused = swaps.iter().filter(|s| !s["refused"].is_null()).count();
    assert_eq!(
        refused, 4,
        "two blends past the limit, local and remote, text and JSON: {swaps:?}"
    );
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Waits until the bridge's log says it serves `inst`.
fn wait_serving(bridge: &Bridge, inst: &str, limit: Duration) {
    let until = Instant::now() + limit;
    let line = format!("serving instance {inst}");
    while !bridge.log().contains(&line) {
        assert!(
            Instant::now() < until,
            "the bridge never served {inst}:\n{}",
            bridge.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_bridge_killed_and_restarted_mid_run_leaves_the_lockstep_loop_exact() {
    let dir = temp_dir("bridge-kill");
    let inst = instance("kill");
    let out = dir.join("run");
    let out_arg = out.display().to_string();
    // 400,000 cycles: several seconds of lockstep here, time for a kill and a restart.
    let duration_s = 1000.0;
    let cycles = 400_000u64;
    let mut first = Bridge::start(&dir, "first", &inst, "rig-k", &["--rate", "1000"]);
    let mut run = launch(
        &inst,
        &[
            "--mode",
            "lockstep",
            "--duration",
            &duration_s.to_string(),
            "--out",
            &out_arg,
        ],
    );
    let mut reaper = KillOnDrop(vec![first.child.id(), run.id()]);
    wait_serving(&first, &inst, Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(200));
    first.child.kill().expect("SIGKILL to the bridge");
    let _ = first.child.wait();
    let mut second = Bridge::start(&dir, "second", &inst, "rig-k", &["--rate", "1000"]);
    reaper.0.push(second.child.id());
    wait_serving(&second, &inst, Duration::from_secs(60));
    let report = finish(&mut run);
    // The second bridge took records of the run while it went on.
    let answer = torqueloop(&["fleet", "--connect", &second.endpoint, "--json"]);
    let bridges = json(&answer)["bridges"].clone();
    let records_in = bridges[0]["stats"]["records_in"].as_u64().unwrap_or(0);
    assert!(
        records_in > 0,
        "the run ended before the restarted bridge took a record (make it longer): {bridges}\n{}",
        second.log()
    );
    let _ = second.child.kill();
    let _ = second.child.wait();

    // The loop ran on through both: every cycle answered and applied, nothing refused, held,
    // dropped or lost, the cycle count exact in every file.
    assert_eq!(report["cycles"], cycles, "{report}");
    for key in [
        "deadline_misses",
        "rejected_commands",
        "held_cycles",
        "safe_torque_cycles",
        "records_dropped",
        "overruns",
    ] {
        assert_eq!(report[key], 0, "{key}: {report}");
    }
    let plant = read_json_file(&out.join("plant.json"));
    assert_eq!(plant["cycles"], cycles, "{plant}");
    let csv = std::fs::read(out.join("trajectory.csv")).unwrap();
    let rows = csv.iter().filter(|&&b| b == b'\n').count() as u64 - 1;
    assert_eq!(rows, cycles, "trajectory.csv has a row per cycle");
    // And bit for bit what the offline simulation computes.
    let cfg =
        torqueloop_config::Config::builtin(&[format!("loop.duration_s={duration_s:?}")]).unwrap();
    assert_eq!(cfg.cycles(), cycles);
    let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
    assert_eq!(closed_loop_figures(&report), closed_loop_figures(&sim));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A rogue Zenoh peer in PyPI `eclipse-zenoh` (tests/requirements.txt), nobody's code but
/// Zenoh's: one session (`rogue`: a client, or a router with a listener) that declares
/// queryables answering with what the plan says and puts what it says every 100 ms, and
/// optionally a second session (`observer`) that records every sample it receives. Prints
/// `ready <zid>` once its sessions are open and, after `seconds`, one JSON line:
/// `{"zid", "seen": [{"key", "payload"}], "refused": [why a put was refused]}`.
const ROGUE_PY: &str = r#"
import json, os, sys, threading, time
import zenoh

def session(spec):
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(spec.get("mode", "client")))
    for k in ("connect", "listen"):
        if spec.get(k):
            c.insert_json5(k + "/endpoints", json.dumps([spec[k]]))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    # No shared-memory segments: the test leaves nothing in /dev/shm.
    c.insert_json5("transport/shared_memory/enabled", "false")
    if spec.get("user"):
        c.insert_json5("transport/auth/usrpwd/user", json.dumps(spec["user"]))
        c.insert_json5("transport/auth/usrpwd/password", json.dumps(spec["password"]))
    if spec.get("dictionary"):
        c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(spec["dictionary"]))
    if spec.get("acl"):
        c.insert_json5("access_control", json.dumps(spec["acl"]))
    if spec.get("id"):
        c.insert_json5("id", json.dumps(spec["id"]))
    return zenoh.open(c)

plan = json.loads(sys.argv[1])
rogue = session(plan["rogue"])
keep = []
for a in plan.get("answer", []):
    def handler(q, a=a):
        try:
            q.reply(a["reply_key"], json.dumps(a["payload"]))
        except Exception:
            pass
    keep.append(rogue.declare_queryable(a["key"], handler))
seen, refused = [], []
lock = threading.Lock()
if plan.get("observer"):
    observer = session(plan["observer"])
    for k in plan.get("observe", []):
        def record(s):
            with lock:
                seen.append({"key": str(s.key_expr), "payload": s.payload.to_string()})
        keep.append(observer.declare_subscriber(k, record))
print("ready", str(rogue.info.zid()), flush=True)
end = time.time() + plan.get("seconds", 5)
while time.time() < end:
    for p in plan.get("put", []):
        try:
            rogue.put(p["key"], json.dumps(p["payload"]))
        except Exception as e:
            refused.append(p["key"] + ": " + str(e))
    time.sleep(0.1)
with lock:
    print(json.dumps({"zid": str(rogue.info.zid()), "seen": seen, "refused": refused[:4]}), flush=True)
os._exit(0)
"#;

/// A running rogue (see [`ROGUE_PY`]).
struct Rogue {
    child: Child,
    lines: std::sync::mpsc::Receiver<String>,
    zid: String,
}

impl Rogue {
    /// Starts the rogue with `plan` and waits for its sessions to be open.
    fn start(plan: &Value) -> Self {
        let mut child = torqueloop_system_tests::python()
            .arg("-c")
            .arg(ROGUE_PY)
            .arg(plan.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the tests' Python starts");
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::BufRead as _;
            for line in std::io::BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
            {
                let _ = tx.send(line);
            }
        });
        let ready = lines
            .recv_timeout(Duration::from_secs(30))
            .expect("the rogue opens its Zenoh sessions within 30 s");
        let zid = ready
            .strip_prefix("ready ")
            .unwrap_or_else(|| panic!("the rogue said {ready:?}"))
            .to_owned();
        Self { child, lines, zid }
    }

    /// Stops a rogue that serves as long as the test needs it (a router).
    fn stop(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Waits for the rogue's end and returns what it reports.
    fn finish(mut self) -> Value {
        let line = self
            .lines
            .recv_timeout(Duration::from_secs(60))
            .expect("the rogue reports");
        let _ = self.child.wait();
        serde_json::from_str(&line).expect("the rogue's report is JSON")
    }
}

/// A live line as a rogue would forge it for `host`/`inst`: variant `ROGUE`.
fn forged_line(host: &str, inst: &str) -> Value {
    serde_json::json!({
        "host": host, "instance": inst, "up": true, "mode": "realtime", "variant": "ROGUE",
        "seq": 1, "cycles_last_s": 400, "misses_last_s": 0, "misses": 0,
        "round_trip_p99_us": 1.0, "tracking_error_rad": 0.0,
    })
}

/// A switch answer as a rogue would forge it: carried out.
fn forged_answer() -> Value {
    serde_json::json!({
        "accepted": 1, "requested_seq": 10, "effective_seq": 11, "latency_ns": 1000,
        "bump": [0.0, 0.0], "message": "", "from_source": 0, "to_source": 0,
    })
}

/// Waits for the rogue's end and checks what its observer heard: none of the rogue's
/// samples, and at least `at_least` of the bridge's.
fn heard_only_the_bridge(rogue: Rogue, at_least: usize) {
    let report = rogue.finish();
    let seen = report["seen"].as_array().cloned().unwrap_or_default();
    let forged = seen
        .iter()
        .filter(|s| s["payload"].as_str().is_some_and(|p| p.contains("ROGUE")))
        .count();
    assert_eq!(forged, 0, "the rogue's puts reached a client: {report}");
    assert!(
        seen.len() >= at_least,
        "the bridge's own samples reach the client: {report}"
    );
}

/// What every rogue here serves for `host`/`inst`: a switch that says "carried out" and a
/// ghost instance's live line; with the keys of both.
fn rogue_servers(host: &str, inst: &str) -> (String, String, Vec<Value>) {
    let switch_key = format!("torqueloop/{host}/{inst}/switch");
    let ghost_key = format!("torqueloop/{host}/ghost/live");
    let answers = vec![
        serde_json::json!({"key": switch_key, "reply_key": switch_key, "payload": forged_answer()}),
        serde_json::json!({"key": ghost_key, "reply_key": ghost_key, "payload": forged_line(host, "ghost")}),
    ];
    (switch_key, ghost_key, answers)
}

/// Starts a run of `inst` and waits until `fleet` through `endpoint` (logged in with `login`)
/// shows its figures.
fn launch_served(bridge: &Bridge, endpoint: &str, login: &[&str], inst: &str) -> Child {
    let run = launch(inst, &["--duration", "0", "--no-supervisor"]);
    wait_for_fleet(
        endpoint,
        login,
        Duration::from_secs(60),
        |l| has_figures(l, inst),
        || bridge.log(),
    );
    run
}

#[test]
fn a_peer_on_the_bridge_cannot_answer_announce_or_publish_for_its_host() {
    let dir = temp_dir("bridge-rogue");
    let inst = instance("rg");
    let host = "rig-r";
    let bridge = Bridge::start(&dir, "rogue", &inst, host, &[]);
    let run = launch_served(&bridge, &bridge.endpoint, &[], &inst);
    let _reaper = KillOnDrop(vec![bridge.child.id(), run.id()]);
    let (switch_key, _, mut answers) = rogue_servers(host, &inst);
    answers.push(serde_json::json!({"key": "torqueloop/**", "reply_key": switch_key, "payload": forged_answer()}));
    // The rogue connects to the bridge as any client may, and speaks for the bridge's host:
    // a switch server (on the key, and on `torqueloop/**`), a ghost instance, forged live
    // lines and events on the concrete keys and on a wildcard. Its observer is a second
    // client of the bridge, subscribed to the instance's keys.
    let rogue = Rogue::start(&serde_json::json!({
        "rogue": {"connect": bridge.endpoint},
        "observer": {"connect": bridge.endpoint},
        "observe": [format!("torqueloop/{host}/{inst}/**")],
        "answer": answers,
        "put": [
            {"key": format!("torqueloop/{host}/{inst}/live"), "payload": forged_line(host, &inst)},
            {"key": format!("torqueloop/*/{inst}/live"), "payload": forged_line(host, &inst)},
            {"key": format!("torqueloop/{host}/{inst}/events"), "payload": {"kind": "swap", "accepted": true, "variant": "ROGUE"}},
        ],
        "seconds": 14,
    }));

    // The read-only bridge serves no switch, and nobody else may: refused, exit 2.
    let out = torqueloop(&[
        "switch",
        "--connect",
        &bridge.endpoint,
        "--instance",
        &inst,
        "--variant",
        "spdhc",
    ]);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
    assert!(stderr.contains("is read-only"), "{stderr}");
    // The bridge's access control kept the rogue's answers from reaching the client at all.
    assert!(!stderr.contains("ignored"), "{stderr}");
    assert!(!stdout.contains("accepted"), "{stdout}");
    // Fleet: the real instance, believed; no ghost, no forged line among them.
    let out = torqueloop(&["fleet", "--connect", &bridge.endpoint, "--json"]);
    let fleet = json(&out);
    let names: Vec<&str> = fleet["instances"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|l| l["instance"].as_str())
        .collect();
    assert_eq!(names, [inst.as_str()], "{fleet}");
    assert_ne!(fleet["instances"][0]["variant"], "ROGUE", "{fleet}");
    assert_eq!(fleet["bridges"][0]["doubt"], Value::Null, "{fleet}");
    assert_eq!(fleet["bridges"][0]["own_keys_guarded"], true, "{fleet}");
    // Watch: real live lines only.
    let watched = watch_live(
        &bridge.endpoint,
        &["--host", host, "--instance", &inst, "--count", "3"],
    );
    assert_eq!(watched.len(), 3, "{watched:?}");
    assert!(
        watched.iter().all(|v| v["variant"] != "ROGUE"),
        "{watched:?}"
    );
    // The other client of the bridge heard the bridge, never the rogue.
    heard_only_the_bridge(rogue, 10);
    stop(run);
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn through_a_router_only_the_bridge_that_owns_an_instance_is_believed() {
    let dir = temp_dir("bridge-router");
    let inst = instance("rt");
    let host = "rig-t";
    let router_ep = format!("tcp/127.0.0.1:{}", free_port());
    let (_, ghost_key, answers) = rogue_servers(host, &inst);
    // A stock Zenoh router, no access control, whose own session is the rogue: it answers the
    // instance's switch, announces a ghost instance and forges the live line.
    let rogue = Rogue::start(&serde_json::json!({
        "rogue": {"mode": "router", "listen": router_ep},
        "answer": answers,
        "seconds": 120,
    }));
    let connect = ["--connect", router_ep.as_str()];
    let bridge = Bridge::start(&dir, "router", &inst, host, &connect);
    let run = launch_served(&bridge, &router_ep, &[], &inst);
    let _reaper = KillOnDrop(vec![bridge.child.id(), run.id(), rogue.child.id()]);
    let lines = fleet(&router_ep, &[]);
    assert_eq!(lines.len(), 1, "only the bridge's instance: {lines:?}");
    // The ghost is set apart, naming who sent it.
    let out = torqueloop(&["fleet", "--connect", &router_ep, "--json"]);
    let fleet = json(&out);
    let ghost = fleet["unverified"]
        .as_array()
        .unwrap()
        .iter()
        .find(|u| u["key"] == ghost_key.as_str())
        .unwrap_or_else(|| panic!("the ghost is set apart: {fleet}"));
    assert_eq!(ghost["from"], rogue.zid.as_str(), "{fleet}");
    assert!(
        ghost["why"]
            .as_str()
            .unwrap()
            .contains("not by the bridge of host"),
        "{fleet}"
    );
    let out = torqueloop(&["fleet", "--connect", &router_ep]);
    let (stdout, stderr) = text(&out);
    assert!(
        stdout.contains(&format!(
            "NOT VERIFIED {ghost_key} from zenoh session {}",
            rogue.zid
        )),
        "{stdout}"
    );
    assert!(stderr.contains("set apart"), "{stderr}");
    // The rogue's "carried out" is ignored: the read-only bridge served nothing; exit 2.
    let out = torqueloop(&[
        "switch",
        "--connect",
        &router_ep,
        "--instance",
        &inst,
        "--variant",
        "spdhc",
        "--json",
    ]);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
    assert!(stdout.is_empty(), "{stdout}");
    assert!(stderr.contains("is read-only"), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "1 answer(s) from other Zenoh sessions ({}) were ignored",
            rogue.zid
        )),
        "{stderr}"
    );

    // A second rogue claims to be the bridge of the host, in the bridge's own name: the client
    // can no longer tell, so it believes neither and sends nothing.
    let real = fleet["bridges"][0].clone();
    let mut forged = real.clone();
    forged["instances"] = serde_json::json!([inst, "ghost"]);
    let impostor = Rogue::start(&serde_json::json!({
        "rogue": {"connect": router_ep},
        "answer": [{"key": format!("torqueloop/{host}/bridge"), "reply_key": format!("torqueloop/{host}/bridge"), "payload": forged}],
        "seconds": 15,
    }));
    let out = torqueloop(&[
        "switch",
        "--connect",
        &router_ep,
        "--instance",
        &inst,
        "--host",
        host,
        "--variant",
        "spdhc",
    ]);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("2 Zenoh sessions answer as the bridge of host"),
        "{stderr}"
    );
    assert!(stderr.contains("nothing was sent"), "{stderr}");
    let fleet = json(&torqueloop(&["fleet", "--connect", &router_ep, "--json"]));
    assert_eq!(fleet["instances"], serde_json::json!([]), "{fleet}");
    let doubts: Vec<&Value> = fleet["bridges"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| &b["doubt"])
        .collect();
    assert_eq!(doubts.len(), 2, "{fleet}");
    assert!(doubts.iter().all(|d| d.is_string()), "{fleet}");
    let _ = impostor.finish();
    // Taking the bridge's own Zenoh id while the bridge is connected: Zenoh refuses the session.
    let zid = real["zid"]
        .as_str()
        .expect("the bridge says its zid")
        .to_owned();
    let out = torqueloop_system_tests::python()
        .arg("-c")
        .arg(ROGUE_PY)
        .arg(
            serde_json::json!({"rogue": {"connect": router_ep, "id": zid}, "seconds": 1})
                .to_string(),
        )
        .output()
        .unwrap();
    assert!(
        !out.status.success(),
        "a second session with the bridge's id opened"
    );
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("Unable to connect"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stop(run);
    drop(bridge);
    rogue.stop();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn behind_a_router_with_the_router_acl_only_the_bridges_user_speaks_for_its_host() {
    let dir = temp_dir("bridge-acl");
    let inst = instance("ac");
    let host = "rig-c";
    let router_ep = format!("tcp/127.0.0.1:{}", free_port());
    let users = dir.join("users");
    std::fs::write(
        &users,
        "rig1:pw-bridge\nop:pw-op\nviewer:pw-viewer\nmallory:pw-mallory\n",
    )
    .unwrap();
    let out = binary("torqueloop-bridge")
        .args([
            "router-acl",
            "--bridge-user",
            &format!("{host}=rig1"),
            "--control-user",
            "op",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{:?}", text(&out));
    let acl = json(&out);
    // The router: stock Zenoh, every session logs in, the access control printed above.
    let router = Rogue::start(&serde_json::json!({
        "rogue": {"mode": "router", "listen": router_ep, "dictionary": users, "acl": acl},
        "seconds": 120,
    }));
    let login = dir.join("bridge.json5");
    std::fs::write(
        &login,
        r#"{ transport: { auth: { usrpwd: { user: "rig1", password: "pw-bridge" } } } }"#,
    )
    .unwrap();
    let login_arg = login.display().to_string();
    let bridge = Bridge::start(
        &dir,
        "acl",
        &inst,
        host,
        &["--connect", &router_ep, "--zenoh-config", &login_arg],
    );
    let viewer = ["--user", "viewer", "--password", "pw-viewer"];
    let run = launch_served(&bridge, &router_ep, &viewer, &inst);
    let _reaper = KillOnDrop(vec![bridge.child.id(), run.id(), router.child.id()]);
    // Mallory logs in and tries everything a rogue on a router can; the viewer listens.
    let (_, _, answers) = rogue_servers(host, &inst);
    let rogue = Rogue::start(&serde_json::json!({
        "rogue": {"connect": router_ep, "user": "mallory", "password": "pw-mallory"},
        "observer": {"connect": router_ep, "user": "viewer", "password": "pw-viewer"},
        "observe": [format!("torqueloop/{host}/{inst}/**")],
        "answer": answers,
        "put": [{"key": format!("torqueloop/{host}/{inst}/live"), "payload": forged_line(host, &inst)}],
        "seconds": 8,
    }));
    let out = torqueloop(&[&["fleet", "--connect", &router_ep, "--json"][..], &viewer].concat());
    let fleet = json(&out);
    assert_eq!(
        fleet["unverified"],
        serde_json::json!([]),
        "mallory's ghost never answers: {fleet}"
    );
    assert_eq!(fleet["instances"].as_array().unwrap().len(), 1, "{fleet}");
    assert_eq!(fleet["bridges"][0]["login"], "rig1", "{fleet}");
    assert_eq!(fleet["bridges"][0]["doubt"], Value::Null, "{fleet}");
    let out = torqueloop(
        &[
            &[
                "switch",
                "--connect",
                &router_ep,
                "--instance",
                &inst,
                "--variant",
                "spdhc",
            ][..],
            &["--user", "op", "--password", "pw-op"],
        ]
        .concat(),
    );
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("is read-only") && !stderr.contains("ignored"),
        "{stderr}"
    );
    heard_only_the_bridge(rogue, 5);
    stop(run);
    drop(bridge);
    router.stop();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_authenticated_bridge_relays_the_bridge_it_names_and_only_for_that_bridges_host() {
    let dir = temp_dir("bridge-relay");
    let inst = instance("rl");
    let users = dir.join("users");
    std::fs::write(&users, "op:pw-op\nviewer:pw-viewer\nrig2:pw-rig2\n").unwrap();
    let users_arg = users.display().to_string();
    // Bridge A (host rig-x) serves no instance of its own and lets user rig2 speak for rig-y.
    let a = Bridge::start(
        &dir,
        "relay-a",
        &instance("nothing-here"),
        "rig-x",
        &["--auth-file", &users_arg, "--bridge-user", "rig-y=rig2"],
    );
    // Bridge B (host rig-y) serves the instance and connects to A, logged in as rig2.
    let login = dir.join("rig2.json5");
    std::fs::write(
        &login,
        r#"{ transport: { auth: { usrpwd: { user: "rig2", password: "pw-rig2" } } } }"#,
    )
    .unwrap();
    let login_arg = login.display().to_string();
    let b = Bridge::start(
        &dir,
        "relay-b",
        &inst,
        "rig-y",
        &["--connect", &a.endpoint, "--zenoh-config", &login_arg],
    );
    let viewer = ["--user", "viewer", "--password", "pw-viewer"];
    let run = launch_served(&b, &a.endpoint, &viewer, &inst);
    let _reaper = KillOnDrop(vec![a.child.id(), b.child.id(), run.id()]);
    let fleet = json(&torqueloop(
        &[&["fleet", "--connect", &a.endpoint, "--json"][..], &viewer].concat(),
    ));
    assert_eq!(fleet["unverified"], serde_json::json!([]), "{fleet}");
    let hosts: Vec<(&str, &Value)> = fleet["bridges"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| (b["host"].as_str().unwrap(), &b["doubt"]))
        .collect();
    assert_eq!(
        hosts,
        [("rig-x", &Value::Null), ("rig-y", &Value::Null)],
        "{fleet}"
    );
    // A viewer may not speak for rig-y through A, though rig2 may.
    let rogue = Rogue::start(&serde_json::json!({
        "rogue": {"connect": a.endpoint, "user": "viewer", "password": "pw-viewer"},
        "observer": {"connect": a.endpoint, "user": "viewer", "password": "pw-viewer"},
        "observe": [format!("torqueloop/rig-y/{inst}/**")],
        "put": [{"key": format!("torqueloop/rig-y/{inst}/live"), "payload": forged_line("rig-y", &inst)}],
        "seconds": 6,
    }));
    heard_only_the_bridge(rogue, 5);
    stop(run);
    drop(b);
    drop(a);
    let _ = std::fs::remove_dir_all(&dir);
}
