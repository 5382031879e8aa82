//! `torqueloop tune` on arms from PyPI `example-robot-data`: gains that pass every condition of
//! each variant, rehearsed against the arm's model within its torque limits, on a 6-DOF and a
//! 7-DOF arm; and the conditions that no gain can meet named with what would meet them.

use std::path::{Path, PathBuf};
use torqueloop_system_tests::{binary, example_robot_data as erd, output_text, temp_dir};

/// A copy of `urdf` in `dir` with every joint's `<dynamics damping>` set to `damping`: the
/// published arms have none or almost none, and Assumption 2 needs viscous friction.
fn damped(urdf: &Path, dir: &Path, damping: f64) -> PathBuf {
    let text = std::fs::read_to_string(urdf).unwrap();
    let mut out = String::new();
    let mut rest = text.as_str();
    while let Some(at) = rest.find("damping=\"") {
        out.push_str(&rest[..at]);
        out.push_str(&format!("damping=\"{damping}\""));
        let after = &rest[at + "damping=\"".len()..];
        rest = &after[after.find('"').unwrap() + 1..];
    }
    out.push_str(rest);
    let path = dir.join(urdf.file_name().unwrap());
    std::fs::write(&path, out).unwrap();
    path
}

fn tune(args: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let out = binary("torqueloop")
        .arg("tune")
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    let text = output_text(&out);
    let json = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code(), json, text)
}

/// Tunes every variant on `robot` and rehearses it for `seconds`: every refusing condition
/// holds, |u_i| stays below T_i on every cycle, and the RMS error over the last second is under
/// a tenth of the first second's.
fn every_variant_tracks(robot: &Path, seconds: &str, extra: &[&str], dof: usize) {
    let mut arm = vec!["--robot", robot.to_str().unwrap()];
    arm.extend(extra);
    every_variant_tracks_as(&arm, seconds, dof);
}

/// [`every_variant_tracks`] for the arm that `arm` (the tune command's arguments) describes.
fn every_variant_tracks_as(arm: &[&str], seconds: &str, dof: usize) {
    let robot = arm.join(" ");
    for variant in torqueloop_control::Variant::ALL.map(|v| v.id()) {
        let mut args = vec!["--variant", variant, "--rehearse", seconds];
        args.extend(arm);
        let (code, out, text) = tune(&args);
        assert_eq!(code, Some(0), "{variant}: {text}");
        assert_eq!(out["accepted"], true);
        assert_eq!(out["dof"], dof);
        let failed: Vec<&serde_json::Value> = out["checks"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["holds"] == false && c["severity"] == "refuse")
            .collect();
        assert!(failed.is_empty(), "{variant}: {failed:?}");
        let r = &out["rehearsal"];
        let (peak, first, last) = (
            r["peak_torque_ratio"].as_f64().unwrap(),
            r["rms_error_first_second"].as_f64().unwrap(),
            r["rms_error_last_second"].as_f64().unwrap(),
        );
        eprintln!("{robot} {variant}: peak |u|/T {peak:.3}, RMS error {first:.4} → {last:.4}");
        assert!(r["diverged_at_s"].is_null(), "{variant}: {r}");
        assert!(peak < 1.0, "{variant}: |u| reached {peak} T");
        assert!(last < first / 10.0, "{variant}: {first} → {last}");
    }
}

