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
    let mut bridge = Bridge::start(&dir, "fleet", &instance("fleet*"), "rig-a", &[]);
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
    let out = torqueloop(&[
        "watch",
        "--connect",
        &bridge.endpoint,
        "--instance",
        &a,
        "--count",
        "2",
        "--json",
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let watched: Vec<Value> = stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v.get("event").is_none())
        .collect();
    assert_eq!(watched.len(), 2, "{stdout}");
    assert!(
        watched.iter().all(|v| v["instance"] == a.as_str()),
        "{stdout}"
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
    let _ = bridge.child.kill();
    let _ = bridge.child.wait();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_remote_switch_answers_as_the_local_one_and_an_unauthenticated_or_disallowed_one_is_refused() {
    let dir = temp_dir("bridge-switch");
    let inst = instance("sw");
    let auth = dir.join("users");
    std::fs::write(&auth, "op:secret\nviewer:look\n").unwrap();
    let auth_arg = auth.display().to_string();
    let mut bridge = Bridge::start(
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
    let _ = bridge.child.kill();
    let _ = bridge.child.wait();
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
