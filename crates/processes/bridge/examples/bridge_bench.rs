//! What the Zenoh bridge costs and carries, on this machine (docs/fleet.md):
//!
//! 1. **Cost to the loop**: realtime runs of the real binaries back to back, without a bridge
//!    and with one (serving the instance, a remote `watch` subscribed), alternating: deadline
//!    misses, round trip p50/p99, tick lateness p99 of each.
//! 2. **Remote switch latency**: request → effective (the answer comes once the new law
//!    computed its first cycle), through the bridge and, for comparison, over local shared
//!    memory, on one realtime run.
//! 3. **Records/s per instance**: a lockstep run (as fast as the loop goes) served by the
//!    bridge: records it took per second, records it lost, its CPU.
//! 4. **Instances per bridge**: K synthetic instances publishing 400 records/s each (as a
//!    400 Hz plant does), K = 1, 4, 16, 32: the bridge's CPU share and losses.
//!
//! `cargo build --release --workspace && cargo run --release -p torqueloop-bridge --example
//! bridge_bench [-- --quick]` (loopback only; about two minutes, `--quick` a third of that).

use serde_json::Value;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use torqueloop_proto::{cycle_flags, ipc, nodes, CycleRecord, LAYOUT_VERSION};
use zenoh::Wait;

fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("bench path");
    // target/release/examples/bridge_bench → target/release/<name>
    let dir = exe.parent().and_then(|d| d.parent()).expect("target dir");
    let path = dir.join(name);
    assert!(
        path.is_file(),
        "{} is missing: cargo build --release --workspace first",
        path.display()
    );
    path
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

struct Bridge {
    child: Child,
    endpoint: String,
}

impl Bridge {
    fn start(pattern: &str, extra: &[&str]) -> Self {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let child = Command::new(bin("torqueloop-bridge"))
            .args([
                "--listen",
                &endpoint,
                "--host",
                "bench",
                "--instances",
                pattern,
                "--quiet",
            ])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("bridge starts");
        std::thread::sleep(Duration::from_millis(500));
        Self { child, endpoint }
    }

