//! Shared helpers of the recording tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

use torqueloop_proto::{
    cycle_flags, ControllerStatus, CycleRecord, SensorSample, TorqueCommand, LAYOUT_VERSION,
};

/// A fresh, empty directory for one test; removed by the guard.
pub struct TempDir(PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "torqueloop-record-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    pub fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub const PERIOD_S: f64 = 0.0025;
pub const PERIOD_NS: u64 = 2_500_000;

/// A sample whose values vary with `seq` (so compression has real work).
pub fn sample(seq: u64) -> SensorSample {
    let x = seq as f64 * 0.01;
    SensorSample {
        layout_version: LAYOUT_VERSION,
        status: 0,
        seq,
        sample_time_ns: seq * PERIOD_NS,
        publish_ns: 1_000_000_000 + seq * PERIOD_NS + 1234,
        q: torqueloop_proto::padded(&[x.sin(), (0.5 * x).cos()]),
        dq: torqueloop_proto::padded(&[x.cos(), -0.5 * (0.5 * x).sin()]),
        active_source: 1,
        dof: 2,
    }
}

pub fn command(seq: u64, source_id: u32) -> TorqueCommand {
    let x = seq as f64 * 0.01;
    TorqueCommand {
        layout_version: LAYOUT_VERSION,
        source_id,
        seq,
        variant: 1,
        flags: 0,
        dof: 2,
        params: 7,
        u: torqueloop_proto::padded(&[10.0 * x.sin(), -3.0 * x.cos()]),
        theta_hat: torqueloop_proto::padded(&[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, x]),
        receive_ns: 1_000_000_000 + seq * PERIOD_NS + 5000,
        send_ns: 1_000_000_000 + seq * PERIOD_NS + 9000,
    }
}

pub fn status(seq: u64, source_id: u32) -> ControllerStatus {
    let x = seq as f64 * 0.01;
    ControllerStatus {
        layout_version: LAYOUT_VERSION,
        variant: 2,
        seq,
        source_id,
        gap: 1,
        compute_ns: 4000 + seq % 17,
        dof: 2,
        params: 7,
        error: torqueloop_proto::padded(&[1e-3 * x.sin(), 1e-3 * x.cos()]),
        u: torqueloop_proto::padded(&[10.0 * x.sin(), -3.0 * x.cos()]),
        theta_hat: torqueloop_proto::padded(&[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, x]),
    }
}

pub fn cycle(seq: u64) -> CycleRecord {
    let x = seq as f64 * 0.01;
    let tick = 1_000_000_000 + seq * PERIOD_NS;
    CycleRecord {
        layout_version: LAYOUT_VERSION,
        flags: cycle_flags::APPLIED,
        seq,
        ideal_tick_ns: tick,
        actual_tick_ns: tick + 1500 + seq % 7,
        sample_publish_ns: tick + 3000,
        command_arrival_ns: tick + 20_000,
        controller_receive_ns: tick + 8000,
        controller_send_ns: tick + 12_000,
        active_source: 1,
        variant: 1,
        rejected: 0,
        rejected_count: 0,
        saturated: 0,
        standby_commands: 0,
        dof: 2,
        params: 7,
        q: torqueloop_proto::padded(&[x.sin(), (0.5 * x).cos()]),
        error: torqueloop_proto::padded(&[1e-3 * x.sin(), 1e-3 * x.cos()]),
        u: torqueloop_proto::padded(&[10.0 * x.sin(), -3.0 * x.cos()]),
        tau: torqueloop_proto::padded(&[10.0 * x.sin(), -3.0 * x.cos()]),
        theta_hat: torqueloop_proto::padded(&[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, x]),
    }
}

pub fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}
