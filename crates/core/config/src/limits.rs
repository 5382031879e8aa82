//! The limits on what a configuration, a command line or a request may ask for. A value past
//! one of these cannot be carried out in any useful way and would otherwise leave a process
//! waiting for a seq that never comes (a swap "at" seq 2^64 − 2), a window no run outlives, or a
//! hold that never ends; every check that refuses one names the limit.
//!
//! Limits in seconds of loop time become cycles at the configured period:
//! [`max_schedule_ahead_cycles`] and [`max_window_cycles`].

/// How far ahead of the loop's current seq a swap or a handover may be scheduled (s of loop
/// time): one hour. A `[[swap]]` may not be later than this after the start either.
pub const MAX_SCHEDULE_AHEAD_S: f64 = 3600.0;

/// The longest handover window (s of loop time): one minute.
pub const MAX_WINDOW_S: f64 = 60.0;

/// The longest blend of a swap (cycles): 250 s at the rig's 2.5 ms.
pub const MAX_BLEND_CYCLES: u32 = 100_000;

/// The longest run (`loop.duration_s`, `--duration`): one year (365 days). 0 runs until stopped.
pub const MAX_DURATION_S: f64 = 31_536_000.0;

/// The longest timeout anywhere (configuration keys, `--timeout-s`): one hour.
pub const MAX_TIMEOUT_S: f64 = 3600.0;

/// The longest hold of the last torque before zero torque (`board.hold_periods`): one second.
pub const MAX_HOLD_S: f64 = 1.0;

/// `seconds` of loop time in cycles of `period_s`, rounded (saturating; 0 for a period that is
/// not a positive number).
pub fn cycles_in(seconds: f64, period_s: f64) -> u64 {
    if period_s > 0.0 {
        // `as` saturates: a huge quotient gives u64::MAX, NaN gives 0.
        (seconds / period_s).round() as u64
    } else {
        0
    }
}

/// [`MAX_SCHEDULE_AHEAD_S`] in cycles of `period_s`.
pub fn max_schedule_ahead_cycles(period_s: f64) -> u64 {
    cycles_in(MAX_SCHEDULE_AHEAD_S, period_s)
}

/// [`MAX_WINDOW_S`] in cycles of `period_s` (at most `u32::MAX`, the wire field's range).
pub fn max_window_cycles(period_s: f64) -> u32 {
    u32::try_from(cycles_in(MAX_WINDOW_S, period_s)).unwrap_or(u32::MAX)
}

/// [`MAX_HOLD_S`] in periods of `period_s`: round(1 / period_s), at least 1.
pub fn max_hold_periods(period_s: f64) -> u32 {
    u32::try_from(cycles_in(MAX_HOLD_S, period_s).max(1)).unwrap_or(u32::MAX)
}

/// Checks a run length given on a command line as `flag`: finite, ≥ 0 and at most
/// [`MAX_DURATION_S`]; the message says what is allowed.
pub fn check_duration_s(flag: &str, value: f64) -> Result<f64, String> {
    if value.is_finite() && (0.0..=MAX_DURATION_S).contains(&value) {
        Ok(value)
    } else {
        Err(format!(
            "{flag} must be ≥ 0 s (0 runs until stopped) and at most {MAX_DURATION_S:.0} s (one year), got {}",
            show(value)
        ))
    }
}

/// Checks a timeout given on a command line as `flag`: finite, > 0 and at most
/// [`MAX_TIMEOUT_S`]; the message says what is allowed.
pub fn check_timeout_s(flag: &str, value: f64) -> Result<f64, String> {
    if value.is_finite() && value > 0.0 && value <= MAX_TIMEOUT_S {
        Ok(value)
    } else {
        Err(format!(
            "{flag} must be a number of seconds > 0 and at most {MAX_TIMEOUT_S:.0} (one hour), got {}",
            show(value)
        ))
    }
}

/// `value` as a user would write it: `-3`, `1e30`, `NaN` (not 31 digits for 1e30).
fn show(value: f64) -> String {
    if value.is_finite() && value.abs() < 1e15 {
        format!("{value}")
    } else {
        format!("{value:?}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_in_cycles_at_the_rigs_period() {
        assert_eq!(max_schedule_ahead_cycles(0.0025), 1_440_000);
        assert_eq!(max_window_cycles(0.0025), 24_000);
        assert_eq!(max_hold_periods(0.0025), 400);
        assert_eq!(max_hold_periods(1.0), 1);
        assert_eq!(max_window_cycles(1e-12), u32::MAX, "saturates");
        assert_eq!(cycles_in(1.0, 0.0), 0);
        assert_eq!(cycles_in(1.0, f64::NAN), 0);
    }

    #[test]
    fn command_line_checks_name_the_limit() {
        assert_eq!(check_duration_s("--duration", 0.0), Ok(0.0));
        assert_eq!(
            check_duration_s("--duration", 31_536_000.0),
            Ok(31_536_000.0)
        );
        for bad in [-3.0, 1e30, f64::NAN, f64::INFINITY] {
            let e = check_duration_s("--duration", bad).unwrap_err();
            assert!(e.contains("--duration must be ≥ 0 s"), "{e}");
            assert!(e.contains("at most 31536000 s"), "{e}");
        }
        assert!(check_duration_s("--duration", -3.0)
            .unwrap_err()
            .ends_with("got -3"));
        assert!(check_duration_s("--duration", 1e30)
            .unwrap_err()
            .ends_with("got 1e30"));
        assert_eq!(check_timeout_s("--timeout-s", 3600.0), Ok(3600.0));
        for bad in [0.0, -1.0, 3600.5, 1e30, f64::NAN] {
            let e = check_timeout_s("--timeout-s", bad).unwrap_err();
            assert!(e.contains("at most 3600"), "{e}");
        }
    }
}
