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
pub mod sources;
pub mod swap;

pub use controller_cycle::{Admission, ControllerCycle};
pub use plant_cycle::{judge, Decision, PlantCycle, PlantStep, Stamps, TorqueHold, Verdict};
pub use swap::{recorded_swaps, RecordedSwap};

pub use metrics::{Metrics, MetricsAccumulator, MetricsError};

use collect::AnyWriter;
use driver::{
    ControllerDriver, ControllerLinks, ControllerPorts, LoopCounts, PlantDriver, PlantEnd,
    PlantLinks, PlantOutcome, PlantPorts,
};
use torqueloop_board::{Board, DriveOutput, Measurement};
use torqueloop_config::{Config, RunMode};
use torqueloop_control::conditions::{ConditionReport, ConditionsRefused};
use torqueloop_control::{
    BuildError, ControlLaw, Desired, Law, LawInput, SinusoidTrajectory, Variant,
};
use torqueloop_model::{Arm, TwoLinkArm, Vector};
use torqueloop_ports::memory::{
    Hub, MemoryCommandRx, MemoryCommandTx, MemorySensorRx, MemorySensorTx, MemoryStatusRx,
    MemoryStatusTx, VirtualClock, VirtualTime,
};
use torqueloop_ports::{CommandRx as _, SensorRx as _};
use torqueloop_wire::{SensorSample, TorqueCommand};

/// The plant side of the loop: the board in front of the arm.
#[derive(Debug, Clone)]
pub struct PlantCore {
    board: Board<2>,
    arm: Arm<TwoLinkArm, 2, 7>,
    period: f64,
}

