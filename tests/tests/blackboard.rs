//! The hard path over iceoryx2's blackboard pattern (`ipc.transport = "blackboard"`): the same
//! loop, the same figures, the same handover, a board per command source.

use std::time::Duration;
use torqueloop_config::Config;
use torqueloop_system_tests::{
    binary, config, json, process_args, read_json_file, run, spawn_quiet, temp_dir,
    wait_with_timeout, KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

const BLACKBOARD: &str = "ipc.transport=blackboard";

fn figures(j: &serde_json::Value) -> Vec<serde_json::Value> {
    [
        "rms_error",
        "max_abs_u",
        "max_abs_tau",
        "settle_time_s",
        "theta_hat_final",
        "cycles",
        "saturated_cycles",
    ]
    .iter()
    .map(|k| j[k].clone())
    .collect()
}

#[test]
fn lockstep_over_the_blackboard_reproduces_the_offline_simulation_bit_for_bit() {
    for preset in ["spd", "spdhc"] {
        let inst = instance(&format!("bb{preset}"));
        let out = run(binary("torqueloop")
            .args(["run", "--mode", "lockstep", "--json", "--quiet", "--config"])
            .arg(config(&format!("paper-{preset}.toml")))
            .args([
                "--set",
                &format!("ipc.instance={inst}"),
                "--set",
                BLACKBOARD,
            ]));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let j = json(&out);
        let cfg = Config::load(&config(&format!("paper-{preset}.toml")), &[]).unwrap();
        let sim = serde_json::to_value(torqueloop_cycle::simulate(&cfg).unwrap().metrics).unwrap();
        assert_eq!(figures(&j), figures(&sim), "{preset}");
        assert_eq!(j["deadline_misses"], 0, "{preset}");
        assert_eq!(j["rejected_commands"], 0, "{preset}");
        // The hops allocate nothing, and the plant's cycle records leave from its recorder
        // thread: its hard thread asks for no memory at all. What is left is the controller's
        // status, published per cycle over pub/sub (one loan).
        let a = &j["loop_allocations"];
        assert_eq!(a["plant"]["requests"], 0, "{preset}: {a}");
        assert_eq!(a["controller"]["requests"], 3999, "{preset}: {a}");
        assert_eq!(a["controller"]["system"], 0, "{preset}: {a}");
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
        .args([
            "--set",
            &format!("ipc.instance={inst}"),
            "--set",
            BLACKBOARD,
        ]));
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

#[test]
fn a_handover_over_the_blackboard_goes_to_the_standbys_board_at_its_seq() {
    let inst = instance("bbho");
    let dir = temp_dir("blackboard-handover");
    let common = process_args(
        "paper-spd.toml",
        &inst,
        &["loop.duration_s=200", BLACKBOARD],
    );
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