    /// CPU seconds the bridge used so far (user + system).
    fn cpu_s(&self) -> f64 {
        cpu_s(self.child.id())
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map_or("", |(_, r)| r)
        .split_whitespace()
        .collect();
    // After the comm: state is field 3, utime 14, stime 15 (1-based) → 11, 12 here.
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|x| x.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    // SAFETY: sysconf takes a plain integer.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(11) + ticks(12)) / hz.max(1.0)
}

fn client(endpoint: &str, user: Option<(&str, &str)>) -> zenoh::Session {
    let cfg = torqueloop_bridge::security::client_config(
        endpoint,
        user.map(|u| u.0),
        user.map(|u| u.1),
        None,
    )
    .unwrap();
    zenoh::open(cfg).wait().expect("client session")
}

fn bridge_stats(session: &zenoh::Session) -> Value {
    torqueloop_bridge::client::bridges(session, Duration::from_secs(2), false)
        .unwrap()
        .into_iter()
        .find(|b| b.host == "bench")
        .map_or(Value::Null, |b| b.info["stats"].clone())
}

fn run_loop(instance: &str, args: &[&str]) -> Child {
    Command::new(bin("torqueloop"))
        .args(["run", "--quiet", "--json", "--set"])
        .arg(format!("ipc.instance={instance}"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("torqueloop run starts")
}

fn report(child: Child) -> Value {
    let out = child.wait_with_output().expect("run ends");
    serde_json::from_slice(&out.stdout).unwrap_or(Value::Null)
}

fn wait_up(instance: &str) {
    let until = Instant::now() + Duration::from_secs(30);
    while !ipc::node_alive(instance, nodes::PLANT) {
        assert!(Instant::now() < until, "{instance} never came up");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn us(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN) / 1e3
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i]
}

/// 1: realtime runs without and with the bridge, alternating.
fn cost_to_the_loop(tag: &str, seconds: u32, pairs: usize) {
    println!("## 1. Cost to the loop: realtime {seconds} s runs, alternating without / with the bridge (+ a remote watch)");
    println!(
        "{:<8} {:>8} {:>7} {:>10} {:>10} {:>12} {:>14}",
        "bridge", "cycles", "misses", "rtt p50", "rtt p99", "late p99", "bridge cpu"
    );
    for i in 0..pairs * 2 {
        let with = i % 2 == 1;
        let inst = format!("{tag}cost{i}");
        let bridge = with.then(|| Bridge::start(&inst, &[]));
        let run = run_loop(&inst, &["--duration", &seconds.to_string()]);
        let mut watch = None;
        let cpu0 = bridge.as_ref().map_or(0.0, Bridge::cpu_s);
        if let Some(b) = &bridge {
            wait_up(&inst);
            watch = Some(
                Command::new(bin("torqueloop-bridge"))
                    .args(["watch", "--connect", &b.endpoint, "--instance", &inst])
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .expect("watch starts"),
            );
        }
        let r = report(run);
        let cpu = bridge.as_ref().map_or(0.0, |b| b.cpu_s() - cpu0);
        if let Some(mut w) = watch {
            let _ = w.kill();
            let _ = w.wait();
        }
        let rtt = &r["latency_ns"]["round_trip"];
        println!(
            "{:<8} {:>8} {:>7} {:>8.1}µs {:>8.1}µs {:>10.1}µs {:>13}",
            if with { "with" } else { "without" },
            r["cycles"].to_string(),
            r["deadline_misses"].to_string(),
            us(&rtt["p50"]),
            us(&rtt["p99"]),
            us(&r["latency_ns"]["tick_lateness"]["p99"]),
            if with {
                format!("{:.1} % core", 100.0 * cpu / f64::from(seconds))
            } else {
                "—".into()
            },
        );
    }
}

/// 2: remote switch latency, request → effective, through the bridge and locally.
fn switch_latency(tag: &str, n: usize) {
    println!("\n## 2. Switch latency, request → effective (answer received), {n} switches each");
    let inst = format!("{tag}sw");
    let dir = std::env::temp_dir().join(format!("{tag}-bench"));
    std::fs::create_dir_all(&dir).unwrap();
    let auth = dir.join("users");
    std::fs::write(&auth, "op:secret\n").unwrap();
    let auth = auth.display().to_string();
    let bridge = Bridge::start(&inst, &["--allow-remote-control", "--auth-file", &auth]);
    let run = run_loop(&inst, &["--duration", "0", "--no-supervisor"]);
    wait_up(&inst);
    std::thread::sleep(Duration::from_millis(2500)); // the bridge has seen a second of records
    let session = client(&bridge.endpoint, Some(("op", "secret")));
    let key = torqueloop_bridge::keys::switch("bench", &inst);
    let variants = ["spdhc", "spd"];
    let (mut remote, mut local) = (Vec::new(), Vec::new());
    let (mut remote_cycles, mut local_cycles) = (Vec::new(), Vec::new());
    let (mut remote_server, mut local_server) = (Vec::new(), Vec::new());
    // What `torqueloop switch --connect` asks before each request to know who may answer
    // (the live lines and the bridges, each reply weighed by its sender: docs/fleet.md).
    let conn = torqueloop_bridge::client::Connection {
        endpoint: bridge.endpoint.clone(),
        user: Some("op".into()),
        password: Some("secret".into()),
        zenoh_config: None,
    };
    let mut survey = Vec::new();
    for i in 0..n {
        let t = Instant::now();
        let (seen, lines) = torqueloop_bridge::client::survey(
            &session,
            &conn,
            "bench",
            &inst,
            Duration::from_secs(3),
        )
        .unwrap();
        survey.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(
            lines.verified.len() == 1 && seen.iter().all(|b| b.doubt.is_none()),
            "the survey believes the bench's bridge"
        );
        let variant = variants[i % 2];
        let q = torqueloop_bridge::control::SwitchQuery {
            variant: variant.into(),
            set: vec![],
            at_seq: None,
            blend_cycles: 0,
            timeout_s: 5.0,
        };
        let t = Instant::now();
        let replies = session
            .get(&key)
            .payload(serde_json::to_string(&q).unwrap())
            .timeout(Duration::from_secs(10))
            .wait()
            .unwrap();
        if let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                remote.push(t.elapsed().as_secs_f64() * 1e3);
                let a: torqueloop_bridge::control::Answered =
                    serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
                remote_cycles.push((a.effective_seq - a.requested_seq) as f64);
                remote_server.push(a.latency_ns as f64 / 1e6);
            }
        }
        while replies.recv().is_ok() {}
        // The same swap over local shared memory.
        let (_, req) =
            torqueloop_bridge::control::switch_request(&torqueloop_bridge::control::SwitchQuery {
                variant: variants[(i + 1) % 2].into(),
                ..q
            })
            .unwrap();
        let t = Instant::now();
        if let Ok(r) = ipc::request_switch(
            &inst,
            "bench-switch",
            req,
            Instant::now() + Duration::from_secs(5),
        ) {
            local.push(t.elapsed().as_secs_f64() * 1e3);
            local_cycles.push((r.effective_seq - r.requested_seq) as f64);
            local_server.push(r.latency_ns as f64 / 1e6);
        }
    }
    let _ = session.close().wait();
    let _ = torqueloop_rt::signal_process(run.id(), true);
    let _ = report(run);
    drop(bridge);
    survey.sort_by(f64::total_cmp);
    println!(
        "provenance survey   n={:>3}  p50 {:>6.2} ms  p99 {:>6.2} ms  (the client's checks before each remote request: live lines and bridges, each reply's sender weighed)",
        survey.len(),
        percentile(&survey, 0.5),
        percentile(&survey, 0.99),
    );
    for (what, v, c, server) in [
        (
            "through the bridge",
            &mut remote,
            &remote_cycles,
            &mut remote_server,
        ),
        (
            "local (iceoryx2)",
            &mut local,
            &local_cycles,
            &mut local_server,
        ),
    ] {
        v.sort_by(f64::total_cmp);
        server.sort_by(f64::total_cmp);
        println!(
            "{what:<20} n={:>3}  p50 {:>6.2} ms  p99 {:>6.2} ms  max {:>6.2} ms  (controller: request in → swap p50 {:.2} ms; effective {:.1} cycle(s) after the request's seq)",
            v.len(),
            percentile(v, 0.5),
            percentile(v, 0.99),
            v.last().copied().unwrap_or(f64::NAN),
            percentile(server, 0.5),
            c.iter().sum::<f64>() / c.len().max(1) as f64,
        );
    }
}

/// 3: a lockstep run served by the bridge: records per second it takes.
fn records_per_second(tag: &str, seconds: u32) {
    println!("\n## 3. Records/s one instance sustains: a lockstep run ({seconds} s of loop time) served by the bridge at --rate 50");
    let inst = format!("{tag}ls");
    let bridge = Bridge::start(&inst, &[]);
    let session = client(&bridge.endpoint, None);
    let before = bridge_stats(&session);
    let cpu0 = bridge.cpu_s();
    let t = Instant::now();
    let r = report(run_loop(
        &inst,
        &[
            "--mode",
            "lockstep",
            "--duration",
            &seconds.to_string(),
            "--no-supervisor",
        ],
    ));
    let wall = t.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(1500));
    let after = bridge_stats(&session);
    let got =
        after["records_in"].as_u64().unwrap_or(0) - before["records_in"].as_u64().unwrap_or(0);
    let lost = after["records_lost"].as_u64().unwrap_or(0);
    println!(
        "loop: {} cycles in {wall:.1} s at {:.0} cycles/s; bridge: took {got} records (those after it found the instance, within its 1 s scan), lost {lost} between them; CPU {:.2} s ({:.0} % of a core over the run)",
        r["cycles"],
        r["cycles_per_s"].as_f64().unwrap_or(f64::NAN),
        bridge.cpu_s() - cpu0,
        100.0 * (bridge.cpu_s() - cpu0) / wall,
    );
    let _ = session.close().wait();
}

