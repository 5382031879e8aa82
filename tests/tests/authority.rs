//! Only the right controller drives the arm: a command board speaks only for its own source (a
//! command for another source id is refused as `IMPOSTOR`), a second controller with a taken
//! id, or a process squatting on a board's one writer slot, is refused at start naming the
//! holder, and a handover goes only to a source that has proven itself.
//! (A controller killed with SIGKILL frees its id for a restarted one:
//! `processes::a_killed_controller_makes_the_plant_hold_then_go_safe_and_a_new_one_is_accepted`.)

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use torqueloop_proto::{command_flags, ipc, reject_reason, TorqueCommand, LAYOUT_VERSION};
use torqueloop_system_tests::{
    binary, closed_loop_figures, json, process_args, read_json_file, run, spawn_quiet, temp_dir,
    wait_with_timeout, KillOnDrop,
};
use torqueloop_transport::{
    CommandTx as _, CommandWriter, SensorOptions, SensorReader, SensorRx as _, SensorWriter,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// What `torqueloop sim` gives for paper-spd with `duration_s`.
fn simulated(duration_s: u32) -> serde_json::Value {
    let cfg = torqueloop_config::Config::load(
        &torqueloop_system_tests::config("paper-spd.toml"),
        &[format!("loop.duration_s={duration_s}")],
    )
    .unwrap();
    serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap()
}

/// A process holding the command board of `board` that, once the plant's seq reaches
/// `from_seq`, answers every sample on it as `source` with `u` (flagged `flags`); it also ORs
/// the `rejected` bits of every cycle record it reads. Returns (commands sent, rejected bits).
struct Rogue {
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    rejected: Arc<AtomicU32>,
    thread: std::thread::JoinHandle<()>,
}

impl Rogue {
    fn start(inst: &str, board: u32, source: u32, u: [f64; 2], flags: u32, from_seq: u64) -> Self {
        let (stop, sent, rejected) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicU64::new(0)),
            Arc::new(AtomicU32::new(0)),
        );
        let inst = inst.to_owned();
        let thread = std::thread::spawn({
            let (stop, sent, rejected) = (stop.clone(), sent.clone(), rejected.clone());
            move || {
                let node = ipc::node(&inst, "rogue").unwrap();
                let mut samples =
                    SensorReader::open(&node, &inst, SensorOptions::default()).unwrap();
                let records = ipc::cycle(&node, &inst)
                    .unwrap()
                    .subscriber_builder()
                    .create()
                    .unwrap();
                let mut publisher = CommandWriter::open(&node, &inst, board).unwrap();
                while !stop.load(Ordering::Relaxed) {
                    if let Some(s) = samples.receive() {
                        if s.seq >= from_seq {
                            let cmd = TorqueCommand {
                                layout_version: LAYOUT_VERSION,
                                source_id: source,
                                seq: s.seq,
                                flags,
                                dof: s.dof,
                                u: torqueloop_proto::padded(&u),
                                send_ns: torqueloop_rt::monotonic_ns(),
                                ..Default::default()
                            };
                            if publisher.publish(&cmd) {
                                sent.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                    while let Ok(Some(r)) = records.receive() {
                        rejected.fetch_or(r.rejected, Ordering::Relaxed);
                    }
                    std::thread::yield_now();
                }
            }
        });
        Self {
            stop,
            sent,
            rejected,
            thread,
        }
    }

    fn finish(self) -> (u64, u32) {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap();
        (
            self.sent.load(Ordering::Relaxed),
            self.rejected.load(Ordering::Relaxed),
        )
    }
}

fn log(dir: &std::path::Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_default()
}

/// Waits until a controller node of `inst` is alive.
fn wait_for_controller(inst: &str) {
    let until = std::time::Instant::now() + Duration::from_secs(10);
    while !ipc::node_alive(inst, torqueloop_proto::nodes::CONTROLLER) {
        assert!(std::time::Instant::now() < until, "no controller came up");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_rogue_board_claiming_the_active_source_id_is_never_applied() {
    let inst = instance("imp");
    let dir = temp_dir("authority-impostor");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=20"]);
    let mut ctl = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    wait_for_controller(&inst);
    // On the board of source 2 (watched by the plant) it speaks as source 1, the active one.
    let rogue = Rogue::start(&inst, 2, 1, [1.0e6, 1.0e6], 0, 50);
    let mut plant_args = common.clone();
    plant_args.extend(["--mode", "lockstep", "--out"].map(String::from));
    plant_args.push(dir.display().to_string());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![ctl.id(), plant.id()]);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    torqueloop_rt::signal_process(ctl.id(), false).unwrap();
    let _ = wait_with_timeout(&mut ctl, Duration::from_secs(10));
    let (sent, rejected) = rogue.finish();
    assert!(status.success(), "plant: {}", log(&dir, "p.log"));
    assert!(sent > 100, "the rogue sent only {sent} commands");
    let p = read_json_file(&dir.join("plant.json"));
    let impostors = p["impostor_commands"].as_u64().unwrap();
    assert!(impostors > 0, "{p}");
    assert!(impostors <= sent, "{p}");
    assert!(p["rejected_commands"].as_u64().unwrap() >= impostors, "{p}");
    assert_ne!(
        rejected & reject_reason::IMPOSTOR,
        0,
        "the cycle records name the impostor"
    );
    assert_eq!(
        closed_loop_figures(&p),
        closed_loop_figures(&simulated(20)),
        "no rogue command may reach the drives"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_controller_with_a_taken_source_id_is_refused_at_start_and_the_run_goes_on() {
    let inst = instance("dup");
    let dir = temp_dir("authority-duplicate");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=20"]);
    let mut first = spawn_quiet("torqueloop-controller", &common, &dir.join("c1.log"));
    wait_for_controller(&inst);
    let mut plant_args = common.clone();
    plant_args.extend(["--mode", "lockstep", "--out"].map(String::from));
    plant_args.push(dir.display().to_string());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let mut second = spawn_quiet("torqueloop-controller", &common, &dir.join("c2.log"));
    let _reaper = KillOnDrop(vec![first.id(), plant.id(), second.id()]);
    let refused = wait_with_timeout(&mut second, Duration::from_secs(10));
    assert!(!refused.success());
    let err = log(&dir, "c2.log");
    assert!(
        err.contains(&format!(
            "source id 1 is already driving instance `{inst}` (torqueloop-controller pid {}); give this controller another --source-id, or stop the other",
            first.id()
        )),
        "{err}"
    );
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    torqueloop_rt::signal_process(first.id(), false).unwrap();
    let _ = wait_with_timeout(&mut first, Duration::from_secs(10));
    assert!(status.success(), "plant: {}", log(&dir, "p.log"));
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(p["rejected_commands"], 0, "{p}");
    assert_eq!(
        closed_loop_figures(&p),
        closed_loop_figures(&simulated(20)),
        "the first controller's run is unaffected"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn handovers_to_a_silent_source_or_past_the_bump_limit_are_refused_naming_the_reason() {
    let inst = instance("hauth");
    let dir = temp_dir("authority-handover");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=200"]);
    let mut ctl = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    wait_for_controller(&inst);
    // Source 2: a standby whose every command is far from the incumbent's.
    let standby = Rogue::start(&inst, 2, 2, [1.0e6, 3.2], command_flags::STANDBY, 0);
    let mut plant_args = common.clone();
    plant_args.extend(["--mode", "lockstep", "--out"].map(String::from));
    plant_args.push(dir.display().to_string());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![ctl.id(), plant.id()]);
    let handover = |args: &[&str]| {
        run(binary("torqueloop")
            .args(["handover", "--json", "--instance", &inst])
            .args(args))
    };

    let nobody = handover(&["--to-source", "98", "--window-cycles", "50"]);
    assert_eq!(nobody.status.code(), Some(3));
    let why = json(&nobody)["refused"].as_str().unwrap().to_owned();
    assert!(
        why.starts_with("source 98 sent valid commands for 0 of the 200 cycles a handover needs"),
        "{why}"
    );

    let until = std::time::Instant::now() + Duration::from_secs(20);
    while standby.sent.load(Ordering::Relaxed) < 400 {
        assert!(
            std::time::Instant::now() < until,
            "source 2 sent too little"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let bumpy = handover(&["--to-source", "2"]);
    assert_eq!(
        bumpy.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&bumpy.stdout)
    );
    let why = json(&bumpy)["refused"].as_str().unwrap().to_owned();
    assert!(why.starts_with("bump |Δu| = (1.0e6, "), "{why}");
    assert!(
        why.contains("exceeds ipc.handover_max_bump (5, 0.5) N·m"),
        "{why}"
    );

    torqueloop_rt::signal_process(plant.id(), true).unwrap();
    let status = wait_with_timeout(&mut plant, Duration::from_secs(20));
    torqueloop_rt::signal_process(ctl.id(), false).unwrap();
    let _ = wait_with_timeout(&mut ctl, Duration::from_secs(10));
    let _ = standby.finish();
    assert!(status.success(), "plant: {}", log(&dir, "p.log"));
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(p["final_source"], 1, "{p}");
    let events = p["handovers"].as_array().unwrap();
    assert_eq!(events.len(), 2, "{events:?}");
    assert!(
        events.iter().all(|e| e["refused"].is_string()),
        "{events:?}"
    );
    // Source 2 was never applied: the arm tracked throughout.
    assert_eq!(
        p["rejected_commands"], 0,
        "standby commands are not refusals: {p}"
    );
    assert!(p["standby_commands"].as_u64().unwrap() > 400, "{p}");
    assert!(p["rms_error"].as_f64().is_none_or(|e| e < 0.05), "{p}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_squatter_on_the_sensor_board_or_a_command_board_is_named_and_nothing_starts() {
    let inst = instance("squat");
    let dir = temp_dir("authority-squat");
    let node = ipc::node(&inst, "squatter").unwrap();
    let me = std::process::id();

    // The sensor board's one writer slot, taken by something that is not a plant.
    let squatting = SensorWriter::open(&node, &inst, SensorOptions::default()).unwrap();
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=2"]);
    let err = refused("torqueloop-plant", &common, &dir, "p.log");
    assert!(
        err.contains(&format!(
            "held by squatter (pid {me}), not a torqueloop-plant"
        )),
        "{err}"
    );
    drop(squatting);

    // Source 1's command board taken: its controller is refused, naming who holds it.
    let slots = CommandWriter::open(&node, &inst, 1).unwrap();
    let err = refused("torqueloop-controller", &common, &dir, "c.log");
    assert!(
        err.contains(&format!(
            "the writer slot of torqueloop/{inst}/command/1 is held by squatter (pid {me})"
        )),
        "the refusal names the holder: {err}"
    );
    drop(slots);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Starts `binary` with `args`, which must fail within 20 s; its stderr (logged to `name` in
/// `dir`).
fn refused(binary: &str, args: &[String], dir: &std::path::Path, name: &str) -> String {
    let mut child = spawn_quiet(binary, args, &dir.join(name));
    let _reaper = KillOnDrop(vec![child.id()]);
    let status = wait_with_timeout(&mut child, Duration::from_secs(20));
    assert!(!status.success(), "{binary} started: {}", log(dir, name));
    log(dir, name)
}

/// A helper that cannot start stops its process before the loop, saying which and why: a
/// squatter holding the plant's one handover server slot, or all of the controllers' switch
/// server slots, is not left to make a plant that cannot hand over or a controller nobody can
/// swap (both used to log a line and run on).
#[test]
fn a_request_server_that_cannot_open_stops_its_process_before_the_loop_naming_it() {
    let inst = instance("hsquat");
    let dir = temp_dir("authority-server-squat");
    let node = ipc::node(&inst, "squatter").unwrap();
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=2"]);

    let handover = ipc::handover(&node, &inst).unwrap();
    let squatting = ipc::server(&handover).unwrap();
    let err = refused("torqueloop-plant", &common, &dir, "p.log");
    assert!(
        err.contains("plant: its handover thread could not start: cannot serve handover requests"),
        "{err}"
    );
    assert!(!err.contains("stopped after"), "no loop ran: {err}");
    drop(squatting);

    let switch = ipc::switch(&node, &inst).unwrap();
    let squatting: Vec<_> = (0..torqueloop_proto::services::MAX_SWITCH_SERVERS)
        .map(|_| ipc::server(&switch).unwrap())
        .collect();
    let err = refused("torqueloop-controller", &common, &dir, "c.log");
    assert!(
        err.contains(
            "controller: its swap-requests thread could not start: cannot serve swap requests"
        ),
        "{err}"
    );
    drop(squatting);
    let _ = std::fs::remove_dir_all(&dir);
}
