//! The Python client (`clients/python`) against the Rust side: its ctypes declarations checked
//! against the layouts the compiler reports, and its example external controller driving the
//! real plant.
//!
//! They run in the tests' Python environment (`tests/python-env.sh`: a virtual environment under
//! target/ with the pinned iceoryx2 bindings); without it they fail saying so, they never skip.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;
use torqueloop_control::Variant;
use torqueloop_proto::cycle_flags;
use torqueloop_system_tests::{
    binary, process_args, read_json_file, spawn_external_run, spawn_quiet, temp_dir,
    wait_with_timeout, workspace_root, Csv, KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// The tests' Python with the client's sources first on its path, run from the workspace root.
fn python() -> Command {
    let src = workspace_root().join("clients/python/src");
    let path = match std::env::var_os("PYTHONPATH") {
        Some(old) if !old.is_empty() => {
            let mut p = src.into_os_string();
            p.push(":");
            p.push(old);
            p
        }
        _ => src.into_os_string(),
    };
    let mut c = torqueloop_system_tests::python();
    c.env("PYTHONPATH", path).current_dir(workspace_root());
    c
}

/// Fails the test (never skips it) unless the tests' Python can import `modules`.
fn require_python(modules: &str) {
    let out = python().args(["-c", &format!("import {modules}")]).output();
    match out {
        Err(e) => panic!(
            "the tests' Python cannot be started ({e}): tests/python-env.sh makes it"
        ),
        Ok(o) if !o.status.success() => panic!(
            "the tests' Python cannot import {modules}: {}\n(tests/python-env.sh installs tests/requirements.txt, the iceoryx2 bindings among them)",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Ok(_) => {}
    }
}

/// `torqueloop_proto::layouts::to_json()` plus the variant numbers of `torqueloop_control`
/// (`variants.<id>`, `variants.external`), parsed.
fn rust_layouts() -> serde_json::Value {
    let mut j: serde_json::Value =
        serde_json::from_str(&torqueloop_proto::layouts::to_json()).expect("layouts JSON parses");
    let constants = j["constants"].as_object_mut().expect("constants object");
    for v in Variant::ALL {
        constants.insert(format!("variants.{}", v.id()), v.wire_id().into());
    }
    constants.insert(
        format!("variants.{}", Variant::EXTERNAL_NAME),
        Variant::EXTERNAL_WIRE_ID.into(),
    );
    j
}

/// Runs the layout check on `layouts` written to a file in `dir`.
fn layout_check(dir: &Path, layouts: &serde_json::Value) -> Output {
    require_python("torqueloop_client");
    let file = dir.join("layouts.json");
    std::fs::write(&file, serde_json::to_string_pretty(layouts).unwrap()).unwrap();
    python()
        .args(["-m", "torqueloop_client.layout_check"])
        .arg(&file)
        .output()
        .expect("the tests' Python starts")
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn the_python_structures_and_constants_match_the_rust_layouts() {
    let dir = temp_dir("pylayout");
    let layouts = rust_layouts();
    let types = layouts["types"].as_array().unwrap().len();
    assert_eq!(types, 9, "every wire type is described");
    let out = layout_check(&dir, &layouts);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains(&format!("{types} types")),
        "{}",
        text(&out)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The check is not vacuous: a Rust layout that differs from the Python one in one offset, one
/// type name, one field's type and one constant fails it, and each difference is named.
#[test]
fn a_perturbed_rust_layout_fails_the_python_check_naming_each_difference() {
    let dir = temp_dir("pylayoutbad");
    let mut layouts = rust_layouts();
    let types = layouts["types"].as_array_mut().unwrap();
    let find = |types: &mut Vec<serde_json::Value>, name: &str| -> usize {
        types
            .iter()
            .position(|t| t["name"] == name)
            .unwrap_or_else(|| panic!("no {name} in the layouts"))
    };
    let command = find(types, "TorqueCommand");
    let seq = types[command]["fields"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|f| f["name"] == "seq")
        .unwrap();
    let offset = seq["offset"].as_u64().unwrap();
    seq["offset"] = (offset + 8).into();
    let record = find(types, "CycleRecord");
    types[record]["type_name"] = "torqueloop::CycleRecordV2".into();
    let status = find(types, "ControllerStatus");
    let gap = types[status]["fields"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|f| f["name"] == "gap")
        .unwrap();
    gap["type"] = "i32".into();
    layouts["constants"]["boards.command.max_readers"] = 5.into();
    // A constant the Rust side no longer has, which the Python side still declares.
    layouts["constants"]
        .as_object_mut()
        .unwrap()
        .remove("boards.sensor.generations")
        .expect("the sensor board's generations are a constant");

    let out = layout_check(&dir, &layouts);
    let said = text(&out);
    assert_eq!(out.status.code(), Some(1), "the check must fail: {said}");
    for expected in [
        format!("TorqueCommand.seq: offset: Rust {}, Python {offset}", offset + 8),
        "CycleRecord: type_name: Rust 'torqueloop::CycleRecordV2', Python 'torqueloop::CycleRecord'"
            .to_owned(),
        "ControllerStatus.gap: type: Rust 'i32', Python 'u32'".to_owned(),
        "constant boards.command.max_readers: Rust 5, Python 4".to_owned(),
        "constant boards.sensor.generations: Python 8, Rust has none".to_owned(),
        "5 mismatch".to_owned(),
    ] {
        assert!(said.contains(&expected), "lacks {expected:?}:\n{said}");
    }
    // Nothing else is reported: the check names what differs, not everything.
    assert_eq!(said.matches("MISMATCH").count(), 5, "{said}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The client's own unit tests (clients/python/tests: the controller's answer-once logic, the
/// wire types, the checker), which need neither iceoryx2 nor a plant.
#[test]
fn the_python_clients_unit_tests_pass() {
    require_python("torqueloop_client");
    let out = python()
        .args(["-m", "unittest", "discover", "-s", "clients/python/tests"])
        .output()
        .expect("the tests' Python starts");
    assert!(out.status.success(), "{}", text(&out));
}

/// Kills a child (the Python controller) when dropped, so a failing test leaves none behind.
struct Guard(Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            if c.try_wait().ok().flatten().is_none() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// The example controller on `inst`, its summary as JSON on stdout.
fn spawn_pd_controller(inst: &str, extra: &[&str]) -> Guard {
    let script = workspace_root().join("clients/python/examples/pd_controller.py");
    Guard(Some(
        python()
            .arg(script)
            .args(["--instance", inst, "--json"])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the tests' Python starts"),
    ))
}

/// Waits for the controller to end by itself (it does when the plant has gone); its summary.
fn pd_controller_summary(mut guard: Guard) -> serde_json::Value {
    let child = guard.0.as_mut().unwrap();
    wait_with_timeout(child, Duration::from_secs(30));
    let out = guard.0.take().unwrap().wait_with_output().unwrap();
    assert!(out.status.success(), "pd_controller.py: {}", text(&out));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "pd_controller.py printed no JSON summary ({e}): {}",
            text(&out)
        )
    })
}

/// √(mean ‖q̄‖²) of the plant's run and max ‖q̄‖ once the initial error has gone (t ≥ 2 s),
/// from its files.
fn tracking(plant_dir: &Path) -> (f64, f64) {
    let plant = read_json_file(&plant_dir.join("plant.json"));
    let rms = plant["rms_error"].as_f64().unwrap_or(f64::INFINITY);
    let rows = Csv::read(&plant_dir.join("trajectory.csv"));
    let tail = (0..rows.rows.len())
        .filter(|&i| rows.get::<f64>(i, "t") >= 2.0)
        .map(|i| rows.get::<f64>(i, "e1").hypot(rows.get::<f64>(i, "e2")))
        .fold(0.0, f64::max);
    (rms, tail)
}

/// What a working controller achieves on the paper's arm (it reaches about 0.002 rad RMS and
/// 0.003 rad max); a controller with a wrong sign, no torque or another time base is off by a
/// large fraction of a radian.
const RMS_LIMIT: f64 = 0.005;
const TAIL_LIMIT: f64 = 0.01;

/// A hand-started plant of the default configuration (the blackboard hard path), in lockstep.
fn lockstep_plant(inst: &str) -> Vec<String> {
    process_args("paper-spd.toml", inst, &["plant.mode=lockstep"])
}

#[test]
fn the_python_pd_controller_drives_the_lockstep_plant_as_an_external_law() {
    require_python("iceoryx2, torqueloop_client");
    let inst = instance("pyctl");
    let dir = temp_dir("pyctl");
    let common = lockstep_plant(&inst);
    // The supervisor first: the plant waits for it (--wait-supervisor), so it sees every cycle.
    let sup_out = std::fs::File::create(dir.join("supervisor.out")).unwrap();
    let mut sup_args = common.clone();
    sup_args.extend(["--out".into(), dir.join("sup").display().to_string()]);
    let mut sup = binary("torqueloop-supervisor")
        .args(&sup_args)
        .stdin(Stdio::null())
        .stdout(sup_out)
        .stderr(std::fs::File::create(dir.join("supervisor.log")).unwrap())
        .spawn()
        .unwrap();
    let _kill = KillOnDrop(vec![sup.id()]);
    // The Python controller before the plant: it creates the sensor and command services, and
    // the plant must accept them (same limits as its own).
    let controller = spawn_pd_controller(&inst, &[]);
    std::thread::sleep(Duration::from_millis(300));
    let mut plant_args = common.clone();
    plant_args.extend([
        "--wait-supervisor".into(),
        "--out".into(),
        dir.join("plant").display().to_string(),
    ]);
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("plant.log"));
    let _kill_plant = KillOnDrop(vec![plant.id()]);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    assert!(
        status.success(),
        "plant: {}",
        std::fs::read_to_string(dir.join("plant.log")).unwrap()
    );
    let summary = pd_controller_summary(controller);
    // The supervisor prints its live line once a second: let it print one after the last
    // record, then stop it (SIGINT: it writes its files and exits).
    std::thread::sleep(Duration::from_millis(1500));
    torqueloop_rt::signal_process(sup.id(), true).unwrap();
    let sup_status = wait_with_timeout(&mut sup, Duration::from_secs(15));
    assert!(
        sup_status.success(),
        "supervisor: {}",
        std::fs::read_to_string(dir.join("supervisor.log")).unwrap()
    );

    // Every cycle applied, from source 1, nothing refused, held or at safe torque.
    let p = read_json_file(&dir.join("plant/plant.json"));
    assert_eq!(p["complete"], true, "{p}");
    assert_eq!(p["mode"], "lockstep", "{p}");
    assert_eq!(p["cycles"], 4000, "{p}");
    for zero in [
        "deadline_misses",
        "rejected_commands",
        "impostor_commands",
        "held_cycles",
        "safe_torque_cycles",
    ] {
        assert_eq!(p[zero], 0, "{zero}: {p}");
    }
    assert_eq!(p["final_source"], 1, "{p}");
    // The controller answered each seq once, 0 … 3999, and stopped when the plant did.
    assert_eq!(summary["answered"], 4000, "{summary}");
    assert_eq!(summary["first_seq"], 0, "{summary}");
    assert_eq!(summary["last_seq"], 3999, "{summary}");
    assert_eq!(summary["ended"], "plant gone", "{summary}");
    // It tracks: a working law on the right time base (t = seq · Ts).
    let (rms, tail) = tracking(&dir.join("plant"));
    assert!(rms < RMS_LIMIT, "RMS ‖q̄‖ {rms} rad ≥ {RMS_LIMIT}");
    assert!(
        tail < TAIL_LIMIT,
        "max ‖q̄‖ after 2 s {tail} rad ≥ {TAIL_LIMIT}"
    );
    // Every record the supervisor got says: applied, from the external law.
    let cycles = Csv::read(&dir.join("sup/cycles.csv"));
    assert_eq!(cycles.rows.len(), 4000);
    let external = u32::from(Variant::EXTERNAL_WIRE_ID);
    for i in 0..cycles.rows.len() {
        assert_eq!(cycles.get::<u32>(i, "variant"), external, "row {i}");
        let flags: u32 = cycles.get(i, "flags");
        assert_ne!(flags & cycle_flags::APPLIED, 0, "row {i}: flags {flags:#x}");
    }
    // …and the supervisor names the law "external", not "—".
    let live = std::fs::read_to_string(dir.join("supervisor.out")).unwrap();
    let lines: Vec<&str> = live.lines().filter(|l| l.starts_with("T+")).collect();
    assert!(!lines.is_empty(), "no live line: {live}");
    assert!(
        lines.last().unwrap().contains(Variant::EXTERNAL_NAME),
        "the live line does not name the external law: {live}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A status is optional for an external law (docs/protocol.md): a controller that publishes
/// none drives the plant all the same, started before the plant (the services it needs do
/// not exist yet: it creates them), and the plant's stop does not wait on a status that never
/// comes for longer than its tail wait.
#[test]
fn an_external_law_that_publishes_no_status_drives_the_plant_all_the_same() {
    require_python("iceoryx2, torqueloop_client");
    let inst = instance("nostatus");
    let dir = temp_dir("nostatus");
    let controller = spawn_pd_controller(&inst, &["--no-status"]);
    std::thread::sleep(Duration::from_millis(300));
    let mut plant_args = lockstep_plant(&inst);
    plant_args.extend(["--out".into(), dir.join("plant").display().to_string()]);
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("plant.log"));
    let _kill_plant = KillOnDrop(vec![plant.id()]);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    assert!(
        status.success(),
        "plant: {}",
        std::fs::read_to_string(dir.join("plant.log")).unwrap()
    );
    let summary = pd_controller_summary(controller);
    assert_eq!(summary["answered"], 4000, "{summary}");
    let p = read_json_file(&dir.join("plant/plant.json"));
    assert_eq!(p["cycles"], 4000, "{p}");
    assert_eq!(p["rejected_commands"], 0, "{p}");
    assert_eq!(p["safe_torque_cycles"], 0, "{p}");
    assert_eq!(p["sources"][0]["applied"], 4000, "{p}");
    let (rms, tail) = tracking(&dir.join("plant"));
    assert!(
        rms < RMS_LIMIT && tail < TAIL_LIMIT,
        "rms {rms}, tail {tail}"
    );
    // The recording has no status channel (nothing claims a status), and no command channel
    // (each command was applied, so it is its cycle); the cycles carry the law's θ̂, which
    // nothing else records for a law that publishes no status: this PD has no estimate
    // (`params` 0), so each cycle records an empty one, not eight or 88 zeros.
    let topics = python()
        .args([
            "-c",
            "import sys; from mcap.reader import make_reader\n\
             from mcap_protobuf.decoder import DecoderFactory\n\
             r = make_reader(open(sys.argv[1], 'rb'), decoder_factories=[DecoderFactory()])\n\
             print(' '.join(sorted(c.topic for c in r.get_summary().channels.values())))\n\
             print(sorted({len(m.theta_hat) for _, c, _, m in r.iter_decoded_messages() \
             if c.topic == '/cycle'}))",
        ])
        .arg(dir.join("plant/run.mcap"))
        .output()
        .unwrap();
    let topics = String::from_utf8_lossy(&topics.stdout).into_owned();
    assert!(!topics.contains("command"), "{topics}");
    assert!(!topics.contains("status"), "{topics}");
    assert!(topics.ends_with("[0]\n"), "{topics}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The tracking bounds above tell a working controller from a broken one: the same law on
/// another time base (t = seq · 2Ts instead of seq · Ts) is applied cycle after cycle, yet
/// fails them.
#[test]
fn a_python_controller_on_the_wrong_time_base_fails_the_tracking_bounds() {
    require_python("iceoryx2, torqueloop_client");
    let inst = instance("pyts");
    let dir = temp_dir("pyts");
    let mut plant_args = lockstep_plant(&inst);
    plant_args.extend(["--out".into(), dir.display().to_string()]);
    // The plant first this time: the controller opens the services the plant created.
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("plant.log"));
    let _kill = KillOnDrop(vec![plant.id()]);
    std::thread::sleep(Duration::from_millis(300));
    let controller = spawn_pd_controller(&inst, &["--period-s", "0.005"]);
    let status = wait_with_timeout(&mut plant, Duration::from_secs(60));
    assert!(
        status.success(),
        "plant: {}",
        std::fs::read_to_string(dir.join("plant.log")).unwrap()
    );
    let summary = pd_controller_summary(controller);
    assert_eq!(summary["answered"], 4000, "{summary}");
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(p["rejected_commands"], 0, "{p}");
    let (rms, tail) = tracking(&dir);
    assert!(
        rms > RMS_LIMIT && tail > TAIL_LIMIT,
        "a law on the wrong time base passed the bounds: RMS {rms}, max after 2 s {tail}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The Python external controller in real time on the built-in default configuration, as a
/// user runs it: `torqueloop run --controller external` (plant, supervisor, recording; the
/// plant waits on the active source's plain board) and the example beside it. Python polls the
/// board from an unpinned, non-RT process, so a few deadlines may be missed on this host (each
/// one held); the run must still be applied throughout, track, and end cleanly.
#[test]
fn the_python_pd_controller_drives_the_default_plant_in_real_time() {
    require_python("iceoryx2, torqueloop_client");
    let inst = instance("pyrt");
    let dir = temp_dir("pyrt");
    let out_dir = dir.join("run");
    let launcher = spawn_external_run(&inst, "realtime", 3, &out_dir);
    let mut launcher = Guard(Some(launcher));
    let controller = spawn_pd_controller(&inst, &[]);
    let summary = pd_controller_summary(controller);
    let child = launcher.0.as_mut().unwrap();
    wait_with_timeout(child, Duration::from_secs(60));
    let out = launcher.0.take().unwrap().wait_with_output().unwrap();
    assert!(out.status.success(), "torqueloop run: {}", text(&out));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["cycles"], 1200, "{report}");
    assert_eq!(report["variant"], "external", "{report}");
    assert_eq!(report["external_sources"], serde_json::json!([1]));
    // How many deadlines an unpinned Python process on a shared 2-core host meets is the host's
    // business (alone: ~1 % missed; beside the rest of the suite: up to ~8 %, a few cycles at
    // safe torque); that its law drives the arm, on the right time base, is ours.
    let applied = report["sources"][0]["applied"].as_u64().unwrap();
    assert!(
        applied >= 600,
        "the Python law was applied on only {applied} of 1200 cycles: {report}"
    );
    assert_eq!(report["ended_in_control"], true, "{report}");
    assert!(
        summary["answered"].as_u64().unwrap() >= applied,
        "{summary}"
    );
    let (rms, tail) = tracking(&out_dir);
    assert!(
        rms < 2.0 * RMS_LIMIT,
        "RMS ‖q̄‖ {rms} rad ≥ {}",
        2.0 * RMS_LIMIT
    );
    assert!(
        tail < 2.0 * TAIL_LIMIT,
        "max ‖q̄‖ after 2 s {tail} rad ≥ {}",
        2.0 * TAIL_LIMIT
    );
    let _ = std::fs::remove_dir_all(&dir);
}
