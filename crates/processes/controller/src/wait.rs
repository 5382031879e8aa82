//! How the controller waits for sample k (`ipc.wait`): `spin` polls, `hybrid` sleeps until
//! `ipc.hybrid_margin_us` before the next sample is due and then polls, `event` blocks on the
//! plant's "sample ready" event. A plant silent for [`PLANT_SILENCE_NS`] counts as gone: the
//! wait says so once and sleeps between polls until a plant is back.

use std::time::Duration;
use torqueloop_config::{Config, WaitStrategy};
use torqueloop_proto::SensorSample;
use torqueloop_rt::{monotonic_ns, Shutdown};
use torqueloop_transport::SensorRx;

/// How long without a sample before the plant counts as gone.
pub const PLANT_SILENCE_NS: u64 = 500_000_000;

/// The controller's wait for samples, and whether a plant is there.
#[derive(Debug)]
pub struct SampleWait {
    strategy: WaitStrategy,
    period_ns: u64,
    margin_ns: u64,
    last_sample_ns: u64,
    plant_present: bool,
    spins: u32,
}

impl SampleWait {
    /// The wait `cfg` asks for, before any plant was seen.
    pub fn new(cfg: &Config) -> Self {
        let timing = cfg.timing();
        Self {
            strategy: cfg.ipc.wait,
            period_ns: timing.period_ns,
            margin_ns: timing.hybrid_margin_ns,
            last_sample_ns: 0,
            plant_present: false,
            spins: 0,
        }
    }

    /// The next new sample and when it was received, or `None` once a stop is requested.
    /// `lockstep`: the last sample came from a lockstep plant, whose next sample follows the
    /// command at once (nothing to sleep for). `served_before`: the loop answered a sample
    /// already (a plant that comes back is then named). Allocates nothing; prints only when a
    /// plant goes or comes back.
    pub fn next(
        &mut self,
        sensor: &mut impl SensorRx,
        lockstep: bool,
        served_before: bool,
        shutdown: &Shutdown,
    ) -> Option<(SensorSample, u64)> {
        if shutdown.requested() {
            return None;
        }
        match self.strategy {
            WaitStrategy::Hybrid if self.plant_present && !lockstep => {
                let wake =
                    self.last_sample_ns + self.period_ns - self.margin_ns.min(self.period_ns);
                if monotonic_ns() < wake {
                    torqueloop_rt::sleep_until_ns(wake);
                }
            }
            WaitStrategy::Event => {
                let _ = sensor.wait_event(Duration::from_millis(50));
            }
            _ => {}
        }
        let sample = loop {
            if let Some(s) = sensor.receive() {
                break s;
            }
            if shutdown.requested() {
                return None;
            }
            let now = monotonic_ns();
            if self.plant_present && now.saturating_sub(self.last_sample_ns) > PLANT_SILENCE_NS {
                self.plant_present = false;
                torqueloop_rt::say!("controller: the plant went away (no sample for 0.5 s); waiting for it to come back");
            }
            if self.plant_present {
                torqueloop_rt::relax(&mut self.spins);
            } else {
                // Nobody to serve: sleep instead of spinning.
                std::thread::sleep(Duration::from_millis(1));
            }
        };
        let receive_ns = monotonic_ns();
        if !self.plant_present {
            self.plant_present = true;
            if served_before {
                torqueloop_rt::say!("controller: a plant is back (seq {}); resuming", sample.seq);
            }
        }
        self.last_sample_ns = sample.publish_ns.min(receive_ns);
        Some((sample, receive_ns))
    }
}
