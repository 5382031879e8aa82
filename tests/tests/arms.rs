//! The three processes on arms other than the paper's, from their URDF presets, every adaptive
//! variant: a lockstep run on a 6-DOF (UR5) and a 7-DOF (Panda) arm reproduces `simulate` bit
//! for bit, row by row; a realtime run at 400 Hz closes the loop within the torque limits and
//! tracks; a `[[swap]]` and a handover on the 6-DOF arm lose no cycle. Reports and recordings
//! name the joints.

use std::path::{Path, PathBuf};
use std::time::Duration;
use torqueloop_config::Config;
use torqueloop_proto::cycle_flags;
use torqueloop_system_tests::{
    binary, json, read_json_file, run, run_json, spawn_quiet, temp_dir, wait_with_timeout, Csv,
    KillOnDrop,
};

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

fn preset(arm: &str) -> PathBuf {
    torqueloop_system_tests::workspace_root()
        .join("robots")
        .join(arm)
        .join("preset.toml")
}

/// √(mean ‖q̄‖²) of the trajectory rows with t in [from, to).
fn rms(rows: &[torqueloop_cycle::CycleSample], from: f64, to: f64) -> f64 {
    let e: Vec<f64> = rows
        .iter()
        .filter(|s| s.t >= from && s.t < to)
        .map(|s| s.error[..s.joints()].iter().map(|e| e * e).sum())
        .collect();
    (e.iter().sum::<f64>() / e.len() as f64).sqrt()
}

fn lockstep(arm: &str, tag: &str, seconds: u32, sets: &[&str]) -> (PathBuf, serde_json::Value) {
    let dir = temp_dir(tag).join("run");
    let mut cmd = binary("torqueloop");
    cmd.args(["run", "--mode", "lockstep", "--json", "--quiet", "--config"])
        .arg(preset(arm))
        .args(["--duration", &seconds.to_string()])
        .args(["--set", &format!("ipc.instance={}", instance(tag))]);
    for s in sets {
        cmd.args(["--set", s]);
    }
    let j = run_json(cmd.arg("--out").arg(&dir));
    (dir, j)
}

