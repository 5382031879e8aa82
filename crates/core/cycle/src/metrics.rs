//! The closed-loop figures of a run, computed from its recorded samples only.

use crate::rig::JOINTS;
use crate::CycleSample;
use serde::{Deserialize, Serialize};
use torqueloop_config::MetricsSection;
use torqueloop_wire::MAX_PARAMS;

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
    pub max_abs_u: Vec<f64>,
    /// max |τ_i| per joint (N·m).
    pub max_abs_tau: Vec<f64>,
    /// Cycles where some |u_i| ≥ T_i.
    pub saturated_cycles: u64,
    /// The time after which ‖q̄‖ stays below `metrics.settle_threshold_rad`; `null` if the last
    /// sample is still above it.
    pub settle_time_s: Option<f64>,
    /// θ̂ after the last cycle.
    pub theta_hat_final: Vec<f64>,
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
        torque_limit: &[f64],
        cfg: &MetricsSection,
    ) -> Self {
        let mut m = MetricsAccumulator::new(torque_limit, cfg);
        for s in samples {
            m.push(s);
        }
        m.metrics(variant, period_s)
    }
}

/// [`Metrics`] computed one sample at a time, in fixed memory: what a process that runs for
/// days keeps instead of its samples.
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    window: [f64; 2],
    settle_threshold_rad: f64,
    dof: usize,
    params: usize,
    torque_limit: [f64; JOINTS],
    sum_sq: f64,
    in_window: u64,
    max_abs_u: [f64; JOINTS],
    max_abs_tau: [f64; JOINTS],
    saturated_cycles: u64,
    cycles: u64,
    first_t: Option<f64>,
    /// The last sample at or above the threshold was seen; settled from the next one.
    unsettled_at_end: bool,
    settle_time_s: Option<f64>,
    theta_hat_final: [f64; MAX_PARAMS],
}

impl MetricsAccumulator {
    /// Nothing seen yet, of an arm whose drives have the torque limits `torque_limit` (one per
    /// joint).
    pub fn new(torque_limit: &[f64], cfg: &MetricsSection) -> Self {
        let dof = torque_limit.len().min(JOINTS);
        let mut limits = [0.0; JOINTS];
        limits[..dof].copy_from_slice(&torque_limit[..dof]);
        Self {
            window: cfg.rms_window_s,
            settle_threshold_rad: cfg.settle_threshold_rad,
            dof,
            params: 0,
            torque_limit: limits,
            sum_sq: 0.0,
            in_window: 0,
            max_abs_u: [0.0; JOINTS],
            max_abs_tau: [0.0; JOINTS],
            saturated_cycles: 0,
            cycles: 0,
            first_t: None,
            unsettled_at_end: false,
            settle_time_s: None,
            theta_hat_final: [0.0; MAX_PARAMS],
        }
    }

    /// Takes the next sample (in seq order).
    pub fn push(&mut self, s: &CycleSample) {
        self.first_t.get_or_insert(s.t);
        if self.unsettled_at_end {
            // The sample after the last one above the threshold.
            self.settle_time_s = Some(s.t);
            self.unsettled_at_end = false;
        }
        let n = self.dof.min(s.joints());
        let e2 = s.error[..n].iter().fold(0.0, |sum, e| sum + e * e);
        if s.t >= self.window[0] && s.t <= self.window[1] {
            self.sum_sq += e2;
            self.in_window += 1;
        }
        if e2.sqrt() >= self.settle_threshold_rad {
            self.unsettled_at_end = true;
            self.settle_time_s = None;
        }
        let mut saturated = false;
        for i in 0..n {
            self.max_abs_u[i] = self.max_abs_u[i].max(s.u[i].abs());
            self.max_abs_tau[i] = self.max_abs_tau[i].max(s.tau[i].abs());
            saturated |= s.u[i].is_nan() || s.u[i].abs() >= self.torque_limit[i];
        }
        self.saturated_cycles += u64::from(saturated);
        self.cycles += 1;
        self.theta_hat_final = s.theta_hat;
        self.params = s.estimate().len();
    }

    /// Samples taken.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// The figures of the samples so far.
    pub fn metrics(&self, variant: &str, period_s: f64) -> Metrics {
        let settle_time_s = if self.unsettled_at_end {
            None
        } else if self.settle_time_s.is_some() {
            self.settle_time_s
        } else {
            // Never above the threshold: settled from the first sample.
            Some(self.first_t.unwrap_or(0.0))
        };
        Metrics {
            variant: variant.to_owned(),
            cycles: self.cycles,
            period_s,
            rms_error: (self.in_window > 0).then(|| (self.sum_sq / self.in_window as f64).sqrt()),
            max_abs_u: self.max_abs_u[..self.dof].to_vec(),
            max_abs_tau: self.max_abs_tau[..self.dof].to_vec(),
            saturated_cycles: self.saturated_cycles,
            settle_time_s,
            theta_hat_final: self.theta_hat_final[..self.params].to_vec(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u64, e: [f64; 2], u: [f64; 2]) -> CycleSample {
        let mut s = CycleSample::zero(2, 7);
        s.seq = seq;
        s.t = seq as f64 * 0.5;
        s.error[..2].copy_from_slice(&e);
        s.u[..2].copy_from_slice(&u);
        s.tau[..2].copy_from_slice(&[u[0].clamp(-150.0, 150.0), u[1].clamp(-15.0, 15.0)]);
        s.theta_hat[..7].copy_from_slice(&[seq as f64; 7]);
        s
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
        let m = Metrics::from_samples(&samples, "spd", 0.5, &[150.0, 15.0], &cfg);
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
        let m = Metrics::from_samples(&samples, "spd", 0.5, &[150.0, 15.0], &cfg);
        assert_eq!(m.settle_time_s, None);
        assert_eq!(m.rms_error, None);
    }
}
