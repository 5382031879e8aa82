//! The paper's laws on arms other than its own, closed loop through the same drivers as the
//! processes (`simulate`): every adaptive variant, with the gains tuned for the arm, keeps
//! |u_i| < T_i on every cycle (so the drives never clip it) and tracks — the error over the
//! last second a small fraction of the first second's — on the shipped 6-DOF UR5 and 7-DOF
//! Panda presets (robots/*/preset.toml). A bad `[robot]` gets one clear line.

use std::path::PathBuf;
use torqueloop_config::Config;
use torqueloop_cycle::{simulate, CycleSample, Rig, SimRun};

fn preset(arm: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../../robots/{arm}/preset.toml"))
}

fn run(arm: &str, overrides: &[&str]) -> (Config, SimRun) {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let cfg = Config::load(&preset(arm), &overrides).unwrap_or_else(|e| panic!("{arm}: {e}"));
    let run = simulate(&cfg).unwrap_or_else(|e| panic!("{arm} {overrides:?}: {e}"));
    (cfg, run)
}

/// √(mean ‖q̄‖²) over the samples with t in [from, to).
fn rms(samples: &[CycleSample], from: f64, to: f64) -> f64 {
    let in_window: Vec<f64> = samples
        .iter()
        .filter(|s| s.t >= from && s.t < to)
        .map(|s| s.error[..s.joints()].iter().map(|e| e * e).sum::<f64>())
        .collect();
    (in_window.iter().sum::<f64>() / in_window.len() as f64).sqrt()
}

fn bounded_and_tracking(arm: &str, dof: usize, seconds: f64) {
    for variant in ["spsd", "spd", "spdhc"] {
        let duration = format!("loop.duration_s={seconds}");
        let (_, run) = run(arm, &[&format!("controller.variant={variant}"), &duration]);
        let rig = &run.rig;
        assert_eq!((rig.dof(), rig.params()), (dof, 11 * dof), "{arm}");
        assert_eq!(run.samples.len() as f64, seconds * 400.0, "{arm} {variant}");
        let limits = rig.torque_limit();
        let mut peak: f64 = 0.0;
        for s in &run.samples {
            assert_eq!((s.joints(), s.estimate().len()), (dof, 11 * dof));
            for (i, t) in limits.iter().enumerate() {
                let share = s.u[i].abs() / t;
                assert!(
                    share < 1.0,
                    "{arm} {variant}: |u{}| = {} ≥ T = {t} at t = {}",
                    i + 1,
                    s.u[i].abs(),
                    s.t
                );
                assert!(s.tau[i].abs() <= *t, "{arm} {variant}: τ past T");
                peak = peak.max(share);
            }
            assert!(s.error[dof..].iter().all(|e| *e == 0.0), "beyond the arm");
        }
        assert_eq!(run.metrics.saturated_cycles, 0, "{arm} {variant}");
        let (first, last) = (
            rms(&run.samples, 0.0, 1.0),
            rms(&run.samples, seconds - 1.0, seconds),
        );
        eprintln!("{arm} {variant}: peak |u|/T {peak:.3}, RMS ‖q̄‖ {first:.4} → {last:.5} rad");
        assert!(
            last < first / 10.0,
            "{arm} {variant}: RMS ‖q̄‖ {first} over the first second, {last} over the last"
        );
        assert_eq!(run.metrics.max_abs_u.len(), dof);
        assert_eq!(run.metrics.theta_hat_final.len(), 11 * dof);
    }
}

#[test]
fn every_adaptive_variant_tracks_the_ur5_within_its_torque_limits() {
    bounded_and_tracking("ur5", 6, 10.0);
}

#[test]
fn every_adaptive_variant_tracks_the_panda_within_its_torque_limits() {
    bounded_and_tracking("panda", 7, 20.0);
}

/// The paper's arm from its URDF is the same arm: its simulation follows the paper's
/// figures' shape (bounded, tracking) with the tuned gains, on 22 parameters.
#[test]
fn the_paper_arm_from_its_urdf_runs_with_tuned_gains() {
    let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../robots/paper-2dof.urdf");
    let cfg = Config::builtin(&[])
        .unwrap()
        .with_robot(&urdf, None)
        .unwrap();
    let run = simulate(&cfg).unwrap();
    assert_eq!((run.rig.dof(), run.rig.params()), (2, 22));
    assert_eq!(run.rig.joint_names(), ["shoulder", "elbow"]);
    assert_eq!(run.metrics.saturated_cycles, 0);
    assert!(rms(&run.samples, 9.0, 10.0) < rms(&run.samples, 0.0, 1.0) / 10.0);
}

#[test]
fn a_bad_robot_section_is_one_clear_line() {
    let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../robots/ur5/ur5.urdf");
    let ur5 = |set: &[&str]| {
        let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        Config::builtin(&set).and_then(|c| c.with_robot(&urdf, None))
    };
    // The paper's per-joint keys are not the URDF arm's.
    let e = ur5(&["board.torque_limit=[100,10]"])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`board.torque_limit`") && e.contains("give robot.torque_limit"),
        "{e}"
    );
    let e = ur5(&["controller.kp=[1,1]"]).unwrap_err().to_string();
    assert!(e.contains("`controller`") && e.contains("tuned"), "{e}");
    let e = ur5(&["ipc.handover_max_bump=[1,1]"])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`ipc.handover_max_bump`") && e.contains("T_i / 30"),
        "{e}"
    );
    // A variant alone is fine.
    assert!(ur5(&["controller.variant=spsd"]).is_ok());

    let rig = |cfg: Config| Rig::of(&cfg).map(|_| ()).unwrap_err().to_string();
    let mut cfg = ur5(&[]).unwrap();
    cfg.robot.as_mut().unwrap().torque_limit = Some(vec![1.0; 5]);
    let e = rig(cfg);
    assert!(
        e.contains("ur5.urdf") && e.contains("5 torque limits") && e.contains("6 joints"),
        "{e}"
    );
    let mut cfg = ur5(&[]).unwrap();
    cfg.robot.as_mut().unwrap().trajectory.amplitude = Some(vec![0.3, 0.3]);
    let e = rig(cfg);
    assert!(
        e.contains("robot.trajectory.amplitude: 2 values for an arm of 6 joints"),
        "{e}"
    );
    let mut cfg = ur5(&[]).unwrap();
    cfg.robot.as_mut().unwrap().q0 = Some(vec![f64::NAN; 6]);
    assert!(rig(cfg).contains("robot.q0 holds NaN"));
    let mut cfg = ur5(&[]).unwrap();
    cfg.robot.as_mut().unwrap().urdf = "/nonexistent/arm.urdf".into();
    let e = rig(cfg);
    assert!(
        e.contains("/nonexistent/arm.urdf") && e.contains("cannot read the URDF"),
        "{e}"
    );
    // Without damping the UR5 cannot meet Assumption 2: the run is refused, naming it.
    let e = simulate(&ur5(&[]).unwrap()).unwrap_err().to_string();
    assert!(e.contains("refused"), "{e}");
}
