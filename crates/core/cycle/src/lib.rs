//! The closed loop without processes: the plant side ([`PlantCore`]: board and arm) and the
//! controller side ([`ControllerCore`]: trajectory and law), each side's whole cycle order as a
//! loop driver ([`driver`]) over port and clock traits, the command collection and source
//! arbitration ([`collect`], [`sources`]), a follower's rules ([`follow`]), the per-cycle
//! [`CycleSample`]s and the run [`Metrics`] every report is computed from.
//!
//! The plant and controller processes run these drivers over iceoryx2 ports; [`simulate`]
//! runs the same drivers over in-memory ports in one thread, so a lockstep run reproduces
//! `simulate` bit for bit by construction.
//!
//! # Example
//!
//! ```
//! use torqueloop_config::Config;
//! let cfg = Config::builtin(&["loop.duration_s=1.0".into()]).unwrap();
//! let run = torqueloop_cycle::simulate(&cfg).unwrap();
//! assert_eq!(run.metrics.cycles, 400);
//! assert_eq!(run.metrics.saturated_cycles, 0);
//! ```
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod collect;
pub mod controller_cycle;
pub mod driver;
pub mod follow;
mod metrics;
pub mod plant_cycle;
pub mod rig;
pub mod sources;
pub mod swap;

pub use controller_cycle::{Admission, ControllerCycle};
pub use plant_cycle::{judge, Decision, PlantCycle, PlantStep, Stamps, TorqueHold, Verdict};
pub use rig::{AnyLaw, AnyPlant, ArmModel, JointValues, Joints, Rig, RigError, JOINTS};
pub use swap::{recorded_swaps, RecordedSwap};

pub use metrics::{Metrics, MetricsAccumulator, MetricsError};

use collect::AnyWriter;
use driver::{
    ControllerDriver, ControllerLinks, ControllerPorts, LoopCounts, PlantDriver, PlantEnd,
    PlantLinks, PlantOutcome, PlantPorts,
};
use torqueloop_board::{DriveOutput, Measurement};
use torqueloop_config::{Config, RunMode};
use torqueloop_control::conditions::{ConditionReport, ConditionsRefused};
use torqueloop_control::{BuildError, Desired, LawInput, SinusoidTrajectory, Variant};
use torqueloop_ports::memory::{
    Hub, MemoryCommandRx, MemoryCommandTx, MemorySensorRx, MemorySensorTx, MemoryStatusRx,
    MemoryStatusTx, VirtualClock, VirtualTime,
};
use torqueloop_ports::{CommandRx as _, SensorRx as _};
use torqueloop_wire::{SensorSample, TorqueCommand, MAX_PARAMS};

/// The plant side of the loop: the board in front of the arm.
#[derive(Debug, Clone)]
pub struct PlantCore {
    plant: AnyPlant,
    period: f64,
    dof: usize,
    params: usize,
}

impl PlantCore {
    /// The board of `cfg` in front of `rig`'s arm, at its initial state.
    pub fn new(cfg: &Config, rig: &Rig) -> Self {
        Self {
            plant: rig.plant(cfg),
            period: cfg.r#loop.period_s,
            dof: rig.dof(),
            params: rig.params(),
        }
    }

    /// Reads the encoders (and forms the velocity) at the current instant.
    #[inline]
    pub fn sample(&mut self) -> Measurement<JOINTS> {
        self.plant.sample()
    }

    /// Writes u to the drives and integrates the arm over one period with that torque held.
    #[inline]
    pub fn apply(&mut self, u: &Joints) -> DriveOutput<JOINTS> {
        self.plant.apply(u, self.period)
    }

    /// What the drives make of u, without moving the arm.
    pub fn drive(&self, u: &Joints) -> DriveOutput<JOINTS> {
        self.plant.drive(u)
    }

    /// The arm's true (q, q̇).
    pub fn true_state(&self) -> (Joints, Joints) {
        self.plant.true_state()
    }

    /// The arm's joints N.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The parameters P of the arm's regressor.
    pub fn params(&self) -> usize {
        self.params
    }
}