#[test]
fn tuned_gains_pass_every_condition_and_track_a_6_dof_and_a_7_dof_arm_within_their_limits() {
    let dir = temp_dir("tune-arms");
    let ur5 = damped(&erd("ur_description/urdf/ur5_robot.urdf"), &dir, 8.0);
    // UR5 at 400 Hz: 0.15–0.25 rad RMS in the first second, at most 0.009 in the 20th.
    every_variant_tracks(&ur5, "20", &[], 6);
    // The Panda's published 87 / 12 N·m leave too little above the bounds of its gravity over
    // every angle (16b fails by 7 %), so this one runs with stronger drives. At 400 Hz: 0.21–0.28
    // rad in the first second, at most 0.003 in the 20th.
    let panda = damped(&erd("panda_description/urdf/panda.urdf"), &dir, 8.0);
    every_variant_tracks(
        &panda,
        "20",
        &[
            "--tip",
            "panda_link8",
            "--torque-limit",
            "150,150,150,150,30,30,30",
            "--omega",
            "0.5",
        ],
        7,
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The shipped arms' presets (`robots/<arm>/preset.toml`: the URDF, the drives' limits, the
/// joints' friction, a trajectory, the tune knobs the arm needs) are accepted by every variant
/// and track within the limits. UR5 at 400 Hz: 0.14–0.23 rad RMS in the first second, at most
/// 0.007 in the 10th; SO-100: 0.14–0.15 rad, at most 0.005 in the 20th.
#[test]
fn every_shipped_arms_preset_passes_every_condition_and_tracks_within_its_limits() {
    let root = torqueloop_system_tests::workspace_root();
    let ur5 = root.join("robots/ur5/preset.toml");
    every_variant_tracks_as(&["--preset", ur5.to_str().unwrap()], "10", 6);
    let so100 = root.join("robots/so100/preset.toml");
    every_variant_tracks_as(&["--preset", so100.to_str().unwrap()], "20", 6);
    let panda = root.join("robots/panda/preset.toml");
    every_variant_tracks_as(&["--preset", panda.to_str().unwrap()], "20", 7);
    // A flag overrides its preset: the SO-100 with the default γ tracks worse.
    let (code, out, text) = tune(&[
        "--preset",
        so100.to_str().unwrap(),
        "--variant",
        "spd",
        "--adaptation",
        "0.05",
        "--rehearse",
        "20",
    ]);
    assert_eq!(code, Some(0), "{text}");
    assert!(
        out["rehearsal"]["rms_error_last_second"].as_f64().unwrap() > 0.02,
        "{out}"
    );
    // A preset with a key it does not know is one line naming the file and the key.
    let dir = temp_dir("tune-preset");
    let bad = dir.join("preset.toml");
    std::fs::write(&bad, "[robot]\nurdf = \"arm.urdf\"\ntorque_limits = [1]\n").unwrap();
    let (code, _, text) = tune(&["--preset", bad.to_str().unwrap(), "--variant", "spd"]);
    assert_eq!(code, Some(2), "{text}");
    assert!(
        text.contains("preset.toml") && text.contains("torque_limits"),
        "{text}"
    );
    // A preset's limits and trajectory are its own URDF's: not to be put on another one.
    let (code, _, text) = tune(&[
        "--preset",
        ur5.to_str().unwrap(),
        "--robot",
        "other.urdf",
        "--variant",
        "spd",
    ]);
    assert_eq!(code, Some(2), "{text}");
    assert!(
        text.contains("--preset") && text.contains("--robot"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_light_wrist_whose_friction_dominates_is_rehearsed_in_enough_sub_steps_and_tracks() {
    // The xArm7's last link has H_77 = 1.4e-4 kg·m²: with 2 N·m·s/rad its time constant is
    // 70 µs, and four RK4 sub-steps a 2.5 ms period diverge. Its exact forms pass every
    // condition (its adaptive ones fail (16c) at these efforts); they track, the friction-
    // dominated joint at KP / F_ii.
    let xarm = erd("xarm_description/urdf/xarm7.urdf");
    for variant in ["spsd-exact", "spd-exact", "spdhc-exact"] {
        let (code, out, text) = tune(&[
            "--robot",
            xarm.to_str().unwrap(),
            "--variant",
            variant,
            "--damping",
            "2",
            "--omega",
            "0.3",
            "--rehearse",
            "10",
        ]);
        assert_eq!(code, Some(0), "{variant}: {text}");
        let r = &out["rehearsal"];
        assert!(r["diverged_at_s"].is_null(), "{variant}: {r}");
        assert!(r["substeps"].as_u64().unwrap() >= 30, "{variant}: {r}");
        let (first, last) = (
            r["rms_error_first_second"].as_f64().unwrap(),
            r["rms_error_last_second"].as_f64().unwrap(),
        );
        eprintln!("xarm7 {variant}: {r}");
        assert!(last < first / 100.0, "{variant}: {first} → {last}");
    }
}

#[test]
fn conditions_no_gain_can_meet_are_named_with_their_shortfall_and_remedy() {
    let ur5 = erd("ur_description/urdf/ur5_robot.urdf");
    let ur5 = ur5.to_str().unwrap();
    // The published UR5 has no viscous friction: Assumption 2 cannot hold.
    let (code, out, text) = tune(&["--robot", ur5, "--variant", "spd"]);
    assert_eq!(code, Some(1), "{text}");
    assert_eq!(out["accepted"], false);
    let a2 = out["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["id"] == "A2")
        .unwrap();
    assert_eq!(a2["holds"], false);
    assert!(a2["margin"].as_f64().unwrap() < 0.0);
    let remedy = a2["remedy"].as_str().unwrap();
    assert!(remedy.contains("<dynamics damping>"), "{remedy}");
    // Text names it too, with the arrow line.
    let text_out = binary("torqueloop")
        .args(["tune", "--robot", ur5, "--variant", "spd"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&text_out.stdout);
    assert!(text.contains("(A2) Assumption 2, Bdv < fm / kC"), "{text}");
    assert!(text.contains("no gains of these rules meet A2"), "{text}");
    // Given the friction it would need (--damping, in place of the URDF's), it is accepted.
    let (code, out, text) = tune(&["--robot", ur5, "--variant", "spd", "--damping", "8"]);
    assert_eq!(code, Some(0), "{text}");
    assert_eq!(out["bounds"]["f_min"], 8.0);
    // Torque limits too small for the trajectory: (16c) and (27), with their shortfall.
    let dir = temp_dir("tune-short");
    let damped_ur5 = damped(Path::new(ur5), &dir, 8.0);
    let (code, out, text) = tune(&[
        "--robot",
        damped_ur5.to_str().unwrap(),
        "--variant",
        "spd",
        "--torque-limit",
        "150,60,150,28,28,28",
    ]);
    assert_eq!(code, Some(1), "{text}");
    let failed: Vec<&str> = out["checks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["holds"] == false && c["severity"] == "refuse")
        .map(|c| c["id"].as_str().unwrap())
        .collect();
    assert!(
        failed.contains(&"16c") && failed.contains(&"27"),
        "{failed:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_tuning_input_gets_one_line_and_exit_2() {
    let paper = torqueloop_system_tests::workspace_root().join("robots/paper-2dof.urdf");
    let paper = paper.to_str().unwrap();
    for (args, expected) in [
        (
            vec!["--robot", paper, "--variant", "pid"],
            "unknown variant `pid`; the variants are spsd",
        ),
        (
            vec![
                "--robot",
                paper,
                "--variant",
                "spd",
                "--uncertainty",
                "0.05",
            ],
            "--uncertainty 0.05: give ρ > 0.12",
        ),
        (
            vec!["--robot", paper, "--variant", "spd", "--damping", "-1"],
            "--damping: joint 'shoulder' would have -1",
        ),
        (
            vec!["--robot", paper, "--variant", "spd", "--amplitude", "-0.5"],
            "--amplitude -0.5: give amplitudes from 0 to 10 rad or m",
        ),
        (
            vec![
                "--robot",
                paper,
                "--variant",
                "spd",
                "--torque-limit",
                "150",
            ],
            "1 torque limits are configured for an arm of 2 joints",
        ),
        (
            vec!["--robot", paper, "--variant", "spd", "--rehearse", "1e9"],
            "--rehearse 1e9: give a positive number, at most 3600 s of simulated time",
        ),
        (
            vec!["--robot", paper, "--variant", "spd", "--omega", "1e308"],
            "--omega 1e308: give a positive number, at most 1000 rad/s",
        ),
        (
            vec!["--robot", paper, "--variant", "spd", "--period", "1e-9"],
            "--period 1e-9: at least 1e-5 s",
        ),
        (
            vec!["--robot", paper, "--variant", "spd", "--amplitude", "1,2,3"],
            "--amplitude: 3 values for an arm of 2 joints (shoulder, elbow); give one per joint, or one for all",
        ),
        (
            vec!["--robot", paper, "--variant", "spd", "--damping", "1,-1"],
            "--damping: joint 'elbow' would have -1; viscous friction is from 0 to 1e4 N·m·s/rad",
        ),
        (
            vec!["--robot", paper, "--variant", "spd", "--offset", "-1"],
            "--offset: 1 value for an arm of 2 joints",
        ),
        (
            vec!["--robot", "/nonexistent.urdf", "--variant", "spd"],
            "cannot read the URDF",
        ),
    ] {
        let out = binary("torqueloop")
            .arg("tune")
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
    // An arm without effort limits is told both ways to give them.
    let dir = temp_dir("tune-effort");
    let text = std::fs::read_to_string(paper).unwrap();
    let no_effort = dir.join("no-effort.urdf");
    std::fs::write(&no_effort, text.replace("effort=\"150\"", "effort=\"0\"")).unwrap();
    let out = binary("torqueloop")
        .args([
            "tune",
            "--robot",
            no_effort.to_str().unwrap(),
            "--variant",
            "spd",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("joint 'shoulder' has no effort limit")
            && stderr.contains("or every joint's with --torque-limit T1,T2,…"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    // A trajectory that leaves a joint's limits is refused, naming the joint.
    let panda = erd("panda_description/urdf/panda.urdf");
    let out = binary("torqueloop")
        .args([
            "tune",
            "--robot",
            panda.to_str().unwrap(),
            "--tip",
            "panda_link8",
        ])
        .args([
            "--variant",
            "spd",
            "--amplitude",
            "0.3,0.3,0.3,0.3,0.3,0.3,0.3",
        ])
        .args(["--offset", "0,0,0,0,0,0,0"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("joint 'panda_joint4': the desired trajectory spans [-0.3000, 0.3000], outside its limits"),
        "{stderr}"
    );
}

#[test]
fn the_papers_urdf_tunes_for_the_papers_trajectory() {
    let paper = torqueloop_system_tests::workspace_root().join("robots/paper-2dof.urdf");
    for variant in ["spsd", "spd", "spdhc", "de99"] {
        let (code, out, text) = tune(&[
            "--robot",
            paper.to_str().unwrap(),
            "--variant",
            variant,
            // Eq. 30 exactly: qd = (π/2 + sin 1.2t, cos 1.2t).
            "--omega",
            "1.2",
            "--amplitude",
            "1",
            "--offset",
            "1.5707963267948966,0",
            "--phase",
            "0,1.5707963267948966",
            "--rehearse",
            "10",
        ]);
        assert_eq!(code, Some(0), "{variant}: {text}");
        // Assumption 2 holds from the URDF's own bounds: kC is the paper's 0.1455.
        let k_c = out["bounds"]["k_c"].as_f64().unwrap();
        assert!((k_c - 0.14549).abs() < 1e-4, "{k_c}");
        let r = &out["rehearsal"];
        assert!(r["diverged_at_s"].is_null(), "{variant}: {r}");
        assert!(
            r["peak_torque_ratio"].as_f64().unwrap() < 1.0,
            "{variant}: {r}"
        );
        // 0.10–0.24 rad RMS in the first second, at most 0.006 in the tenth.
        let (first, last) = (
            r["rms_error_first_second"].as_f64().unwrap(),
            r["rms_error_last_second"].as_f64().unwrap(),
        );
        assert!(last < first / 10.0, "{variant}: {first} → {last}");
    }
}
