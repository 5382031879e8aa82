//! Range checks. A value out of range is refused with its key, where it came from (file and
//! line, or `--set`) and what is allowed. The paper's inequalities on gains are the conditions
//! checker's job, not this module's.

use crate::limits::{
    max_hold_periods, MAX_BLEND_CYCLES, MAX_DURATION_S, MAX_SCHEDULE_AHEAD_S, MAX_TIMEOUT_S,
};
use crate::{Config, ConfigError};

/// The most valid commands a handover may ask of its new source.
const MAX_HANDOVER_MIN_VALID_CYCLES: u32 = 60_000;
use toml::de::{DeTable, DeValue};

/// The largest recording file before rotation (MiB).
const MAX_ROTATE_MIB: u64 = 1 << 20;
/// The largest compressed chunk of a recording (KiB).
/// A chunk is held in memory until written, and a reader refuses chunks over twice this.
const MAX_CHUNK_KIB: u64 = 16 * 1024;
/// The most cycle records a second the live view may send.
const MAX_LIVE_RATE_HZ: f64 = 1000.0;

/// The most stack a loop process may prefault (KiB).
const MAX_PREFAULT_STACK_KIB: u64 = 64 * 1024;

struct Checker<'a> {
    src: &'a str,
    origin: &'a str,
    overridden: &'a [String],
}

impl Checker<'_> {
    fn origin_of(&self, key: &str) -> String {
        let base = key.split('[').next().unwrap_or(key);
        if self.overridden.iter().any(|k| k == base) {
            return "--set".to_owned();
        }
        match line_of(self.src, base) {
            Some(line) => format!("{}:{line}", self.origin),
            None => format!("{} (default)", self.origin),
        }
    }

    fn fail(&self, key: &str, value: impl ToString, allowed: &str) -> ConfigError {
        ConfigError::Range {
            origin: self.origin_of(key),
            key: key.to_owned(),
            value: value.to_string(),
            allowed: allowed.to_owned(),
        }
    }

    fn finite(&self, key: &str, values: &[f64]) -> Result<(), ConfigError> {
        for (i, &v) in values.iter().enumerate() {
            if !v.is_finite() {
                let k = if values.len() > 1 {
                    format!("{key}[{i}]")
                } else {
                    key.to_owned()
                };
                return Err(self.fail(&k, v, "must be a finite number"));
            }
        }
        Ok(())
    }

    fn positive(&self, key: &str, values: &[f64]) -> Result<(), ConfigError> {
        self.finite(key, values)?;
        for (i, &v) in values.iter().enumerate() {
            if v <= 0.0 {
                let k = if values.len() > 1 {
                    format!("{key}[{i}]")
                } else {
                    key.to_owned()
                };
                return Err(self.fail(&k, v, "must be > 0"));
            }
        }
        Ok(())
    }

    /// A timeout or a length of time: finite, > 0 and at most [`MAX_TIMEOUT_S`].
    fn timeout(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if !(v.is_finite() && v > 0.0 && v <= MAX_TIMEOUT_S) {
            return Err(self.fail(
                key,
                v,
                &format!("must be a finite number of seconds > 0 and at most {MAX_TIMEOUT_S:.0} (one hour)"),
            ));
        }
        Ok(())
    }

    fn non_negative(&self, key: &str, values: &[f64]) -> Result<(), ConfigError> {
        self.finite(key, values)?;
        for (i, &v) in values.iter().enumerate() {
            if v < 0.0 {
                return Err(self.fail(&format!("{key}[{i}]"), v, "must be ≥ 0"));
            }
        }
        Ok(())
    }
}

/// The line (1-based) where `key` (dotted) is written in `src`, if it is.
pub(crate) fn line_of(src: &str, key: &str) -> Option<usize> {
    let doc = DeTable::parse(src).ok()?;
    let mut table = doc.get_ref();
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let (k, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == *part)?;
        if i + 1 == parts.len() {
            let span = k.span();
            return Some(src[..span.start.min(src.len())].matches('\n').count() + 1);
        }
        match v.get_ref() {
            DeValue::Table(t) => table = t,
            _ => return None,
        }
    }
    None
}