/// Why the controller could not be set up, or an offline run not carried out.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The paper's conditions refuse the configured law.
    #[error(transparent)]
    Refused(#[from] ConditionsRefused),
    /// A scheduled swap cannot be carried out.
    #[error(transparent)]
    Schedule(#[from] Box<swap::ScheduleError>),
    /// The law's parameters cannot be built.
    #[error("controller: {0}")]
    Build(#[from] BuildError),
    /// The configured arm cannot be run.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// The offline run stopped: the law sent no valid command for `seq` (a non-finite u, or
    /// one the plant refused), which a lockstep run would stop at too.
    #[error("the law sent no valid command for seq {seq} (non-finite or refused): the run stops there, as a lockstep run would; check the law's gains and the initial state")]
    NoValidCommand {
        /// The seq left unanswered.
        seq: u64,
    },
}

/// The time of control instant `seq`: `seq · Ts`. The plant and the controller both use this,
/// so that their q̄ agree to the bit.
#[inline]
pub fn control_instant(seq: u64, period: f64) -> f64 {
    seq as f64 * period
}

#[inline]
fn step_with(
    trajectory: &SinusoidTrajectory<JOINTS>,
    dof: usize,
    period: f64,
    law: &mut AnyLaw,
    seq: u64,
    m: &Measurement<JOINTS>,
) -> ControlStep {
    let desired = trajectory.at_joints(control_instant(seq, period), dof);
    let u = law.step(&LawInput {
        q: m.q,
        dq: m.dq,
        desired,
        dt: period,
    });
    ControlStep {
        desired,
        error: m.q - desired.q,
        u,
    }
}

/// What the controller computed at one control instant (joint vectors at capacity).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlStep {
    /// The desired state at this instant.
    pub desired: Desired<JOINTS>,
    /// q̄ = q − qd (measured q).
    pub error: Joints,
    /// u, the command.
    pub u: Joints,
}

/// The controller side of the loop: the trajectory and the active law.
#[derive(Debug, Clone)]
pub struct ControllerCore {
    law: AnyLaw,
    trajectory: SinusoidTrajectory<JOINTS>,
    period: f64,
    dof: usize,
    params: usize,
    conditions: ConditionReport<JOINTS>,
}

impl ControllerCore {
    /// The law of `cfg` on `rig`'s arm, after the conditions checker accepts it.
    pub fn new(cfg: &Config, rig: &Rig) -> Result<Self, SetupError> {
        let (law, conditions) = rig.law(cfg)?;
        Ok(Self {
            law,
            trajectory: *rig.trajectory(),
            period: cfg.r#loop.period_s,
            dof: rig.dof(),
            params: rig.params(),
            conditions,
        })
    }

    /// The arm's joints N.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The law's parameters P.
    pub fn params(&self) -> usize {
        self.params
    }

    /// The checker's report on the law (accepted; its warnings are worth showing).
    pub fn conditions(&self) -> &ConditionReport<JOINTS> {
        &self.conditions
    }

    /// The time of control instant `seq` ([`control_instant`]).
    #[inline]
    pub fn time_of(&self, seq: u64) -> f64 {
        control_instant(seq, self.period)
    }

    /// Computes u for instant `seq` from the measurement, advancing the adaptation.
    #[inline]
    pub fn step(&mut self, seq: u64, m: &Measurement<JOINTS>) -> ControlStep {
        step_with(
            &self.trajectory,
            self.dof,
            self.period,
            &mut self.law,
            seq,
            m,
        )
    }

    /// [`ControllerCore::step`] with another law on the same trajectory and clock (a law being
    /// blended out after a swap).
    #[inline]
    pub fn step_law(&self, law: &mut AnyLaw, seq: u64, m: &Measurement<JOINTS>) -> ControlStep {
        step_with(&self.trajectory, self.dof, self.period, law, seq, m)
    }

    /// The active law.
    pub fn law(&self) -> &AnyLaw {
        &self.law
    }

    /// The active law, mutably.
    pub fn law_mut(&mut self) -> &mut AnyLaw {
        &mut self.law
    }

    /// Makes `law` the active one and returns the one it replaces (a swap).
    pub fn replace_law(&mut self, law: AnyLaw) -> AnyLaw {
        std::mem::replace(&mut self.law, law)
    }
}

/// One control instant as recorded: what the paper's figures plot. It is also trajectory.csv's
/// row: its serde fields are the file's columns, each joint vector one column per joint of the
/// arm (`q1` … `qN`), θ̂ one per parameter (`theta_hat1` … `theta_hatP`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleSample {
    /// Sequence number k.
    pub seq: u64,
    /// t = k · Ts (s).
    pub t: f64,
    /// The arm's joints N: the entries of the joint vectors in use.
    pub dof: u32,
    /// The arm's parameters P: the entries of `theta_hat` in use.
    pub params: u32,
    /// Measured q at the instant (rad).
    pub q: [f64; JOINTS],
    /// qd(t) (rad).
    pub qd: [f64; JOINTS],
    /// q̄ = q − qd, before the new torque is applied (rad); the columns `e1`, `e2`, ….
    pub error: [f64; JOINTS],
    /// u, the command (N·m).
    pub u: [f64; JOINTS],
    /// τ, the torque the drives applied (N·m).
    pub tau: [f64; JOINTS],
    /// θ̂ after this instant's adaptation step.
    pub theta_hat: [f64; MAX_PARAMS],
    /// Bit i set when |u_i| ≥ T_i.
    pub saturated: u32,
}