#[test]
fn lockstep_on_six_and_seven_joint_arms_reproduces_the_offline_simulation_row_for_row() {
    let runs = [("ur5", 6), ("panda", 7)]
        .into_iter()
        .flat_map(|(arm, dof)| ["spsd", "spd", "spdhc"].map(|v| (arm, dof, v)));
    for (arm, dof, variant) in runs {
        let set = format!("controller.variant={variant}");
        let (dir, j) = lockstep(arm, &format!("ls{arm}{variant}"), 4, &[&set]);
        let cfg = Config::load(&dir.join("config.toml"), &[]).unwrap();
        let sim = torqueloop_cycle::simulate(&cfg).unwrap();
        let rows = torqueloop_report::read_trajectory_csv(&dir.join("trajectory.csv")).unwrap();
        assert_eq!(rows.len(), 1600, "{arm}");
        assert_eq!(
            rows, sim.samples,
            "{arm}: lockstep is simulate, bit for bit"
        );
        assert_eq!(j["cycles"], 1600);
        assert_eq!(j["deadline_misses"], 0, "{arm}");
        assert_eq!(j["rejected_commands"], 0, "{arm}");
        assert_eq!(j["saturated_cycles"], 0, "{arm}");
        assert_eq!(j["arm"]["dof"], dof, "{arm}");
        assert_eq!(j["arm"]["builtin"], false);
        let joints: Vec<&str> = j["arm"]["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap())
            .collect();
        assert_eq!(joints, sim.rig.joint_names(), "{arm}");
        assert_eq!(j["max_abs_u"].as_array().unwrap().len(), dof);
        // cycles.csv has a column per joint; the supervisor saw every cycle applied.
        let cycles = Csv::read(&dir.join("cycles.csv"));
        assert_eq!(cycles.rows.len(), 1600);
        assert_eq!(cycles.get::<f64>(0, &format!("q{dof}")), rows[0].q[dof - 1]);
        for i in 0..cycles.rows.len() {
            assert!(
                cycles.get::<u32>(i, "flags") & cycle_flags::APPLIED != 0,
                "{arm} row {i}"
            );
        }
        // The recorded law on the recorded samples commands the same, bit for bit; with the
        // URDF elsewhere, `--robot` names it.
        let r = run_json(binary("torqueloop").args(["replay", "--json"]).arg(&dir));
        assert_eq!(r["bit_for_bit"], true, "{arm}: {r}");
        if (arm, variant) == ("ur5", "spsd") {
            let moved = dir.parent().unwrap().join("moved.urdf");
            std::fs::copy(preset(arm).with_file_name("ur5.urdf"), &moved).unwrap();
            let r = run_json(
                binary("torqueloop")
                    .args(["replay", "--json", "--closed-loop", "--robot"])
                    .arg(&moved)
                    .arg(&dir),
            );
            assert_eq!(r["bit_for_bit"], true, "{arm} closed loop: {r}");
        }
        // The recording names the URDF's joints.
        let mcap = std::fs::read(dir.join("run.mcap")).unwrap();
        let text = String::from_utf8_lossy(&mcap);
        assert!(text.contains(&joints.join(",")), "{arm}: the arm metadata");
        let _ = std::fs::remove_dir_all(dir.parent().unwrap());
    }
}

#[test]
fn realtime_runs_on_six_and_seven_joint_arms_close_the_loop_within_their_torque_limits() {
    for (arm, variant) in [
        ("ur5", "spsd"),
        ("ur5", "spd"),
        ("ur5", "spdhc"),
        ("panda", "spsd"),
        ("panda", "spd"),
        ("panda", "spdhc"),
    ] {
        let dir = temp_dir(&format!("arm-realtime-{arm}-{variant}"));
        let j = run_json(
            binary("torqueloop")
                .args(["run", "--json", "--quiet", "--duration", "4", "--config"])
                .arg(preset(arm))
                .args(["--set", &format!("controller.variant={variant}")])
                .args([
                    "--set",
                    &format!("ipc.instance={}", instance(&format!("rt{arm}{variant}"))),
                ])
                .arg("--out")
                .arg(&dir),
        );
        assert_eq!(j["mode"], "realtime");
        assert_eq!(j["cycles"], 1600, "{arm} {variant}: 4 s at 400 Hz");
        assert_eq!(j["saturated_cycles"], 0, "{arm} {variant}: {j}");
        let misses = j["deadline_misses"].as_u64().unwrap();
        assert!(
            misses < 800,
            "{arm} {variant}: the loop closes most cycles: {misses} misses"
        );
        let cfg = Config::load(&dir.join("config.toml"), &[]).unwrap();
        let rig = torqueloop_cycle::Rig::of(&cfg).unwrap();
        let rows = torqueloop_report::read_trajectory_csv(&dir.join("trajectory.csv")).unwrap();
        assert_eq!(rows.len(), 1600);
        for s in &rows {
            for (i, t) in rig.torque_limit().iter().enumerate() {
                assert!(
                    s.tau[i].abs() <= *t,
                    "{arm} {variant}: τ{} past T at t = {}",
                    i + 1,
                    s.t
                );
            }
        }
        let (first, last) = (rms(&rows, 0.0, 1.0), rms(&rows, 3.0, 4.0));
        eprintln!("{arm} {variant} realtime: RMS ‖q̄‖ {first:.4} → {last:.5} rad, {misses} misses");
        assert!(
            last < first / 3.0,
            "{arm} {variant}: tracks: RMS ‖q̄‖ {first} over the first second, {last} over the last"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn a_scheduled_swap_on_a_six_joint_arm_loses_no_cycle_and_matches_sim() {
    let dir = temp_dir("arm-swap");
    let config = dir.join("ur5-swap.toml");
    let text = std::fs::read_to_string(preset("ur5")).unwrap().replace(
        "urdf = \"ur5.urdf\"",
        &format!(
            "urdf = \"{}\"",
            preset("ur5").with_file_name("ur5.urdf").display()
        ),
    );
    std::fs::write(
        &config,
        text + "\n[[swap]]\nat_s = 2.0\nvariant = \"spdhc\"\nblend_cycles = 20\n",
    )
    .unwrap();
    let out = dir.join("run");
    let j = run_json(
        binary("torqueloop")
            .args([
                "run",
                "--mode",
                "lockstep",
                "--json",
                "--quiet",
                "--duration",
                "4",
            ])
            .arg("--config")
            .arg(&config)
            .args(["--set", &format!("ipc.instance={}", instance("sw6"))])
            .arg("--out")
            .arg(&out),
    );
    assert_eq!(j["cycles"], 1600);
    assert_eq!(j["deadline_misses"], 0);
    let swaps = j["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 1, "{swaps:?}");
    assert_eq!(swaps[0]["effective_seq"], 800);
    assert_eq!(swaps[0]["bump"].as_array().unwrap().len(), 6);
    let cfg = Config::load(&out.join("config.toml"), &[]).unwrap();
    let sim = torqueloop_cycle::simulate(&cfg).unwrap();
    let rows = torqueloop_report::read_trajectory_csv(&out.join("trajectory.csv")).unwrap();
    assert_eq!(rows, sim.samples, "the swap at the same seq, bit for bit");
    assert_eq!(sim.swaps[0].bump.len(), 6);
    let _ = std::fs::remove_dir_all(&dir);
}

fn log(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_default()
}

#[test]
fn a_handover_on_a_six_joint_arm_is_bumpless_and_loses_no_cycle() {
    let inst = instance("ho6");
    let dir = temp_dir("arm-handover");
    let common: Vec<String> = [
        "--config".to_string(),
        preset("ur5").display().to_string(),
        "--set".into(),
        format!("ipc.instance={inst}"),
        "--set".into(),
        "loop.duration_s=40".into(),
    ]
    .into();
    let mut incumbent = spawn_quiet("torqueloop-controller", &common, &dir.join("a.log"));
    let mut standby_args = common.clone();
    standby_args.extend(["--standby", "--source-id", "2"].map(String::from));
    let mut standby = spawn_quiet("torqueloop-controller", &standby_args, &dir.join("b.log"));
    std::thread::sleep(Duration::from_millis(500));
    let mut plant_args = common.clone();
    plant_args.extend(["--mode", "lockstep", "--out"].map(String::from));
    plant_args.push(dir.display().to_string());
    let mut plant = spawn_quiet("torqueloop-plant", &plant_args, &dir.join("p.log"));
    let _reaper = KillOnDrop(vec![incumbent.id(), standby.id(), plant.id()]);

    let accepted = run(binary("torqueloop").args([
        "handover",
        "--json",
        "--instance",
        &inst,
        "--to-source",
        "2",
        "--at-seq",
        "8000",
    ]));
    assert!(
        accepted.status.success(),
        "{}\nplant: {}\nstandby: {}",
        String::from_utf8_lossy(&accepted.stderr),
        log(&dir, "p.log"),
        log(&dir, "b.log")
    );
    let h = json(&accepted);
    assert_eq!(h["effective_seq"], 8000, "{h}");
    let bump = h["bump"].as_array().unwrap();
    assert_eq!(bump.len(), 6, "{h}");
    for b in bump {
        assert!(b.as_f64().unwrap() < 1e-6, "bumpless on every joint: {h}");
    }
    let status = wait_with_timeout(&mut plant, Duration::from_secs(120));
    assert!(status.success(), "plant: {}", log(&dir, "p.log"));
    for c in [&mut incumbent, &mut standby] {
        torqueloop_rt::signal_process(c.id(), false).unwrap();
        let _ = wait_with_timeout(c, Duration::from_secs(10));
    }
    let p = read_json_file(&dir.join("plant.json"));
    assert_eq!(p["deadline_misses"], 0, "{p}");
    assert_eq!(p["final_source"], 2, "{p}");
    let rows = torqueloop_report::read_trajectory_csv(&dir.join("trajectory.csv")).unwrap();
    assert_eq!(rows.len(), 16_000, "no cycle lost");
    let _ = std::fs::remove_dir_all(&dir);
}