/// With a `[robot]` arm, the keys that describe the paper's arm are the URDF's: one given
/// anyway would be ignored, so it is refused, naming where the arm's value goes.
fn robot_keys(cfg: &Config, c: &Checker<'_>) -> Result<(), ConfigError> {
    let paper = Config::default();
    let elsewhere = |key: &str, value: String, instead: &str| {
        c.fail(
            key,
            value,
            &format!("with a [robot] arm this key is not read ({instead}): leave it out"),
        )
    };
    let joint_keys = [
        (
            "board.torque_limit",
            cfg.board.torque_limit != paper.board.torque_limit,
            format!("{:?}", cfg.board.torque_limit),
            "give robot.torque_limit, or the URDF's <limit effort> is used",
        ),
        (
            "arm.theta",
            cfg.arm.theta != paper.arm.theta,
            format!("{:?}", cfg.arm.theta),
            "the URDF's inertias are the arm",
        ),
        (
            "arm.q0",
            cfg.arm.q0 != paper.arm.q0,
            format!("{:?}", cfg.arm.q0),
            "give robot.q0",
        ),
        (
            "arm.dq0",
            cfg.arm.dq0 != paper.arm.dq0,
            format!("{:?}", cfg.arm.dq0),
            "a URDF arm starts at rest",
        ),
        (
            "arm.coulomb",
            cfg.arm.coulomb != paper.arm.coulomb,
            format!("{:?}", cfg.arm.coulomb),
            "a URDF arm has viscous friction only: robot.damping",
        ),
        (
            "trajectory",
            cfg.trajectory != paper.trajectory,
            "a [trajectory] section".to_owned(),
            "give [robot.trajectory]",
        ),
        (
            "ipc.handover_max_bump",
            cfg.ipc.handover_max_bump != paper.ipc.handover_max_bump,
            format!("{:?}", cfg.ipc.handover_max_bump),
            "a handover on a [robot] arm allows a bump of T_i / 30 on every joint, the paper's ratio",
        ),
        (
            "bounds",
            cfg.bounds != paper.bounds,
            "a [bounds] section".to_owned(),
            "the bounds of Properties 1–4 are computed from the URDF",
        ),
        (
            "controller",
            // Untouched: the default's section with another variant, or that variant's preset.
            cfg.controller
                != crate::ControllerSection {
                    variant: cfg.controller.variant,
                    ..crate::ControllerSection::default()
                }
                && cfg.controller != crate::ControllerSection::preset(cfg.controller.variant),
            "gains".to_owned(),
            "the gains are tuned for the arm by `torqueloop tune`'s rules and the [tune] knobs; only controller.variant is read",
        ),
    ];
    if let Some((key, _, value, instead)) = joint_keys.into_iter().find(|k| k.1) {
        return Err(elsewhere(key, value, instead));
    }
    if let Some(i) = cfg.swap.iter().position(|s| !s.set.is_empty()) {
        return Err(elsewhere(
            &format!("swap[{i}].set"),
            format!("{:?}", cfg.swap[i].set),
            "a swap on a [robot] arm takes its variant's tuned gains",
        ));
    }
    Ok(())
}