impl Default for CycleSample {
    /// A sample of the paper's arm (2 joints, 7 parameters), all zero.
    fn default() -> Self {
        Self::zero(2, 7)
    }
}

impl CycleSample {
    /// An all-zero sample of an arm of `dof` joints and `params` parameters (each at most the
    /// capacity).
    pub fn zero(dof: usize, params: usize) -> Self {
        Self {
            seq: 0,
            t: 0.0,
            dof: dof.min(JOINTS) as u32,
            params: params.min(MAX_PARAMS) as u32,
            q: [0.0; JOINTS],
            qd: [0.0; JOINTS],
            error: [0.0; JOINTS],
            u: [0.0; JOINTS],
            tau: [0.0; JOINTS],
            theta_hat: [0.0; MAX_PARAMS],
            saturated: 0,
        }
    }

    /// The arm's joints, as a count.
    pub fn joints(&self) -> usize {
        (self.dof as usize).min(JOINTS)
    }

    /// θ̂'s entries in use.
    pub fn estimate(&self) -> &[f64] {
        &self.theta_hat[..(self.params as usize).min(MAX_PARAMS)]
    }
}

/// The first entries of a joint or parameter vector, serialized as a tuple (one CSV column
/// each).
struct Entries<'a>(&'a [f64]);

impl serde::Serialize for Entries<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple as _;
        let mut t = s.serialize_tuple(self.0.len())?;
        for x in self.0 {
            t.serialize_element(x)?;
        }
        t.end()
    }
}

impl serde::Serialize for CycleSample {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct as _;
        let n = self.joints();
        let mut row = s.serialize_struct("CycleSample", 9)?;
        row.serialize_field("seq", &self.seq)?;
        row.serialize_field("t", &self.t)?;
        row.serialize_field("q", &Entries(&self.q[..n]))?;
        row.serialize_field("qd", &Entries(&self.qd[..n]))?;
        row.serialize_field("e", &Entries(&self.error[..n]))?;
        row.serialize_field("u", &Entries(&self.u[..n]))?;
        row.serialize_field("tau", &Entries(&self.tau[..n]))?;
        row.serialize_field("theta_hat", &Entries(self.estimate()))?;
        row.serialize_field("saturated", &self.saturated)?;
        row.end()
    }
}

/// A finished offline run.
#[derive(Debug, Clone)]
pub struct SimRun {
    /// Every control instant.
    pub samples: Vec<CycleSample>,
    /// The report figures.
    pub metrics: Metrics,
    /// The checker's report on the law.
    pub conditions: ConditionReport<JOINTS>,
    /// The swaps of the `[[swap]]` schedule, as carried out.
    pub swaps: Vec<swap::SwapEvent>,
    /// The arm it ran.
    pub rig: Rig,
}

