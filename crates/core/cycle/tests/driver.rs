//! The loop drivers over in-memory ports: that they add nothing to the cores' arithmetic (the
//! offline simulation equals the cores composed by hand, bit for bit), and that the plant's
//! driver arbitrates sources as the process does — a standby that follows its incumbent is
//! never applied, and a handover hands the drives to it at the planned seq.

use std::path::PathBuf;
use torqueloop_config::Config;
use torqueloop_cycle::driver::{
    ControllerDriver, ControllerLinks, ControllerPorts, LoopCounts, PlantDriver, PlantEnd,
    PlantLinks, PlantOutcome, PlantPorts,
};
use torqueloop_cycle::sources::{HandoverEvent, HandoverPlan};
use torqueloop_cycle::{cores_composed_by_hand, simulate, CycleSample, Rig};
use torqueloop_ports::memory::{
    Hub, MemoryCommandTx, MemorySensorRx, MemoryStatusRx, MemoryStatusTx, VirtualClock,
};
use torqueloop_ports::{CommandRx as _, SensorRx as _};
use torqueloop_wire::cycle_flags;

fn config(extra: &[&str]) -> Config {
    let set: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    Config::builtin(&set).unwrap()
}

fn with_schedule(seconds: f64) -> Config {
    let base = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../configs/paper-spd.toml"),
    )
    .unwrap();
    let toml = format!(
        "{base}\n[[swap]]\nat_s = 1.0\nvariant = \"spsd\"\n[[swap]]\nat_s = 2.0\nvariant = \"de99\"\n"
    );
    Config::from_toml_str(&toml, "test", &[format!("loop.duration_s={seconds}")]).unwrap()
}

fn bits(samples: &[CycleSample]) -> Vec<Vec<u64>> {
    samples
        .iter()
        .map(|s| {
            let mut v = vec![s.seq, s.t.to_bits(), u64::from(s.saturated)];
            for x in
                s.q.iter()
                    .chain(&s.qd)
                    .chain(&s.error)
                    .chain(&s.u)
                    .chain(&s.tau)
            {
                v.push(x.to_bits());
            }
            v.extend(s.theta_hat.iter().map(|x| x.to_bits()));
            v
        })
        .collect()
}

#[test]
fn the_drivers_over_memory_ports_equal_the_cycle_cores_composed_by_hand_bit_for_bit() {
    for cfg in [config(&["loop.duration_s=2.0"]), with_schedule(3.0)] {
        let by_hand = cores_composed_by_hand(&cfg).unwrap();
        let run = simulate(&cfg).unwrap();
        assert_eq!(run.samples.len() as u64, cfg.cycles());
        assert!(
            bits(&run.samples) == bits(&by_hand.samples),
            "a sample differs"
        );
        let swaps: Vec<(u64, u64)> = run
            .swaps
            .iter()
            .map(|e| (e.requested_seq, e.effective_seq))
            .collect();
        assert_eq!(swaps, by_hand.swaps);
    }
    assert_eq!(simulate(&with_schedule(3.0)).unwrap().swaps.len(), 2);
}

/// One controller process, in memory.
struct Controller {
    driver: ControllerDriver,
    sensor: MemorySensorRx,
    command: MemoryCommandTx,
    status: MemoryStatusTx,
    incumbent: MemoryStatusRx,
    links: Clocked,
}

#[derive(Default)]
struct Clocked(std::cell::Cell<u64>);

impl ControllerLinks for Clocked {
    fn now_ns(&self) -> u64 {
        self.0.set(self.0.get() + 1);
        self.0.get()
    }
}

impl Controller {
    fn new(hub: &Hub, cfg: &Config, source: u32, standby: bool) -> Self {
        Self {
            driver: ControllerDriver::new(cfg, &Rig::of(cfg).unwrap(), source, standby).unwrap(),
            sensor: hub.sensor_rx(),
            command: hub.command_tx(source),
            status: hub.status_tx(source),
            incumbent: hub.status_rx(),
            links: Clocked::default(),
        }
    }
    fn turn(&mut self) {
        if let Some(sample) = self.sensor.receive() {
            let ports = ControllerPorts {
                command: &mut self.command,
                status: &mut self.status,
                incumbent: &self.incumbent,
            };
            let now = self.links.now_ns();
            self.driver.serve(&sample, now, ports, &mut self.links);
        }
    }
}

