//! The closed-loop figures of a run, computed from its recorded samples only.

use crate::CycleSample;
use serde::{Deserialize, Serialize};
use torqueloop_config::MetricsSection;
use torqueloop_model::Vector;

/// The report's closed-loop figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The law's id.
    pub variant: String,
    /// Control instants recorded.
    pub cycles: u64,
    /// Ts (s).
    pub period_s: f64,
    /// √(mean ‖q̄‖²) over the samples with t in `metrics.rms_window_s` (the paper's RMS);
    /// `null` if no sample falls in the window.
    pub rms_error: Option<f64>,
    /// max |u_i| per joint (N·m).
    pub max_abs_u: [f64; 2],
    /// max |τ_i| per joint (N·m).
    pub max_abs_tau: [f64; 2],
    /// Cycles where some |u_i| ≥ T_i.
    pub saturated_cycles: u64,
    /// The time after which ‖q̄‖ stays below `metrics.settle_threshold_rad`; `null` if the last
    /// sample is still above it.
    pub settle_time_s: Option<f64>,
    /// θ̂ after the last cycle.
    pub theta_hat_final: [f64; 7],
}

/// A run whose samples cannot give figures.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// No samples at all.
    #[error("the run recorded no cycle")]
    Empty,
}

impl Metrics {
    /// The figures of `samples` (in seq order) for a law `variant` at period `period_s`.
    pub fn from_samples(
        samples: &[CycleSample],
        variant: &str,
        period_s: f64,
        torque_limit: Vector<2>,
        cfg: &MetricsSection,
    ) -> Self {
        let [t1, t2] = cfg.rms_window_s;
        let (mut sum_sq, mut n) = (0.0, 0u64);
        let mut max_abs_u = [0.0_f64; 2];
        let mut max_abs_tau = [0.0_f64; 2];
        let mut saturated_cycles = 0;
        let mut settle_time_s = Some(samples.first().map_or(0.0, |s| s.t));
        for (k, s) in samples.iter().enumerate() {
            let e2 = s.error[0] * s.error[0] + s.error[1] * s.error[1];
            if s.t >= t1 && s.t <= t2 {
                sum_sq += e2;
                n += 1;
            }
            if e2.sqrt() >= cfg.settle_threshold_rad {
                settle_time_s = samples.get(k + 1).map(|next| next.t);
            }
            let mut saturated = false;
            for i in 0..2 {
                max_abs_u[i] = max_abs_u[i].max(s.u[i].abs());
                max_abs_tau[i] = max_abs_tau[i].max(s.tau[i].abs());
                saturated |= s.u[i].is_nan() || s.u[i].abs() >= torque_limit[i];
            }
            saturated_cycles += u64::from(saturated);
        }
        Self {
            variant: variant.to_owned(),
            cycles: samples.len() as u64,
            period_s,
            rms_error: (n > 0).then(|| (sum_sq / n as f64).sqrt()),
            max_abs_u,
            max_abs_tau,
            saturated_cycles,
            settle_time_s,
            theta_hat_final: samples.last().map_or([0.0; 7], |s| s.theta_hat),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u64, e: [f64; 2], u: [f64; 2]) -> CycleSample {
        CycleSample {
            seq,
            t: seq as f64 * 0.5,
            q: [0.0; 2],
            qd: [0.0; 2],
            error: e,
            u,
            tau: [u[0].clamp(-150.0, 150.0), u[1].clamp(-15.0, 15.0)],
            theta_hat: [seq as f64; 7],
            saturated: 0,
        }
    }

    #[test]
    fn figures_come_from_the_samples() {
        // t = 0, 0.5, …, 3.0; window [1, 2] holds t = 1.0, 1.5, 2.0.
        let errors = [0.3, 0.2, 0.1, 0.04, 0.06, 0.01, 0.02];
        let samples: Vec<_> = errors
            .iter()
            .enumerate()
            .map(|(k, &e)| sample(k as u64, [e, 0.0], [k as f64 * 30.0, -(k as f64)]))
            .collect();
        let cfg = MetricsSection {
            rms_window_s: [1.0, 2.0],
            settle_threshold_rad: 0.05,
        };
        let m = Metrics::from_samples(&samples, "spd", 0.5, Vector::<2>::new(150.0, 15.0), &cfg);
        assert_eq!(m.cycles, 7);
        let rms = ((0.1f64.powi(2) + 0.04f64.powi(2) + 0.06f64.powi(2)) / 3.0).sqrt();
        assert!((m.rms_error.unwrap() - rms).abs() < 1e-15);
        // Last sample at or above 0.05 is t = 2.0 (0.06): settled from the next one, t = 2.5.
        assert_eq!(m.settle_time_s, Some(2.5));
        assert_eq!(m.max_abs_u, [180.0, 6.0]);
        assert_eq!(m.max_abs_tau, [150.0, 6.0]);
        assert_eq!(m.saturated_cycles, 2, "u1 = 150 and 180 reach T1");
        assert_eq!(m.theta_hat_final, [6.0; 7]);
    }

    #[test]
    fn unsettled_and_empty_windows_are_null() {
        let samples = vec![
            sample(0, [0.0, 0.0], [0.0; 2]),
            sample(1, [0.0, 0.2], [0.0; 2]),
        ];
        let cfg = MetricsSection {
            rms_window_s: [5.0, 6.0],
            settle_threshold_rad: 0.05,
        };
        let m = Metrics::from_samples(&samples, "spd", 0.5, Vector::<2>::new(150.0, 15.0), &cfg);
        assert_eq!(m.settle_time_s, None);
        assert_eq!(m.rms_error, None);
    }
}