/// Records one cycle of an arm of `params` parameters: the one place q̄ = q − qd is formed for
/// the reports, shared by the simulation and the plant process so that their figures agree bit
/// for bit.
#[allow(clippy::too_many_arguments)]
pub fn record(
    seq: u64,
    t: f64,
    m: &Measurement<JOINTS>,
    qd: &Joints,
    u: &Joints,
    drive: &DriveOutput<JOINTS>,
    theta_hat: &[f64],
    (dof, params): (usize, usize),
) -> CycleSample {
    let mut sample = CycleSample::zero(dof, params);
    let n = sample.joints();
    let e = m.q - qd;
    sample.seq = seq;
    sample.t = t;
    sample.q[..n].copy_from_slice(&m.q.as_slice()[..n]);
    sample.qd[..n].copy_from_slice(&qd.as_slice()[..n]);
    sample.error[..n].copy_from_slice(&e.as_slice()[..n]);
    sample.u[..n].copy_from_slice(&u.as_slice()[..n]);
    sample.tau[..n].copy_from_slice(&drive.tau.as_slice()[..n]);
    // A cycle before any command records θ̂ = 0.
    let p = theta_hat.len().min(sample.params as usize);
    sample.theta_hat[..p].copy_from_slice(&theta_hat[..p]);
    sample.saturated = drive.saturated;
    sample
}

/// Runs the configured experiment offline: the plant's and the controller's drivers
/// ([`driver`]) over in-memory ports, in one thread, on virtual lockstep time — the plant's wait
/// for a command is the controller's turn ([`Simulation`]). The same code as the processes
/// run, so a lockstep run reproduces this bit for bit.
pub fn simulate(cfg: &Config) -> Result<SimRun, SetupError> {
    let rig = Rig::of(cfg)?;
    simulate_on(cfg, &rig)
}

/// [`simulate`] on an arm already resolved from `cfg`.
pub fn simulate_on(cfg: &Config, rig: &Rig) -> Result<SimRun, SetupError> {
    let controller = ControllerDriver::new(cfg, rig, cfg.ipc.active_source, false)?;
    let mut sim = Simulation::new(cfg, rig, controller);
    let cycles = cfg.cycles();
    // `cycles` is u64::MAX for a run until stopped: never a size to allocate by.
    let mut samples = Vec::with_capacity(cycles.min(1 << 20) as usize);
    if let PlantEnd::NoCommand { seq } = sim.run_to(cycles, |outcome| samples.push(outcome.sample))
    {
        return Err(SetupError::NoValidCommand { seq });
    }
    let variant: Variant = cfg.controller.variant.into();
    let metrics = Metrics::from_samples(
        &samples,
        variant.id(),
        cfg.r#loop.period_s,
        rig.torque_limit(),
        &cfg.metrics,
    );
    Ok(SimRun {
        metrics,
        conditions: sim.controller().cycle().core().conditions().clone(),
        samples,
        swaps: sim.turn.links.swaps,
        rig: rig.clone(),
    })
}

/// One plant and one controller in one thread: both drivers over in-memory ports
/// (`torqueloop_ports::memory`) on virtual lockstep time, the controller's turn being the
/// plant's wait. [`simulate`] runs it to the end; a closed-loop replay in steps.
pub struct Simulation {
    plant: PlantDriver,
    sensor: MemorySensorTx,
    commands: MemoryCommandRx,
    clock: VirtualClock,
    turn: ControllerTurn,
}

impl Simulation {
    /// The board of `plant_cfg` and `rig`'s arm in lockstep, applying the commands of
    /// `controller`'s source (whatever `ipc.active_source` says).
    pub fn new(plant_cfg: &Config, rig: &Rig, controller: ControllerDriver) -> Self {
        let source = controller.cycle().source_id();
        let mut cfg = plant_cfg.clone();
        cfg.plant.mode = RunMode::Lockstep;
        cfg.ipc.active_source = source;
        let hub = Hub::new();
        let (turn, commands) = ControllerTurn::on(&hub, controller);
        let timing = cfg.timing();
        let clock = VirtualClock::new(timing.period_ns, timing.lockstep_timeout_ns);
        let mut turn = turn;
        turn.links.time = clock.time();
        Self {
            plant: PlantDriver::new(&cfg, rig),
            sensor: hub.sensor_tx(),
            commands,
            clock,
            turn,
        }
    }