pub(crate) fn validate(
    cfg: &Config,
    src: &str,
    origin: &str,
    overridden: &[String],
) -> Result<(), ConfigError> {
    let c = Checker {
        src,
        origin,
        overridden,
    };
    let l = &cfg.r#loop;
    c.positive("loop.period_s", &[l.period_s])?;
    if l.period_s > 1.0 {
        return Err(c.fail("loop.period_s", l.period_s, "must be in (0, 1] s"));
    }
    let duration_ok = l.duration_s == 0.0
        || (l.duration_s.is_finite()
            && l.duration_s >= l.period_s
            && l.duration_s <= MAX_DURATION_S);
    if !duration_ok {
        return Err(c.fail(
            "loop.duration_s",
            l.duration_s,
            &format!("must be 0 (run until stopped) or from one period (loop.period_s) to {MAX_DURATION_S:.0} s (one year)"),
        ));
    }

    let b = &cfg.board;
    c.positive("board.torque_limit", &b.torque_limit)?;
    c.positive("board.full_scale_volts", &[b.full_scale_volts])?;
    if !(1..=32).contains(&b.dac_bits) {
        return Err(c.fail("board.dac_bits", b.dac_bits, "must be 1..=32"));
    }
    if !(16..=1u64 << 40).contains(&b.encoder_counts_per_rev) {
        return Err(c.fail(
            "board.encoder_counts_per_rev",
            b.encoder_counts_per_rev,
            "must be 16..=2^40",
        ));
    }
    let max_hold = max_hold_periods(l.period_s);
    if b.hold_periods > max_hold {
        return Err(c.fail(
            "board.hold_periods",
            b.hold_periods,
            &format!("must be at most {max_hold} (one second of cycles at loop.period_s = {} s): the last torque is held that long at most, then zero torque is applied", l.period_s),
        ));
    }

    let a = &cfg.arm;
    c.finite("arm.theta", &a.theta)?;
    if !cfg.robot().is_physical() {
        return Err(c.fail(
            "arm.theta",
            format!("{:?}", a.theta),
            "must be a physical arm: θ3 > 0, θ1θ3 − θ3² − θ2² > 0 (H(q) positive definite) and θ4, θ5 > 0",
        ));
    }
    c.finite("arm.q0", &a.q0)?;
    c.finite("arm.dq0", &a.dq0)?;
    for (key, v, unit) in [("arm.q0", a.q0, "rad"), ("arm.dq0", a.dq0, "rad/s")] {
        if v.iter().any(|x| x.abs() > crate::MAX_INITIAL_STATE) {
            return Err(c.fail(
                key,
                format!("{v:?}"),
                &format!("each must be within ±{} {unit}", crate::MAX_INITIAL_STATE),
            ));
        }
    }
    c.non_negative("arm.coulomb", &a.coulomb)?;
    c.positive("arm.coulomb_velocity_scale", &[a.coulomb_velocity_scale])?;
    if !(1..=1000).contains(&a.substeps) {
        return Err(c.fail("arm.substeps", a.substeps, "must be 1..=1000"));
    }

    let t = &cfg.trajectory;
    c.finite("trajectory.offset", &t.offset)?;
    c.finite("trajectory.amplitude", &t.amplitude)?;
    c.finite("trajectory.phase", &t.phase)?;
    c.non_negative("trajectory.omega", &[t.omega])?;

    let k = &cfg.controller;
    c.positive("controller.kp", &k.kp)?;
    c.positive("controller.kd", &k.kd)?;
    c.positive("controller.epsilon", &[k.epsilon])?;
    c.positive("controller.gamma", &k.gamma)?;
    c.finite("controller.phi0", &k.phi0)?;
    c.positive("controller.sat_p.bound", &k.sat_p.bound)?;
    c.positive("controller.sat_d.bound", &k.sat_d.bound)?;
    c.positive("controller.sat_0.bound", &k.sat_0.bound)?;
    c.positive("controller.sat_a.bound", &k.sat_a.bound)?;
    for (key, ratio) in [
        ("controller.sat_p.linear_ratio", k.sat_p.linear_ratio),
        ("controller.sat_d.linear_ratio", k.sat_d.linear_ratio),
        ("controller.sat_0.linear_ratio", k.sat_0.linear_ratio),
        ("controller.sat_a.linear_ratio", k.sat_a.linear_ratio),
    ] {
        if !(ratio > 0.0 && ratio <= 1.0) {
            return Err(c.fail(key, ratio, "must be in (0, 1] (L = ratio · M)"));
        }
    }
    let d = &k.de99;
    c.positive("controller.de99.lambda_p", &d.lambda_p)?;
    c.positive("controller.de99.lambda_d", &d.lambda_d)?;
    c.finite("controller.de99.theta_min", &d.theta_min)?;
    c.finite("controller.de99.theta_max", &d.theta_max)?;
    c.finite("controller.de99.theta_hat0", &d.theta_hat0)?;

    let bo = &cfg.bounds;
    c.positive("bounds.mu_min", &[bo.mu_min])?;
    c.positive("bounds.mu_max", &[bo.mu_max])?;
    if bo.mu_min > bo.mu_max {
        return Err(c.fail("bounds.mu_min", bo.mu_min, "must not exceed bounds.mu_max"));
    }
    c.non_negative("bounds.k_c", &[bo.k_c])?;
    c.positive("bounds.f_min", &[bo.f_min])?;
    c.positive("bounds.f_max", &[bo.f_max])?;
    if bo.f_min > bo.f_max {
        return Err(c.fail("bounds.f_min", bo.f_min, "must not exceed bounds.f_max"));
    }
    c.non_negative("bounds.gravity", &bo.gravity)?;

    let ipc = &cfg.ipc;
    let name_ok = !ipc.instance.is_empty()
        && ipc.instance.len() <= 40
        && ipc
            .instance
            .chars()
            .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_');
    if !name_ok {
        return Err(c.fail(
            "ipc.instance",
            format!("{:?}", ipc.instance),
            "must be 1–40 letters, digits, `-` or `_`",
        ));
    }
    if ipc.hybrid_margin_us as f64 * 1e-6 >= l.period_s {
        return Err(c.fail(
            "ipc.hybrid_margin_us",
            ipc.hybrid_margin_us,
            "must be shorter than the period",
        ));
    }
    c.timeout("ipc.lockstep_timeout_s", ipc.lockstep_timeout_s)?;
    c.timeout("ipc.startup_timeout_s", ipc.startup_timeout_s)?;
    c.positive("ipc.handover_max_bump", &ipc.handover_max_bump)?;
    if ipc.handover_min_valid_cycles > MAX_HANDOVER_MIN_VALID_CYCLES {
        return Err(c.fail(
            "ipc.handover_min_valid_cycles",
            ipc.handover_min_valid_cycles,
            &format!("must be at most {MAX_HANDOVER_MIN_VALID_CYCLES} (a minute at 1 kHz)"),
        ));
    }
    let distinct = ipc
        .sources
        .iter()
        .enumerate()
        .all(|(i, s)| !ipc.sources[..i].contains(s));
    if ipc.sources.is_empty() || ipc.sources.len() > 4 || !distinct {
        return Err(c.fail(
            "ipc.sources",
            format!("{:?}", ipc.sources),
            "must list 1 to 4 distinct source ids (the command boards the plant reads)",
        ));
    }
    if let Some(transport) = ipc.transport.as_deref().filter(|t| *t != "blackboard") {
        return Err(c.fail(
            "ipc.transport",
            format!("{transport:?}"),
            "only \"blackboard\" is accepted, the one hard path: publish-subscribe was removed from it (it carries only the fan-out to monitors, and stays a rung of `loopbench ladder`); delete the key",
        ));
    }
    if !ipc.sources.contains(&ipc.active_source) {
        return Err(c.fail(
            "ipc.sources",
            format!("{:?}", ipc.sources),
            &format!(
                "must contain ipc.active_source ({}): the plant reads only these boards",
                ipc.active_source
            ),
        ));
    }
    let p = &cfg.plant;
    if !(p.deadline_fraction > 0.0 && p.deadline_fraction < 1.0) {
        return Err(c.fail(
            "plant.deadline_fraction",
            p.deadline_fraction,
            "must be in (0, 1)",
        ));
    }
    if p.spin_margin_us as f64 * 1e-6 >= l.period_s {
        return Err(c.fail(
            "plant.spin_margin_us",
            p.spin_margin_us,
            "must be shorter than the period",
        ));
    }
    c.timeout("plant.baseline_s", p.baseline_s)?;
    if p.baseline && p.mode == crate::RunMode::Lockstep {
        return Err(c.fail(
            "plant.baseline",
            true,
            "the OS baseline measures wall-clock wake-ups: it needs plant.mode = \"realtime\"",
        ));
    }
    let rt = &cfg.rt;
    if rt.supervisor_core >= 0
        && (rt.supervisor_core == rt.plant_core || rt.supervisor_core == rt.controller_core)
    {
        return Err(c.fail(
            "rt.supervisor_core",
            rt.supervisor_core,
            "must not be a loop core (rt.plant_core, rt.controller_core): the supervisor's work never runs beside the loop",
        ));
    }
    if rt.prefault_stack_kib > MAX_PREFAULT_STACK_KIB {
        return Err(c.fail(
            "rt.prefault_stack_kib",
            rt.prefault_stack_kib,
            &format!("must be at most {MAX_PREFAULT_STACK_KIB} (64 MiB; a loop process's main thread has 8 MiB of stack by default)"),
        ));
    }
    for (key, prio) in [
        ("rt.plant_priority", cfg.rt.plant_priority),
        ("rt.controller_priority", cfg.rt.controller_priority),
    ] {
        if !(0..=99).contains(&prio) {
            return Err(c.fail(key, prio, "must be 0 (no SCHED_FIFO) or 1..=99"));
        }
    }

    for (i, s) in cfg.swap.iter().enumerate() {
        let key = format!("swap[{i}].at_s");
        let within_run = cfg.runs_until_stopped() || s.at_s < l.duration_s;
        if !(s.at_s.is_finite() && s.at_s >= 0.0 && within_run && s.at_s <= MAX_SCHEDULE_AHEAD_S) {
            return Err(c.fail(
                &key,
                s.at_s,
                &format!("must be within the run and at most {MAX_SCHEDULE_AHEAD_S:.0} s (one hour) after its start: 0 ≤ at_s < loop.duration_s"),
            ));
        }
        if s.blend_cycles > MAX_BLEND_CYCLES {
            return Err(c.fail(
                &format!("swap[{i}].blend_cycles"),
                s.blend_cycles,
                &format!("must be ≤ {MAX_BLEND_CYCLES}"),
            ));
        }
    }

    if cfg.robot.is_some() {
        robot_keys(cfg, &c)?;
    }

    let r = &cfg.record;
    if r.rotate_mib > MAX_ROTATE_MIB {
        return Err(c.fail(
            "record.rotate_mib",
            r.rotate_mib,
            &format!("must be 0 (never rotate) or at most {MAX_ROTATE_MIB} (1 TiB)"),
        ));
    }
    if r.rotate_s > MAX_DURATION_S as u64 {
        return Err(c.fail(
            "record.rotate_s",
            r.rotate_s,
            "must be 0 (never rotate) or at most a year of seconds",
        ));
    }
    if !(4..=MAX_CHUNK_KIB).contains(&r.chunk_kib) {
        return Err(c.fail(
            "record.chunk_kib",
            r.chunk_kib,
            &format!(
                "must be in 4..={MAX_CHUNK_KIB} (a chunk is held in memory until it is written)"
            ),
        ));
    }
    if r.keep_mib > 0 && (r.keep_mib > MAX_ROTATE_MIB || r.keep_mib * 1024 < 32 * r.chunk_kib) {
        return Err(c.fail(
            "record.keep_mib",
            r.keep_mib,
            &format!(
                "must be 0 (keep everything) or from {} (32 chunks of record.chunk_kib = {}; each growing file rotates at keep_mib / 32) to {MAX_ROTATE_MIB}",
                (32 * r.chunk_kib).div_ceil(1024),
                r.chunk_kib
            ),
        ));
    }
    if !(r.keep_hours.is_finite() && (0.0..=MAX_DURATION_S / 3600.0).contains(&r.keep_hours)) {
        return Err(c.fail(
            "record.keep_hours",
            r.keep_hours,
            "must be 0 (keep every part however old) or a number of hours up to a year",
        ));
    }
    let live = &cfg.live;
    if !(live.rate_hz.is_finite() && live.rate_hz > 0.0 && live.rate_hz <= MAX_LIVE_RATE_HZ) {
        return Err(c.fail(
            "live.rate_hz",
            live.rate_hz,
            &format!("must be > 0 and at most {MAX_LIVE_RATE_HZ} messages per second per channel"),
        ));
    }

    let m = &cfg.metrics;
    c.non_negative("metrics.rms_window_s", &m.rms_window_s)?;
    if m.rms_window_s[0] >= m.rms_window_s[1] {
        return Err(c.fail(
            "metrics.rms_window_s",
            format!("{:?}", m.rms_window_s),
            "must be [t1, t2] with 0 ≤ t1 < t2",
        ));
    }
    c.positive("metrics.settle_threshold_rad", &[m.settle_threshold_rad])?;
    Ok(())
}