impl PlantCore {
    /// The board and arm of `cfg`, at the arm's initial state.
    pub fn new(cfg: &Config) -> Self {
        Self {
            board: Board::new(cfg.board(), cfg.r#loop.period_s),
            arm: cfg.arm(),
            period: cfg.r#loop.period_s,
        }
    }

    /// Reads the encoders (and forms the velocity) at the current instant.
    #[inline]
    pub fn sample(&mut self) -> Measurement<2> {
        let (q, dq) = (self.arm.position(), self.arm.velocity());
        self.board.sample(&q, &dq)
    }

    /// Writes u to the drives and integrates the arm over one period with that torque held.
    #[inline]
    pub fn apply(&mut self, u: &Vector<2>) -> DriveOutput<2> {
        let out = self.board.drive(u);
        self.arm.advance(&out.tau, self.period);
        out
    }

    /// The arm's true (q, q̇).
    pub fn true_state(&self) -> (Vector<2>, Vector<2>) {
        (self.arm.position(), self.arm.velocity())
    }

    /// The arm's joints N.
    pub fn dof(&self) -> usize {
        2
    }

    /// The board.
    pub fn board(&self) -> &Board<2> {
        &self.board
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
    trajectory: &SinusoidTrajectory<2>,
    period: f64,
    law: &mut Law<TwoLinkArm, 2, 7>,
    seq: u64,
    m: &Measurement<2>,
) -> ControlStep {
    let desired = trajectory.at(control_instant(seq, period));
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

/// What the controller computed at one control instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlStep {
    /// The desired state at this instant.
    pub desired: Desired<2>,
    /// q̄ = q − qd (measured q).
    pub error: Vector<2>,
    /// u, the command.
    pub u: Vector<2>,
}

/// The controller side of the loop: the trajectory and the active law.
#[derive(Debug, Clone)]
pub struct ControllerCore {
    law: Law<TwoLinkArm, 2, 7>,
    trajectory: SinusoidTrajectory<2>,
    period: f64,
    conditions: ConditionReport<2>,
}

impl ControllerCore {
    /// The law of `cfg`, after the conditions checker accepts it.
    pub fn new(cfg: &Config) -> Result<Self, SetupError> {
        let conditions = cfg.check_conditions()?;
        Ok(Self {
            law: Law::build(&cfg.law_spec(), cfg.robot())?,
            trajectory: cfg.trajectory(),
            period: cfg.r#loop.period_s,
            conditions,
        })
    }

    /// The arm's joints N.
    pub fn dof(&self) -> usize {
        2
    }

    /// The law's parameters P.
    pub fn params(&self) -> usize {
        7
    }

    /// The checker's report on the law (accepted; its warnings are worth showing).
    pub fn conditions(&self) -> &ConditionReport<2> {
        &self.conditions
    }

    /// The time of control instant `seq` ([`control_instant`]).
    #[inline]
    pub fn time_of(&self, seq: u64) -> f64 {
        control_instant(seq, self.period)
    }

    /// Computes u for instant `seq` from the measurement, advancing the adaptation.
    #[inline]
    pub fn step(&mut self, seq: u64, m: &Measurement<2>) -> ControlStep {
        step_with(&self.trajectory, self.period, &mut self.law, seq, m)
    }

    /// [`ControllerCore::step`] with another law on the same trajectory and clock (a law being
    /// blended out after a swap).
    #[inline]
    pub fn step_law(
        &self,
        law: &mut Law<TwoLinkArm, 2, 7>,
        seq: u64,
        m: &Measurement<2>,
    ) -> ControlStep {
        step_with(&self.trajectory, self.period, law, seq, m)
    }

    /// The active law.
    pub fn law(&self) -> &Law<TwoLinkArm, 2, 7> {
        &self.law
    }

    /// The active law, mutably.
    pub fn law_mut(&mut self) -> &mut Law<TwoLinkArm, 2, 7> {
        &mut self.law
    }

    /// Makes `law` the active one and returns the one it replaces (a swap).
    pub fn replace_law(&mut self, law: Law<TwoLinkArm, 2, 7>) -> Law<TwoLinkArm, 2, 7> {
        std::mem::replace(&mut self.law, law)
    }
}

/// One control instant as recorded: what the paper's figures plot. It is also trajectory.csv's
/// row: serde's field names are the file's columns (an array one per element, `q1`, `q2`, …).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CycleSample {
    /// Sequence number k.
    pub seq: u64,
    /// t = k · Ts (s).
    pub t: f64,
    /// Measured q at the instant (rad).
    pub q: [f64; 2],
    /// qd(t) (rad).
    pub qd: [f64; 2],
    /// q̄ = q − qd, before the new torque is applied (rad); the columns `e1`, `e2`.
    #[serde(rename = "e")]
    pub error: [f64; 2],
    /// u, the command (N·m).
    pub u: [f64; 2],
    /// τ, the torque the drives applied (N·m).
    pub tau: [f64; 2],
    /// θ̂ after this instant's adaptation step.
    pub theta_hat: [f64; 7],
    /// Bit i set when |u_i| ≥ T_i.
    pub saturated: u32,
}

/// A finished offline run.
#[derive(Debug, Clone)]
pub struct SimRun {
    /// Every control instant.
    pub samples: Vec<CycleSample>,
    /// The report figures.
    pub metrics: Metrics,
    /// The checker's report on the law.
    pub conditions: ConditionReport<2>,
    /// The swaps of the `[[swap]]` schedule, as carried out.
    pub swaps: Vec<swap::SwapEvent>,
}

fn arr<const N: usize>(v: &Vector<N>) -> [f64; N] {
    let mut a = [0.0; N];
    a.copy_from_slice(v.as_slice());
    a
}

/// Records one cycle: the one place q̄ = q − qd is formed for the reports, shared by the
/// simulation and the plant process so that their figures agree bit for bit.
pub fn record(
    seq: u64,
    t: f64,
    m: &Measurement<2>,
    qd: &Vector<2>,
    u: &Vector<2>,
    drive: &DriveOutput<2>,
    theta_hat: &[f64],
) -> CycleSample {
    CycleSample {
        seq,
        t,
        q: arr(&m.q),
        qd: arr(qd),
        error: arr(&(m.q - qd)),
        u: arr(u),
        tau: arr(&drive.tau),
        theta_hat: {
            // A cycle before any command records θ̂ = 0.
            let mut a = [0.0; 7];
            let n = theta_hat.len().min(7);
            a[..n].copy_from_slice(&theta_hat[..n]);
            a
        },
        saturated: drive.saturated,
    }
}

/// Runs the configured experiment offline: the plant's and the controller's drivers
/// ([`driver`]) over in-memory ports, in one thread, on virtual lockstep time — the plant's wait
/// for a command is the controller's turn ([`Simulation`]). The same code as the processes
/// run, so a lockstep run reproduces this bit for bit.
pub fn simulate(cfg: &Config) -> Result<SimRun, SetupError> {
    let controller = ControllerDriver::new(cfg, cfg.ipc.active_source, false)?;
    let mut sim = Simulation::new(cfg, controller);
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
        Vector::<2>::from(cfg.board.torque_limit),
        &cfg.metrics,
    );
    Ok(SimRun {
        metrics,
        conditions: sim.controller().cycle().core().conditions().clone(),
        samples,
        swaps: sim.turn.links.swaps,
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
    /// The board and arm of `plant_cfg` in lockstep, applying the commands of `controller`'s
    /// source (whatever `ipc.active_source` says).
    pub fn new(plant_cfg: &Config, controller: ControllerDriver) -> Self {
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
            plant: PlantDriver::new(&cfg),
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
    let mut plant = PlantCycle::new(cfg);
    let mut controller = ControllerCycle::new(cfg, active, false)?;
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
        let controller = ControllerDriver::new(&cfg, cfg.ipc.active_source, false).unwrap();
        let mut sim = Simulation::new(&cfg, controller);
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