    /// Runs the cycles from the next one up to (not including) `end`, handing each cycle's
    /// outcome to `record`.
    pub fn run_to(&mut self, end: u64, record: impl FnMut(&PlantOutcome)) -> PlantEnd {
        let mut links = Turn {
            turn: &mut self.turn,
            record,
        };
        let ports = PlantPorts {
            sensor: &mut self.sensor,
            commands: &mut self.commands,
            clock: &mut self.clock,
            trust: &AnyWriter,
        };
        self.plant.run_to(end, ports, &mut links)
    }

    /// The seq the next cycle will have.
    pub fn next_seq(&self) -> u64 {
        self.plant.next_seq()
    }

    /// The controller's driver (its law, what it counted).
    pub fn controller(&self) -> &ControllerDriver {
        &self.turn.controller
    }
}

/// The cycle cores composed directly, in one thread, with no ports and no driver: sample,
/// step, judge, finish, swap bookkeeping. The reference the drivers are checked against bit
/// for bit (`tests/driver.rs`) and measured against (`benches/loop.rs`, `driver_overhead`):
/// it is what [`simulate`] was before the loop drivers.
pub fn cores_composed_by_hand(cfg: &Config) -> Result<ComposedRun, SetupError> {
    let active = cfg.ipc.active_source;
    let rig = Rig::of(cfg)?;
    let mut plant = PlantCycle::new(cfg, &rig);
    let mut controller = ControllerCycle::new(cfg, &rig, active, false)?;
    let period_ns = cfg.timing().period_ns;
    let cycles = cfg.cycles();
    let mut samples = Vec::with_capacity(cycles.min(1 << 20) as usize);
    let mut swaps = Vec::new();
    for seq in 0..cycles {
        let sample = plant.measure(seq, seq * period_ns, active);
        let (cmd, _) = controller.step(&sample, 0, || 0);
        let verdict = Verdict {
            valid: (judge(&cmd, seq, active, plant.dof()) == 0).then_some(cmd),
            active_source: active,
            ..Default::default()
        };
        samples.push(plant.finish(seq, &verdict, Stamps::default()).sample);
        swaps.extend(
            controller
                .after_send(|| None)
                .map(|e| (e.requested_seq, e.effective_seq)),
        );
    }
    Ok(ComposedRun { samples, swaps })
}

/// What [`cores_composed_by_hand`] gives.
#[derive(Debug, Clone)]
pub struct ComposedRun {
    /// Every control instant.
    pub samples: Vec<CycleSample>,
    /// The swaps carried out, as `(requested_seq, effective_seq)`.
    pub swaps: Vec<(u64, u64)>,
}

/// One controller's driver fed samples by hand, no plant: what an open-loop replay steps the
/// recorded samples through, so that it admits, steps and swaps as the process did. Nothing
/// feeds it the incumbent's statuses: a source that was not the active one never adopts θ̂
/// here, it steps its own estimate.
pub struct FedController {
    turn: ControllerTurn,
    commands: MemoryCommandRx,
    swaps_seen: usize,
}

impl FedController {
    /// `controller`, its command board read back here.
    pub fn new(controller: ControllerDriver) -> Self {
        let (turn, commands) = ControllerTurn::on(&Hub::new(), controller);
        Self {
            turn,
            commands,
            swaps_seen: 0,
        }
    }

    /// Serves `sample`: the command the law sent for it (`None`: not answered — another
    /// layout, a repeat), and the swaps that took effect on it.
    pub fn serve(&mut self, sample: &SensorSample) -> (Option<TorqueCommand>, &[swap::SwapEvent]) {
        self.turn.serve(sample);
        let mut sent = None;
        self.commands.drain(|cmd, _| sent = Some(*cmd));
        let swaps = &self.turn.links.swaps;
        let new = &swaps[self.swaps_seen..];
        self.swaps_seen = swaps.len();
        (sent, new)
    }
}