/// A synthetic instance: a node named like a plant, publishing 400 cycle records a second.
fn fake_plant(instance: String, stop: Arc<AtomicBool>, sent: Arc<AtomicU64>) {
    let node = ipc::node(&instance, nodes::PLANT).expect("node");
    let service = ipc::cycle(&node, &instance).expect("cycle service");
    let publisher = ipc::publisher(&service).expect("publisher");
    let period = Duration::from_micros(2500);
    let mut next = Instant::now();
    let mut seq = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let ns = torqueloop_rt::monotonic_ns();
        let r = CycleRecord {
            layout_version: LAYOUT_VERSION,
            flags: cycle_flags::APPLIED,
            seq,
            ideal_tick_ns: ns,
            actual_tick_ns: ns + 5_000,
            sample_publish_ns: ns + 6_000,
            controller_receive_ns: ns + 20_000,
            controller_send_ns: ns + 25_000,
            command_arrival_ns: ns + 40_000,
            active_source: 1,
            variant: 1,
            dof: 2,
            error: torqueloop_proto::padded(&[1e-3, 2e-3]),
            ..Default::default()
        };
        if ipc::publish(&publisher, r) {
            sent.fetch_add(1, Ordering::Relaxed);
        }
        seq += 1;
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}

/// 4: K synthetic 400 Hz instances on one bridge.
fn instances_per_bridge(tag: &str, ks: &[usize], seconds: u64) {
    println!("\n## 4. Instances one bridge serves: K synthetic instances at 400 records/s each, --rate 50, {seconds} s each");
    println!(
        "{:>4} {:>12} {:>12} {:>10} {:>16} {:>16}",
        "K", "records/s in", "lost", "puts/s", "bridge CPU", "per instance"
    );
    for &k in ks {
        let pattern = format!("{tag}k{k}i*");
        let stop = Arc::new(AtomicBool::new(false));
        let sent = Arc::new(AtomicU64::new(0));
        let plants: Vec<_> = (0..k)
            .map(|i| {
                let (stop, sent) = (stop.clone(), sent.clone());
                let inst = format!("{tag}k{k}i{i}");
                std::thread::spawn(move || fake_plant(inst, stop, sent))
            })
            .collect();
        let bridge = Bridge::start(&pattern, &[]);
        let session = client(&bridge.endpoint, None);
        // Until it serves all K.
        let until = Instant::now() + Duration::from_secs(30);
        while torqueloop_bridge::client::bridges(&session, Duration::from_secs(1), false)
            .unwrap()
            .first()
            .and_then(|b| b.info["instances"].as_array().map(Vec::len))
            .unwrap_or(0)
            < k
        {
            assert!(
                Instant::now() < until,
                "the bridge never served {k} instances"
            );
            std::thread::sleep(Duration::from_millis(200));
        }
        std::thread::sleep(Duration::from_secs(1));
        let s0 = bridge_stats(&session);
        let cpu0 = bridge.cpu_s();
        let t = Instant::now();
        std::thread::sleep(Duration::from_secs(seconds));
        let s1 = bridge_stats(&session);
        let wall = t.elapsed().as_secs_f64();
        let cpu = bridge.cpu_s() - cpu0;
        let d = |key: &str| s1[key].as_u64().unwrap_or(0) - s0[key].as_u64().unwrap_or(0);
        println!(
            "{k:>4} {:>12.0} {:>12} {:>10.0} {:>13.1} %  {:>12.2} %",
            d("records_in") as f64 / wall,
            d("records_lost"),
            d("puts") as f64 / wall,
            100.0 * cpu / wall,
            100.0 * cpu / wall / k as f64,
        );
        let _ = session.close().wait();
        drop(bridge);
        stop.store(true, Ordering::Relaxed);
        for p in plants {
            let _ = p.join();
        }
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let tag = format!("bb{}", std::process::id());
    println!(
        "bridge_bench on {} cores ({})",
        std::thread::available_parallelism().map_or(1, usize::from),
        if quick { "quick" } else { "full" }
    );
    cost_to_the_loop(&tag, if quick { 4 } else { 8 }, if quick { 1 } else { 2 });
    switch_latency(&tag, if quick { 10 } else { 40 });
    records_per_second(&tag, if quick { 100 } else { 400 });
    instances_per_bridge(
        &tag,
        if quick { &[1, 8] } else { &[1, 4, 16, 32] },
        if quick { 3 } else { 5 },
    );
}
