//! Variant swaps in the offline loop (the same `Swapper` the controller process runs): at the
//! requested seq, bumpless, blended when asked, and checked against the paper's conditions.

use std::path::PathBuf;
use torqueloop_config::Config;
use torqueloop_cycle::simulate;

fn preset(v: &str) -> String {
    std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../../configs/paper-{v}.toml")),
    )
    .unwrap()
}

fn config(schedule: &str) -> Config {
    Config::from_toml_str(&format!("{}\n{schedule}", preset("spd")), "test", &[]).unwrap()
}

const THROUGH_ALL: &str = r#"
[[swap]]
at_s = 3.0
variant = "spdhc"
[[swap]]
at_s = 5.0
variant = "spsd"
[[swap]]
at_s = 7.0
variant = "de99"
[[swap]]
at_s = 8.5
variant = "spd"
"#;

#[test]
fn a_schedule_through_all_four_variants_swaps_at_the_requested_seq_and_keeps_tracking() {
    let cfg = config(THROUGH_ALL);
    let run = simulate(&cfg).unwrap();
    let seqs: Vec<(u64, u64, &str)> = run
        .swaps
        .iter()
        .map(|s| (s.requested_seq, s.effective_seq, s.variant))
        .collect();
    assert_eq!(
        seqs,
        [
            (1200, 1200, "spdhc"),
            (2000, 2000, "spsd"),
            (2800, 2800, "de99"),
            (3400, 3400, "spd")
        ]
    );
    assert!(run
        .swaps
        .iter()
        .all(|s| s.latency_cycles == 0 && s.refused.is_none()));
    assert_eq!(
        run.metrics.saturated_cycles, 0,
        "the torque bound holds on every cycle"
    );
    for s in &run.samples {
        assert!(s.u[0].abs() < 150.0 && s.u[1].abs() < 15.0, "t = {}", s.t);
    }
    assert!(
        run.metrics.rms_error.unwrap() < 0.01,
        "{:?}",
        run.metrics.rms_error
    );
    assert!(
        run.samples[1200..]
            .iter()
            .all(|s| s.error[0].hypot(s.error[1]) < 0.05),
        "keeps tracking"
    );
    // Bumpless: the estimates carry over, so u moves by a fraction of a newton-metre.
    for s in &run.swaps {
        assert!(s.bump[0] < 2.0 && s.bump[1] < 0.5, "{s:?}");
    }
    // Deterministic.
    let again = simulate(&cfg).unwrap();
    assert_eq!(run.samples, again.samples);
    assert_eq!(run.swaps, again.swaps);
}

#[test]
fn the_estimates_are_continuous_across_a_swap() {
    let run = simulate(&config("[[swap]]\nat_s = 4.0\nvariant = \"spsd\"\n")).unwrap();
    let k = run.swaps[0].effective_seq as usize;
    let (before, after) = (run.samples[k - 1].theta_hat, run.samples[k].theta_hat);
    for j in 0..7 {
        // One adaptation step apart, not a jump back to φ(0).
        assert!(
            (after[j] - before[j]).abs() < 1e-2,
            "θ̂{} {} → {}",
            j + 1,
            before[j],
            after[j]
        );
    }
    assert!(run.swaps[0].estimate_jump < 1e-6);
}

fn max_step(u: &[[f64; 2]], joint: usize) -> f64 {
    u.windows(2)
        .map(|w| (w[1][joint] - w[0][joint]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn blending_bounds_the_per_cycle_change_of_u() {
    // On the ideal board (smooth u), SPD+ → De99 at 7 s: a real bump, De99's terms being
    // built on the desired trajectory's regressor.
    let swap = "[[swap]]\nat_s = 7.0\nvariant = \"de99\"\n";
    let ideal = |extra: &str| {
        let mut c = config(&format!("{swap}{extra}"));
        c.board.ideal = true;
        c
    };
    let sharp = simulate(&ideal("")).unwrap();
    let n = 50u32;
    let blended = simulate(&ideal(&format!("blend_cycles = {n}\n"))).unwrap();
    let k = sharp.swaps[0].effective_seq as usize;
    let bump = sharp.swaps[0].bump;
    assert_eq!(
        blended.swaps[0].bump, bump,
        "the same switching cycle, the same bump"
    );
    let u = |r: &torqueloop_cycle::SimRun, a: usize, b: usize| -> Vec<[f64; 2]> {
        r.samples[a..b].iter().map(|s| [s.u[0], s.u[1]]).collect()
    };
    for (joint, &joint_bump) in bump.iter().enumerate() {
        // The loop's own per-cycle change of u, well before the swap.
        let normal = max_step(&u(&sharp, k - 400, k - 1), joint);
        let during = max_step(&u(&blended, k - 1, k + n as usize + 1), joint);
        let bound = joint_bump / f64::from(n) + 2.0 * normal;
        assert!(
            during <= bound,
            "joint {}: per-cycle change {during} during the blend exceeds {bound}",
            joint + 1
        );
        let unblended = max_step(&u(&sharp, k - 1, k + 1), joint);
        assert!(
            unblended > during,
            "joint {}: blending made the swap smoother: {unblended} vs {during}",
            joint + 1
        );
    }
}

#[test]
fn a_scheduled_swap_that_breaks_the_conditions_is_refused_at_start_up() {
    let cfg = config(
        "[[swap]]\nat_s = 2.0\nvariant = \"spsd\"\nset = [\"controller.sat_p.bound=[60, 4]\"]\n",
    );
    let err = simulate(&cfg).unwrap_err().to_string();
    assert!(
        err.contains("swap[0] (at 2 s to spsd)") && err.contains("(25) MP1 + MD1 < T1"),
        "{err}"
    );
    let cfg = config("[[swap]]\nat_s = 2.0\nvariant = \"spsd\"\nset = [\"board.ideal=true\"]\n");
    let err = simulate(&cfg).unwrap_err().to_string();
    assert!(err.contains("a swap changes the law only"), "{err}");
    let bad = Config::from_toml_str(
        &format!(
            "{}\n[[swap]]\nat_s = 2.0\nvariant = \"pid\"\n",
            preset("spd")
        ),
        "test",
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(bad.contains("unknown variant `pid`"), "{bad}");
    let late = Config::from_toml_str(
        &format!(
            "{}\n[[swap]]\nat_s = 20.0\nvariant = \"spsd\"\n",
            preset("spd")
        ),
        "test",
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(
        late.contains("swap[0].at_s") && late.contains("within the run"),
        "{late}"
    );
}