/// The controller's side of a [`Simulation`], run while the plant waits.
struct ControllerTurn {
    controller: ControllerDriver,
    sensor: MemorySensorRx,
    command: MemoryCommandTx,
    status: MemoryStatusTx,
    incumbent: MemoryStatusRx,
    links: SimulatedController,
}

impl ControllerTurn {
    /// `controller` on `hub`'s boards, and the plant's reader of its command board.
    fn on(hub: &Hub, controller: ControllerDriver) -> (Self, MemoryCommandRx) {
        let source = controller.cycle().source_id();
        let mut commands = hub.command_rx();
        let Ok(()) = commands.watch(source);
        let turn = Self {
            controller,
            sensor: hub.sensor_rx(),
            command: hub.command_tx(source),
            status: hub.status_tx(source),
            incumbent: hub.status_rx(),
            links: SimulatedController::default(),
        };
        (turn, commands)
    }

    /// Serves `sample` now.
    fn serve(&mut self, sample: &SensorSample) {
        let ports = ControllerPorts {
            command: &mut self.command,
            status: &mut self.status,
            incumbent: &self.incumbent,
        };
        let receive_ns = self.links.now_ns();
        self.controller
            .serve(sample, receive_ns, ports, &mut self.links);
    }
}

/// The plant's links in a [`Simulation`]: the controller's turn, and where outcomes go.
struct Turn<'a, F> {
    turn: &'a mut ControllerTurn,
    record: F,
}

/// What a simulated controller is linked to: the plant's virtual time (in a [`Simulation`];
/// its own otherwise), and the swaps it reports.
#[derive(Default)]
struct SimulatedController {
    time: VirtualTime,
    swaps: Vec<swap::SwapEvent>,
}

impl ControllerLinks for SimulatedController {
    fn now_ns(&self) -> u64 {
        self.time.now_ns()
    }
    fn swap_done(&mut self, event: swap::SwapEvent) {
        self.swaps.push(event);
    }
}

impl<F: FnMut(&PlantOutcome)> PlantLinks for Turn<'_, F> {
    fn stop_requested(&self) -> bool {
        false
    }
    fn waiting(&mut self) {
        match self.turn.sensor.receive() {
            Some(sample) => self.turn.serve(&sample),
            // Nothing new to answer: nothing will change until the plant resends or gives up,
            // so time moves on to then (a stalled law ends in lockstep's timeout at once).
            None => self
                .turn
                .links
                .time
                .advance(driver::plant::LOCKSTEP_RESEND_NS),
        }
    }
    fn record(&mut self, outcome: &PlantOutcome, _counts: &LoopCounts) {
        (self.record)(outcome);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A law whose commands never reach the plant (here: written to a board nobody reads) ends
    /// the offline run at lockstep's timeout of virtual time, resending the sample as a process
    /// would, instead of polling for billions of virtual nanoseconds.
    #[test]
    fn a_law_that_never_answers_ends_the_offline_run_at_its_lockstep_timeout() {
        let cfg = Config::builtin(&[]).unwrap();
        let rig = Rig::of(&cfg).unwrap();
        let controller = ControllerDriver::new(&cfg, &rig, cfg.ipc.active_source, false).unwrap();
        let mut sim = Simulation::new(&cfg, &rig, controller);
        sim.turn.command = Hub::new().command_tx(cfg.ipc.active_source);
        let mut recorded = 0;
        let end = sim.run_to(10, |_| recorded += 1);
        assert_eq!(end, PlantEnd::NoCommand { seq: 0 });
        assert_eq!(recorded, 0);
        let timing = cfg.timing();
        let resends = sim.plant.counts().sample_resends;
        let expected = timing.lockstep_timeout_ns / driver::plant::LOCKSTEP_RESEND_NS;
        assert!(
            resends.abs_diff(expected) <= 1,
            "{resends} resends, {expected} expected"
        );
        assert_eq!(sim.controller().cycles(), 1, "it answered seq 0 once");
    }
}
