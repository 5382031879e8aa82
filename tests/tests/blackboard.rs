//! The hard path over iceoryx2's blackboard pattern: the loop's figures, the handover, a board
//! per command source, its writer generations, and what a rogue on the boards can and cannot do.

use iceoryx2::prelude::PortFactory as _;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use torqueloop_config::Config;
use torqueloop_proto::{ipc, reject_reason, services, SensorSample, TorqueCommand, LAYOUT_VERSION};
use torqueloop_system_tests::{
    binary, closed_loop_figures, config, json, lockstep_report, process_args, read_json_file, run,
    spawn_quiet, temp_dir, wait_with_timeout, Csv, KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

#[test]
fn lockstep_over_the_blackboard_reproduces_the_offline_simulation_bit_for_bit() {
    for preset in ["spd", "spdhc"] {
        let inst = instance(&format!("bb{preset}"));
        let j = lockstep_report(preset, &inst, &[]);
        let cfg = Config::load(&config(&format!("paper-{preset}.toml")), &[]).unwrap();
        let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
        assert_eq!(
            closed_loop_figures(&j),
            closed_loop_figures(&sim),
            "{preset}"
        );
        assert_eq!(j["deadline_misses"], 0, "{preset}");
        assert_eq!(j["rejected_commands"], 0, "{preset}");
        // The hops allocate nothing, and the cycle records and statuses leave from helper
        // threads: neither hard thread asks for any memory, not even a recycled cell.
        let a = &j["loop_allocations"];
        assert_eq!(a["plant"]["requests"], 0, "{preset}: {a}");
        assert_eq!(a["controller"]["requests"], 0, "{preset}: {a}");
    }
}

#[test]
fn realtime_over_the_blackboard_closes_the_loop_at_400_hz() {
    let inst = instance("bbrt");
    let dir = temp_dir("blackboard-realtime");
    let out = run(binary("torqueloop")
        .args([
            "run",
            "--mode",
            "realtime",
            "--duration",
            "3",
            "--json",
            "--quiet",
            "--out",
        ])
        .arg(&dir)
        .args(["--set", &format!("ipc.instance={inst}")]));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json(&out);
    assert_eq!(j["cycles"], 1200, "{j}");
    assert!(j["rms_error"].as_f64().unwrap() < 0.01, "{j}");
    assert!(
        j["latency_ns"]["round_trip"]["count"].as_u64().unwrap() > 1000,
        "most cycles applied a command: {j}"
    );
    assert_eq!(j["final_tau"], serde_json::json!([0.0, 0.0]));
    let _ = std::fs::remove_dir_all(&dir);
}

/// With the plain system allocator (counted, never recycled), neither hard thread asks for
/// memory while a supervisor and a monitor join a running realtime loop and leave it again
/// (the lockstep twin is below).
#[test]
fn neither_hard_thread_allocates_while_a_supervisor_and_a_monitor_join_and_leave_a_realtime_run() {
    use torqueloop_transport::{SensorReader, SensorRx as _};
    let inst = instance("bbjoin");
    let dir = temp_dir("blackboard-join");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=6"]);
    let with_out = |sub: &str| {
        let mut a = common.clone();
        a.extend(["--out".to_string(), dir.join(sub).display().to_string()]);
        a
    };
    let mut controller = spawn_quiet("torqueloop-controller", &with_out("c"), &dir.join("c.log"));
    let mut plant = spawn_quiet("torqueloop-plant", &with_out("p"), &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![controller.id(), plant.id()]);
    // Once the loop runs (the sensor board has a writer and sample seq > 400, 1 s in)…
    let node = ipc::node(&inst, "join-monitor").unwrap();
    let mut samples = SensorReader::open(&node, &inst, Default::default()).unwrap();
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        if samples.receive().is_some_and(|s| s.seq > 400) {
            break;
        }
        assert!(
            Instant::now() < until,
            "the loop did not start: {}",
            std::fs::read_to_string(dir.join("p.log")).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // …a supervisor joins,
    let mut supervisor = spawn_quiet(
        "torqueloop-supervisor",
        &[with_out("s"), vec!["--quiet".into()]].concat(),
        &dir.join("s.log"),
    );
    let _reaper2 = KillOnDrop(vec![supervisor.id()]);
    std::thread::sleep(Duration::from_millis(1000));
    // …then a monitor subscribes to the cycle records and the statuses beside its sensor reader.
    let cycles = ipc::cycle(&node, &inst)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let statuses = ipc::status(&node, &inst)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let (mut records, mut status_seen, mut sample_seen) = (0u64, 0u64, 0u64);
    let watch_until = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < watch_until {
        while let Ok(Some(_)) = cycles.receive() {
            records += 1;
        }
        while let Ok(Some(_)) = statuses.receive() {
            status_seen += 1;
        }
        sample_seen += u64::from(samples.receive().is_some());
        std::thread::sleep(Duration::from_millis(2));
    }
    // …and leaves again before the end, as the supervisor does when stopped.
    drop((cycles, statuses, samples));
    torqueloop_rt::signal_process(supervisor.id(), true).unwrap();
    let sup = wait_with_timeout(&mut supervisor, Duration::from_secs(15));
    let status = wait_with_timeout(&mut plant, Duration::from_secs(30));
    torqueloop_rt::signal_process(controller.id(), false).unwrap();
    let _ = wait_with_timeout(&mut controller, Duration::from_secs(10));
    let log = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
    assert!(status.success(), "plant: {}", log("p.log"));
    assert!(sup.success(), "supervisor: {}", log("s.log"));
    assert!(
        records > 100 && status_seen > 100 && sample_seen > 100,
        "the monitor watched: {records} records, {status_seen} statuses, {sample_seen} samples"
    );
    let s = read_json_file(&dir.join("s/supervisor.json"));
    assert!(
        s["cycles_seen"].as_u64().unwrap() > 100,
        "the supervisor saw the loop: {s}"
    );
    let p = read_json_file(&dir.join("p/plant.json"));
    assert_eq!(p["cycles"], 2400, "{p}");
    assert_eq!(
        p["loop_allocations"]["requests"], 0,
        "plant hard thread: {p}"
    );
    let c = read_json_file(&dir.join("c/controller.json"));
    assert!(c["cycles"].as_u64().unwrap() > 2000, "{c}");
    assert_eq!(
        c["loop_allocations"]["requests"], 0,
        "controller hard thread: {}",
        c["loop_allocations"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_handover_over_the_blackboard_goes_to_the_standbys_board_at_its_seq() {
    let inst = instance("bbho");
    let dir = temp_dir("blackboard-handover");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=200"]);
    let mut a = spawn_quiet("torqueloop-controller", &common, &dir.join("a.log"));
    let mut standby_args = common.clone();
    standby_args.extend(["--standby", "--source-id", "2"].map(String::from));
    let mut b = spawn_quiet("torqueloop-controller", &standby_args, &dir.join("b.log"));
    std::thread::sleep(Duration::from_millis(300));
    let mut plant_args = common.clone();
    plant_args.extend(["--mode", "lockstep", "--out"].map(String::from));
    plant_args.push(dir.display().to_string());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![a.id(), b.id(), plant.id()]);
    let accepted = run(binary("torqueloop").args([
        "handover",
        "--json",
        "--instance",
        &inst,
        "--to-source",
        "2",
        "--at-seq",
        "60000",
    ]));
    assert!(
        accepted.status.success(),
        "{}",
        String::from_utf8_lossy(&accepted.stderr)
    );
    let h = json(&accepted);
    assert_eq!(h["effective_seq"], 60000, "{h}");
    assert!(h["bump"][0].as_f64().unwrap() < 1e-6, "{h}");
    let status = wait_with_timeout(&mut plant, Duration::from_secs(120));
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(dir.join("p.log")).unwrap_or_default()
    );
    for c in [&mut a, &mut b] {
        torqueloop_rt::signal_process(c.id(), false).unwrap();
        let _ = wait_with_timeout(c, Duration::from_secs(10));
    }
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(p["final_source"], 2, "{p}");
    assert_eq!(p["deadline_misses"], 0, "{p}");
    assert_eq!(p["rejected_commands"], 0, "{p}");
    let _ = std::fs::remove_dir_all(&dir);
}

// The boards as the protocol defines them (`torqueloop_proto::services`; this crate talks to
// them through iceoryx2 directly): u64 keys, entry 0 the first writer generation's.
const KEY: u64 = 0;
const SENSOR_MAX_READERS: usize = services::SENSOR_BOARD.max_readers;
const COMMAND_MAX_READERS: usize = services::COMMAND_BOARD.max_readers;
const MAX_NODES: usize = services::COMMAND_BOARD.max_nodes;

type Board = iceoryx2::service::port_factory::blackboard::PortFactory<ipc::Service, u64>;

/// Opens board `name` if it exists (with the transport's limits).
fn open_board(
    node: &iceoryx2::node::Node<ipc::Service>,
    name: &str,
    readers: usize,
) -> Option<Board> {
    let service: iceoryx2::service::service_name::ServiceName = name.try_into().unwrap();
    node.service_builder(&service)
        .blackboard_opener::<u64>()
        .max_readers(readers)
        .max_nodes(MAX_NODES)
        .open()
        .ok()
}

/// Opens board `name` or creates it with entry 0 → `T::default()`, as either side of the
/// transport does, retrying while another process is creating it.
fn open_or_create_board<T: iceoryx2::prelude::ZeroCopySend + Copy + Default + 'static>(
    node: &iceoryx2::node::Node<ipc::Service>,
    name: &str,
    readers: usize,
) -> Board {
    let service: iceoryx2::service::service_name::ServiceName = name.try_into().unwrap();
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(b) = open_board(node, name, readers) {
            return b;
        }
        // Every key the torqueloop processes expect: one entry per writer generation.
        let mut creator = node
            .service_builder(&service)
            .blackboard_creator::<u64>()
            .max_readers(readers)
            .max_nodes(MAX_NODES);
        for key in 0..torqueloop_transport::blackboard::GENERATIONS {
            creator = creator.add_with_default::<T>(key);
        }
        if let Ok(b) = creator.create() {
            return b;
        }
        assert!(Instant::now() < until, "cannot open or create {name}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Waits until `board`'s one writer slot is taken.
fn wait_for_writer(node: &iceoryx2::node::Node<ipc::Service>, name: &str, readers: usize) -> Board {
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(b) = open_board(node, name, readers) {
            if b.dynamic_config().number_of_writers() > 0 {
                return b;
            }
        }
        assert!(Instant::now() < until, "nobody writes {name}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_second_writer_on_a_controllers_command_board_is_refused_naming_the_holder() {
    let inst = instance("bbtaken");
    let dir = temp_dir("blackboard-taken");
    let common = process_args(
        "paper-spd.toml",
        &inst,
        &["loop.duration_s=20", "ipc.startup_timeout_s=30"],
    );
    let mut ctl = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    let _reaper = KillOnDrop(vec![ctl.id()]);
    let node = ipc::node(&inst, "rogue").unwrap();
    let name = services::command(&inst, 1);
    let board = wait_for_writer(&node, &name, COMMAND_MAX_READERS);
    // iceoryx2 admits one writer per board: a second one, from another process, is refused.
    match board.writer_builder().create() {
        Err(iceoryx2::port::writer::WriterCreateError::ExceedsMaxSupportedWriters) => {}
        Err(e) => panic!("wrong error: {e:?}"),
        Ok(_) => panic!("a second writer was admitted on {name}"),
    }
    // ... and the holder of the slot is the controller of source 1, by name and pid (what
    // `TransportError::WriterTaken` names).
    let mut ids = Vec::new();
    board.dynamic_config().list_writers(|w| {
        ids.push(w.node_id.value());
        iceoryx2::prelude::CallbackProgression::Continue
    });
    assert_eq!(ids.len(), 1, "{ids:?}");
    let nodes = ipc::live_nodes(&inst, |_| true);
    let holder = nodes
        .iter()
        .find(|n| n.id == ids[0])
        .unwrap_or_else(|| panic!("the writer is no live node: {ids:?}"));
    assert_eq!(
        holder.name,
        torqueloop_proto::nodes::controller(1),
        "{holder}"
    );
    assert!(
        holder.to_string().starts_with("torqueloop-controller"),
        "{holder}"
    );
    assert_eq!(holder.pid, ctl.id(), "{holder}");
    // Another source has a board of its own.
    let other = open_or_create_board::<TorqueCommand>(
        &node,
        &services::command(&inst, 7),
        COMMAND_MAX_READERS,
    );
    let writer = other.writer_builder().create().expect("board 7 is free");
    drop(writer);
    torqueloop_rt::signal_process(ctl.id(), false).unwrap();
    let _ = wait_with_timeout(&mut ctl, Duration::from_secs(10));
    // Once the controller has gone the slot is free again.
    let again = board.writer_builder().create();
    assert!(
        again.is_ok(),
        "the slot is free once its controller left: {:?}",
        again.err()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_command_claiming_another_source_on_a_watched_board_is_refused_as_impostor() {
    const DURATION: &str = "loop.duration_s=5";
    let inst = instance("bbimp");
    let dir = temp_dir("blackboard-impostor");
    // A process that writes board 3 (one of ipc.sources, so the plant reads it) and answers
    // every sample as source 1 with a torque far from the controller's.
    let (stop, sent) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicU64::new(0)),
    );
    let rogue = std::thread::spawn({
        let (inst, stop, sent) = (inst.clone(), stop.clone(), sent.clone());
        move || {
            let node = ipc::node(&inst, "rogue").unwrap();
            // Once the real controller holds board 1, so the plant's first sample has a reader
            // that answers it.
            let _board1 = wait_for_writer(&node, &services::command(&inst, 1), COMMAND_MAX_READERS);
            let sensor = open_or_create_board::<SensorSample>(
                &node,
                &services::sensor(&inst),
                SENSOR_MAX_READERS,
            );
            let reader = sensor.reader_builder().create().unwrap();
            let samples = reader.entry::<SensorSample>(&KEY).unwrap();
            let board3 = open_or_create_board::<TorqueCommand>(
                &node,
                &services::command(&inst, 3),
                COMMAND_MAX_READERS,
            );
            let writer = board3.writer_builder().create().unwrap();
            let commands = writer.entry::<TorqueCommand>(&KEY).unwrap();
            let mut last = (0, 0);
            while !stop.load(Ordering::Relaxed) {
                let s = *samples.get();
                if s.publish_ns != 0 && (s.seq, s.publish_ns) != last {
                    last = (s.seq, s.publish_ns);
                    commands.update_with_copy(TorqueCommand {
                        layout_version: LAYOUT_VERSION,
                        source_id: 1,
                        seq: s.seq,
                        dof: s.dof,
                        u: torqueloop_proto::padded(&[1.0e6, 1.0e6]),
                        send_ns: s.publish_ns + 1,
                        ..Default::default()
                    });
                    sent.fetch_add(1, Ordering::Relaxed);
                }
                std::thread::yield_now();
            }
            // The entry handles drop before their ports.
            drop(commands);
            drop(writer);
            drop(samples);
            drop(reader);
        }
    });
    // Started by hand, so the plant is not bound to its controller (`torqueloop run` binds it
    // and never reads a plain board: control_authority.rs): the board's own rule is what is
    // checked here.
    let overrides = [
        format!("ipc.instance={inst}"),
        DURATION.to_string(),
        "plant.mode=lockstep".to_string(),
    ];
    let cfg_file = dir.join("config.toml");
    std::fs::write(
        &cfg_file,
        Config::load(&config("paper-spd.toml"), &overrides)
            .unwrap()
            .to_toml()
            .unwrap(),
    )
    .unwrap();
    let base = vec!["--config".to_string(), cfg_file.display().to_string()];
    let mut ctl = spawn_quiet("torqueloop-controller", &base, &dir.join("c.log"));
    let mut with_out = base.clone();
    with_out.extend(["--out".to_string(), dir.display().to_string()]);
    let mut sup_args = with_out.clone();
    sup_args.push("--quiet".into());
    let mut sup = spawn_quiet("torqueloop-supervisor", &sup_args, &dir.join("s.log"));
    let mut plant_args = with_out.clone();
    plant_args.push("--wait-supervisor".into());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![ctl.id(), sup.id(), plant.id()]);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    stop.store(true, Ordering::Relaxed);
    rogue.join().unwrap();
    for c in [&mut ctl, &mut sup] {
        torqueloop_rt::signal_process(c.id(), false).unwrap();
        let _ = wait_with_timeout(c, Duration::from_secs(10));
    }
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(dir.join("p.log")).unwrap_or_default()
    );
    let out = run(binary("torqueloop").args(["report", "--json"]).arg(&dir));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sent = sent.load(Ordering::Relaxed);
    assert!(sent > 100, "the rogue sent only {sent} commands");
    let j = json(&out);
    let cfg = Config::load(&config("paper-spd.toml"), &[DURATION.into()]).unwrap();
    let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
    assert_eq!(
        closed_loop_figures(&j),
        closed_loop_figures(&sim),
        "no impostor command may reach the drives"
    );
    let p = read_json_file(&dir.join("plant.json"));
    let impostors = p["impostor_commands"].as_u64().unwrap();
    assert!(impostors > 0, "{p}");
    assert!(impostors <= sent, "{p}");
    assert!(p["rejected_commands"].as_u64().unwrap() >= impostors, "{p}");
    assert_eq!(p["final_source"], 1, "{p}");
    let cycles = Csv::read(&dir.join("cycles.csv"));
    let rejected =
        (0..cycles.rows.len()).fold(0u32, |acc, i| acc | cycles.get::<u32>(i, "rejected"));
    assert_ne!(
        rejected & reject_reason::IMPOSTOR,
        0,
        "the cycle records name the impostor"
    );
    // The report counts them (the supervisor's live line shows the same count).
    assert!(j["impostor_cycles"].as_u64().unwrap() > 0, "{j}");
    assert_eq!(j["impostor_commands"], p["impostor_commands"], "{j}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn neither_hard_thread_allocates_while_a_supervisor_and_a_monitor_join_mid_run() {
    let inst = instance("bbjoin");
    let dir = temp_dir("blackboard-join");
    let common = process_args("paper-spd.toml", &inst, &["loop.duration_s=150"]);
    let out = ["--out".to_string(), dir.display().to_string()];
    let mut ctl_args = common.clone();
    ctl_args.extend(out.clone());
    let mut controller = spawn_quiet("torqueloop-controller", &ctl_args, &dir.join("c.log"));
    let mut plant_args = common.clone();
    plant_args.extend(["--mode".into(), "lockstep".into()]);
    plant_args.extend(out.clone());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![controller.id(), plant.id()]);
    // Mid-run: a supervisor, and a monitor of our own on the cycle and status services.
    std::thread::sleep(Duration::from_millis(400));
    let mut sup_args = common.clone();
    sup_args.push("--quiet".into());
    let mut supervisor = spawn_quiet("torqueloop-supervisor", &sup_args, &dir.join("s.log"));
    let _reaper2 = KillOnDrop(vec![supervisor.id()]);
    let node = torqueloop_proto::ipc::node(&inst, "monitor").unwrap();
    let cycles =
        torqueloop_proto::ipc::subscriber(&torqueloop_proto::ipc::cycle(&node, &inst).unwrap())
            .unwrap();
    let statuses =
        torqueloop_proto::ipc::subscriber(&torqueloop_proto::ipc::status(&node, &inst).unwrap())
            .unwrap();
    let (mut seen_cycles, mut seen_status) = (0u64, 0u64);
    let mid_run = plant.try_wait().unwrap().is_none();
    while plant.try_wait().unwrap().is_none() {
        while let Ok(Some(_)) = cycles.receive() {
            seen_cycles += 1;
        }
        while let Ok(Some(_)) = statuses.receive() {
            seen_status += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(mid_run, "the plant ended before the monitors joined");
    assert!(
        seen_cycles > 1000 && seen_status > 1000,
        "{seen_cycles} {seen_status}"
    );
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(dir.join("p.log")).unwrap()
    );
    for c in [&mut controller, &mut supervisor] {
        torqueloop_rt::signal_process(c.id(), false).unwrap();
        let _ = wait_with_timeout(c, Duration::from_secs(10));
    }
    let p = read_json_file(&dir.join("plant.json"));
    let c = read_json_file(&dir.join("controller.json"));
    assert_eq!(p["cycles"], 60000, "{p}");
    assert_eq!(p["loop_allocations"]["requests"], 0, "plant: {p}");
    assert_eq!(c["loop_allocations"]["requests"], 0, "controller: {c}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_wait_strategy_closes_the_loop_over_the_blackboard() {
    // hybrid is the default (the other tests); spin polls the board, event blocks on the
    // sample-ready event beside it.
    for wait in ["spin", "event"] {
        let inst = instance(&format!("bbw{wait}"));
        let wait_set = format!("ipc.wait={wait}");
        let j = lockstep_report(
            "spd",
            &inst,
            &["--set", &wait_set, "--set", "loop.duration_s=2"],
        );
        let cfg = Config::load(&config("paper-spd.toml"), &["loop.duration_s=2".into()]).unwrap();
        let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
        assert_eq!(closed_loop_figures(&j), closed_loop_figures(&sim), "{wait}");
        assert_eq!(j["deadline_misses"], 0, "{wait}");
    }
}

#[test]
fn a_plant_killed_and_started_again_is_served_on_the_boards_next_writer_generation() {
    let inst = instance("bbkp");
    let dir = temp_dir("blackboard-kill-plant");
    let common = process_args("paper-spd.toml", &inst, &[]);
    let mut controller = spawn_quiet("torqueloop-controller", &common, &dir.join("c.log"));
    let mut first_args = common.clone();
    first_args.extend(["--set".into(), "loop.duration_s=60".into()]);
    let mut first = spawn_quiet("torqueloop-plant", &first_args, &dir.join("p1.log"));
    let _reaper = KillOnDrop(vec![controller.id(), first.id()]);
    std::thread::sleep(Duration::from_millis(1500));
    assert!(first.try_wait().unwrap().is_none(), "the first plant runs");
    let _ = first.kill();
    let _ = first.wait();
    // The killed plant's claim on the sensor board's entry stays (iceoryx2 0.10): the new one
    // writes the next generation, and the controller serves it, every cycle, in lockstep.
    let mut second_args = common.clone();
    second_args
        .extend(["--set", "loop.duration_s=2", "--mode", "lockstep", "--out"].map(String::from));
    second_args.push(dir.display().to_string());
    let mut second = spawn_quiet("torqueloop-plant", &second_args, &dir.join("p2.log"));
    let _reaper2 = KillOnDrop(vec![second.id()]);
    let status = wait_with_timeout(&mut second, Duration::from_secs(60));
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(dir.join("p2.log")).unwrap_or_default()
    );
    torqueloop_rt::signal_process(controller.id(), false).unwrap();
    let _ = wait_with_timeout(&mut controller, Duration::from_secs(10));
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(p["cycles"], 800, "{p}");
    assert_eq!(p["deadline_misses"], 0, "{p}");
    let _ = std::fs::remove_dir_all(&dir);
}
