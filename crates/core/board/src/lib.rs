//! Emulation of the rig's DSP board: the analog torque interface and the encoders.
//!
//! On the paper's rig the control law writes a voltage to each drive, which runs in torque mode
//! with a gain `Kt = T / 10 V`; the DAC clamps at ±10 V, so the torque that reaches the arm is
//! `τ = T sat(u / T)` (eq. 2) — saturation emerges from the board, it is not computed. Positions
//! come from incremental encoders; velocity is either the exact one (an idealisation) or the
//! backward difference of encoder positions, as a DSP without tachometers computes it.
//!
//! `BoardConfig::ideal` turns every quantisation off and passes the exact velocity.
//!
//! Pure: no I/O, no allocation, no `unsafe`.
//!
//! # Example
//!
//! ```
//! use torqueloop_board::{Board, BoardConfig};
//! use nalgebra::SVector;
//!
//! let mut board = Board::new(BoardConfig::paper(), 0.0025);
//! let out = board.drive(&SVector::<f64, 2>::new(200.0, -3.0));
//! assert_eq!(out.tau[0], 150.0); // clamped at +10 V
//! assert_eq!(out.saturated, 0b01); // joint 1 asked for more than T1
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]

use nalgebra::SVector;

type Vector<const N: usize> = SVector<f64, N>;

/// Where the velocity the controller sees comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VelocitySource {
    /// The arm's true velocity (no sensor).
    Exact,
    /// (q_k − q_{k−1}) / Ts of encoder positions; zero on the first sample.
    BackwardDifference,
}

/// The board's settings, per joint where it matters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardConfig<const N: usize> {
    /// T_i, the drives' torque limits (N·m) reached at full-scale voltage.
    pub torque_limit: Vector<N>,
    /// Full-scale DAC output (V); the drive gain is `Kt = T / full_scale_volts`.
    pub full_scale_volts: f64,
    /// DAC resolution over [−full_scale, +full_scale].
    pub dac_bits: u32,
    /// Encoder counts per revolution.
    pub encoder_counts_per_rev: u64,
    /// Velocity source.
    pub velocity: VelocitySource,
    /// No quantisation anywhere and exact velocity.
    pub ideal: bool,
}

impl BoardConfig<2> {
    /// The paper's rig: T = (150, 15) N·m, ±10 V, 16-bit DAC, 1,024,000 counts/rev, differenced
    /// velocity.
    pub fn paper() -> Self {
        Self {
            torque_limit: Vector::<2>::new(150.0, 15.0),
            full_scale_volts: 10.0,
            dac_bits: 16,
            encoder_counts_per_rev: 1_024_000,
            velocity: VelocitySource::BackwardDifference,
            ideal: false,
        }
    }
}

/// What the encoders and velocity estimate give at one sample instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement<const N: usize> {
    /// Measured joint positions (rad).
    pub q: Vector<N>,
    /// Measured or estimated joint velocities (rad/s).
    pub dq: Vector<N>,
}

/// What the torque interface did with one command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput<const N: usize> {
    /// Voltage written to each drive after quantisation and clamping (V).
    pub volts: Vector<N>,
    /// Torque the drives apply (N·m): `volts · Kt`.
    pub tau: Vector<N>,
    /// Bit i set when |u_i| ≥ T_i (the command reached the drive's limit).
    pub saturated: u32,
}

/// The board: stateful only for the velocity difference.
#[derive(Debug, Clone, Copy)]
pub struct Board<const N: usize> {
    config: BoardConfig<N>,
    period: f64,
    previous_q: Option<Vector<N>>,
}

impl<const N: usize> Board<N> {
    /// A board sampling every `period` seconds.
    pub fn new(config: BoardConfig<N>, period: f64) -> Self {
        Self {
            config,
            period,
            previous_q: None,
        }
    }

    /// Its settings.
    pub fn config(&self) -> &BoardConfig<N> {
        &self.config
    }

    /// Forgets the previous encoder reading (the next velocity difference is zero).
    pub fn reset(&mut self) {
        self.previous_q = None;
    }

    /// Reads the encoders at the arm's true state and forms the velocity.
    pub fn sample(&mut self, q_true: &Vector<N>, dq_true: &Vector<N>) -> Measurement<N> {
        if self.config.ideal {
            return Measurement {
                q: *q_true,
                dq: *dq_true,
            };
        }
        let step = std::f64::consts::TAU / self.config.encoder_counts_per_rev as f64;
        // An incremental encoder reports whole counts: floor, as a counter does.
        let q = q_true.map(|x| (x / step).floor() * step);
        let dq = match self.config.velocity {
            VelocitySource::Exact => *dq_true,
            VelocitySource::BackwardDifference => match self.previous_q {
                Some(prev) => (q - prev) / self.period,
                None => Vector::<N>::zeros(),
            },
        };
        self.previous_q = Some(q);
        Measurement { q, dq }
    }