/// Two controllers on one plant: the active source 1 and a standby 2, each taking its turn
/// while the plant waits; a handover plan offered at `plan_at`.
struct TwoControllers {
    active: Controller,
    standby: Controller,
    plan: Option<(u64, HandoverPlan)>,
    serving: u64,
    outcomes: Vec<PlantOutcome>,
    events: Vec<HandoverEvent>,
}

impl PlantLinks for TwoControllers {
    fn stop_requested(&self) -> bool {
        false
    }
    fn serving(&mut self, seq: u64) {
        self.serving = seq;
    }
    fn handover_plan(&mut self) -> Option<HandoverPlan> {
        match self.plan {
            Some((at, _)) if at == self.serving => self.plan.take().map(|p| p.1),
            _ => None,
        }
    }
    fn handover_event(&mut self, event: HandoverEvent) {
        self.events.push(event);
    }
    fn waiting(&mut self) {
        self.standby.turn();
        self.active.turn();
    }
    fn record(&mut self, outcome: &PlantOutcome, _counts: &LoopCounts) {
        self.outcomes.push(*outcome);
    }
}

fn two_controllers(cfg: &Config, plan: Option<(u64, HandoverPlan)>) -> (PlantEnd, TwoControllers) {
    let hub = Hub::new();
    let (mut sensor, mut commands) = (hub.sensor_tx(), hub.command_rx());
    for source in [1, 2] {
        let Ok(()) = commands.watch(source);
    }
    let mut links = TwoControllers {
        active: Controller::new(&hub, cfg, 1, false),
        standby: Controller::new(&hub, cfg, 2, true),
        plan,
        serving: 0,
        outcomes: Vec::new(),
        events: Vec::new(),
    };
    let timing = cfg.timing();
    let mut clock = VirtualClock::new(timing.period_ns, timing.lockstep_timeout_ns);
    let ports = PlantPorts {
        sensor: &mut sensor,
        commands: &mut commands,
        clock: &mut clock,
        trust: &torqueloop_cycle::collect::AnyWriter,
    };
    let end = PlantDriver::new(cfg, &Rig::of(cfg).unwrap()).run(ports, &mut links);
    (end, links)
}

#[test]
fn a_standby_that_follows_its_incumbent_over_memory_ports_is_never_applied() {
    let cfg = config(&["loop.duration_s=1.0", "plant.mode=lockstep"]);
    let (end, run) = two_controllers(&cfg, None);
    assert_eq!(end, PlantEnd::Completed);
    let alone = simulate(&cfg).unwrap();
    let samples: Vec<CycleSample> = run.outcomes.iter().map(|o| o.sample).collect();
    assert!(
        bits(&samples) == bits(&alone.samples),
        "the standby changed the trajectory"
    );
    assert!(run.outcomes.iter().all(|o| o.applied_source == Some(1)));
    let with_standby = run
        .outcomes
        .iter()
        .filter(|o| o.record.standby_commands > 0)
        .count();
    assert!(
        with_standby as u64 > cfg.cycles() - 5,
        "the standby answered only {with_standby} cycles"
    );
    assert_eq!(
        run.standby.driver.estimate_syncs(),
        1,
        "synced once, at start"
    );
    assert!(run.events.is_empty());
}

#[test]
fn a_handover_over_memory_ports_gives_the_drives_to_the_standby_at_the_planned_seq() {
    let cfg = config(&["loop.duration_s=2.0", "plant.mode=lockstep"]);
    let plan = HandoverPlan {
        id: 7,
        to_source: 2,
        at_seq: 400,
        window_cycles: 100,
        requested_seq: 390,
    };
    let (end, run) = two_controllers(&cfg, Some((390, plan)));
    assert_eq!(end, PlantEnd::Completed);
    let event = run.events.first().expect("the handover's event");
    assert_eq!((event.id, event.refused), (7, None));
    assert_eq!(event.effective_seq, Some(400));
    let bump = event.bump.expect("both answered seq 400");
    assert!(bump.iter().all(|b| *b < 1e-3), "bumpless: {bump:?}");
    for o in &run.outcomes {
        let expected = if o.record.seq < 400 { 1 } else { 2 };
        assert_eq!(o.applied_source, Some(expected), "seq {}", o.record.seq);
    }
    assert_ne!(run.outcomes[400].record.flags & cycle_flags::HANDOVER, 0);
}