    /// Converts the control u (N·m) into drive voltages and the torque they produce:
    /// volts = u / Kt, quantised to the DAC, clamped to ±full scale; τ = volts · Kt.
    /// A non-finite component is written as 0 V.
    #[inline]
    pub fn drive(&self, u: &Vector<N>) -> DriveOutput<N> {
        let cfg = &self.config;
        let fs = cfg.full_scale_volts;
        let lsb = 2.0 * fs / (1u64 << cfg.dac_bits.min(52)) as f64;
        let mut saturated = 0u32;
        let mut volts = Vector::<N>::zeros();
        let mut tau = Vector::<N>::zeros();
        for i in 0..N {
            let limit = cfg.torque_limit[i];
            let kt = limit / fs;
            let ui = if u[i].is_finite() { u[i] } else { 0.0 };
            if ui.abs() >= limit {
                saturated |= 1 << i;
            }
            let mut v = ui / kt;
            if !cfg.ideal {
                v = (v / lsb).round() * lsb;
            }
            v = v.clamp(-fs, fs);
            volts[i] = v;
            tau[i] = v * kt;
        }
        DriveOutput {
            volts,
            tau,
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type V2 = Vector<2>;

    fn realistic() -> Board<2> {
        Board::new(BoardConfig::paper(), 0.0025)
    }

    #[test]
    fn torque_is_t_sat_u_over_t_on_the_ideal_board() {
        let board = Board::new(
            BoardConfig {
                ideal: true,
                ..BoardConfig::paper()
            },
            0.0025,
        );
        for &(u1, u2) in &[
            (0.0, 0.0),
            (149.9, -14.9),
            (150.0, 15.0),
            (1e6, -1e6),
            (-151.0, 7.5),
        ] {
            let out = board.drive(&V2::new(u1, u2));
            let t = board.config().torque_limit;
            let expect = V2::new(
                t[0] * (u1 / t[0]).clamp(-1.0, 1.0),
                t[1] * (u2 / t[1]).clamp(-1.0, 1.0),
            );
            assert!((out.tau - expect).norm() < 1e-12, "u=({u1},{u2})");
        }
    }

    #[test]
    fn dac_quantises_to_its_lsb_and_clamps_at_full_scale() {
        let board = realistic();
        let lsb_volts = 20.0 / 65536.0;
        let out = board.drive(&V2::new(1.0, 1.0));
        for i in 0..2 {
            let codes = out.volts[i] / lsb_volts;
            assert!((codes - codes.round()).abs() < 1e-9);
            let kt = board.config().torque_limit[i] / 10.0;
            assert!((out.tau[i] - 1.0).abs() <= 0.5 * lsb_volts * kt + 1e-12);
        }
        let out = board.drive(&V2::new(-500.0, 20.0));
        assert_eq!(out.volts, V2::new(-10.0, 10.0));
        assert_eq!(out.tau, V2::new(-150.0, 15.0));
        assert_eq!(out.saturated, 0b11);
    }

    #[test]
    fn non_finite_commands_drive_zero_volts() {
        let out = realistic().drive(&V2::new(f64::NAN, f64::INFINITY));
        assert_eq!(out.tau, V2::zeros());
    }

    #[test]
    fn encoders_floor_to_counts_and_difference_velocity() {
        let mut board = realistic();
        let step = std::f64::consts::TAU / 1_024_000.0;
        let m0 = board.sample(&V2::new(10.4 * step, -2.5 * step), &V2::new(3.0, 3.0));
        assert_eq!(m0.q, V2::new(10.0 * step, -3.0 * step));
        assert_eq!(m0.dq, V2::zeros(), "no previous reading: zero velocity");
        let m1 = board.sample(&V2::new(14.2 * step, -2.5 * step), &V2::new(3.0, 3.0));
        assert!((m1.dq[0] - 4.0 * step / 0.0025).abs() < 1e-9);
        assert_eq!(m1.dq[1], 0.0);
    }

    #[test]
    fn exact_velocity_passes_through() {
        let mut board = Board::new(
            BoardConfig {
                velocity: VelocitySource::Exact,
                ..BoardConfig::paper()
            },
            0.0025,
        );
        let m = board.sample(&V2::new(0.1, 0.2), &V2::new(0.7, -0.3));
        assert_eq!(m.dq, V2::new(0.7, -0.3));
    }
}
