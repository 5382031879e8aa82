//! The ports and the clock in one thread's memory: what `simulate()`, replay and the tests run
//! the loop drivers over. A [`Hub`] holds one board per hop, as iceoryx2 does — the sensor
//! board, one command board and one status board per source — and hands out their ends. A
//! reader hands out each new value once, new as the blackboard readers of
//! `torqueloop-transport` judge it: a write whose `(seq, stamp)` differs from the last one
//! handed out (a sample's `publish_ns`, a command's `send_ns`).
//!
//! Not `Send`: every end of one hub lives on the thread that made it.

use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::convert::Infallible;
use std::rc::Rc;
use std::time::Duration;

use torqueloop_wire::{ControllerStatus, SensorSample, TorqueCommand};

use crate::{
    CommandRx, CommandTx, CycleStart, LoopClock, PortId, SensorRx, SensorTx, StatusBoardRx,
    StatusBoardTx,
};

/// One value, its write count, and who holds its ends.
#[derive(Debug, Default)]
struct Board<T: Copy> {
    generation: Cell<u64>,
    value: Cell<T>,
    writers: Cell<usize>,
    readers: Cell<usize>,
}

impl<T: Copy> Board<T> {
    fn write(&self, value: T) {
        self.value.set(value);
        self.generation.set(self.generation.get() + 1);
    }
}

/// The writing end of a board.
#[derive(Debug)]
struct Writer<T: Copy>(Rc<Board<T>>);

impl<T: Copy> Writer<T> {
    fn new(board: Rc<Board<T>>) -> Self {
        board.writers.set(board.writers.get() + 1);
        Self(board)
    }
}

impl<T: Copy> Drop for Writer<T> {
    fn drop(&mut self) {
        self.0.writers.set(self.0.writers.get() - 1);
    }
}

/// The reading end of a board: what it handed out last. As on a blackboard, a write is new
/// when the board's write count moved and the value's identity (`(seq, stamp)`) differs from
/// the one handed out last: a lockstep resend of the same sample is not handed out again.
#[derive(Debug)]
struct Reader<T: Copy> {
    board: Rc<Board<T>>,
    seen: u64,
    identity: fn(&T) -> (u64, u64),
    handed: Option<(u64, u64)>,
}

impl<T: Copy> Reader<T> {
    /// A reader for which the value on the board now counts as seen (`newest_is_new`: as new,
    /// so the first read hands it out).
    fn new(board: Rc<Board<T>>, identity: fn(&T) -> (u64, u64), newest_is_new: bool) -> Self {
        board.readers.set(board.readers.get() + 1);
        let written = board.generation.get() > 0;
        let handed = (written && !newest_is_new).then(|| identity(&board.value.get()));
        Self {
            seen: if newest_is_new {
                0
            } else {
                board.generation.get()
            },
            board,
            identity,
            handed,
        }
    }
    fn take(&mut self) -> Option<T> {
        let generation = self.board.generation.get();
        if generation == self.seen {
            return None;
        }
        self.seen = generation;
        let value = self.board.value.get();
        let id = (self.identity)(&value);
        (self.handed != Some(id)).then(|| {
            self.handed = Some(id);
            value
        })
    }
}

impl<T: Copy> Drop for Reader<T> {
    fn drop(&mut self) {
        self.board.readers.set(self.board.readers.get() - 1);
    }
}

#[derive(Debug, Default)]
struct Boards {
    sensor: Rc<Board<SensorSample>>,
    commands: RefCell<BTreeMap<u32, Rc<Board<TorqueCommand>>>>,
    statuses: RefCell<BTreeMap<u32, Rc<[Board<ControllerStatus>; 2]>>>,
}

impl Boards {
    fn command(&self, source: u32) -> Rc<Board<TorqueCommand>> {
        self.commands
            .borrow_mut()
            .entry(source)
            .or_default()
            .clone()
    }
    fn status(&self, source: u32) -> Rc<[Board<ControllerStatus>; 2]> {
        self.statuses
            .borrow_mut()
            .entry(source)
            .or_default()
            .clone()
    }
}

/// The boards of one in-memory instance. Cloning shares them.
#[derive(Debug, Clone, Default)]
pub struct Hub(Rc<Boards>);

impl Hub {
    /// An instance with no writer and no reader yet.
    pub fn new() -> Self {
        Self::default()
    }
    /// The plant's end of the sensor board.
    pub fn sensor_tx(&self) -> MemorySensorTx {
        MemorySensorTx(Writer::new(self.0.sensor.clone()))
    }
    /// A controller's end of the sensor board: its first read hands out the sample on the
    /// board, as a blackboard reader's does (a controller that joins late answers the cycle in
    /// flight).
    pub fn sensor_rx(&self) -> MemorySensorRx {
        MemorySensorRx(Reader::new(
            self.0.sensor.clone(),
            |s| (s.seq, s.publish_ns),
            true,
        ))
    }
    /// `source`'s command board, its writing end.
    pub fn command_tx(&self, source: u32) -> MemoryCommandTx {
        MemoryCommandTx {
            writer: Writer::new(self.0.command(source)),
            source,
        }
    }
    /// The plant's end of the command boards, watching none yet.
    pub fn command_rx(&self) -> MemoryCommandRx {
        MemoryCommandRx {
            hub: self.clone(),
            watched: Vec::new(),
        }
    }
    /// `source`'s status board, its writing end.
    pub fn status_tx(&self, source: u32) -> MemoryStatusTx {
        MemoryStatusTx(self.0.status(source))
    }
    /// The status boards, as a follower reads them.
    pub fn status_rx(&self) -> MemoryStatusRx {
        MemoryStatusRx(self.clone())
    }
}

/// The plant's end of an in-memory sensor board.
#[derive(Debug)]
pub struct MemorySensorTx(Writer<SensorSample>);

impl SensorTx for MemorySensorTx {
    fn publish(&mut self, sample: &SensorSample) -> bool {
        self.0 .0.write(*sample);
        true
    }
    fn readers(&self) -> usize {
        self.0 .0.readers.get()
    }
}

/// A controller's end of an in-memory sensor board.
#[derive(Debug)]
pub struct MemorySensorRx(Reader<SensorSample>);

impl SensorRx for MemorySensorRx {
    fn receive(&mut self) -> Option<SensorSample> {
        self.0.take()
    }
    /// There is no event in memory: returns at once.
    fn wait_event(&self, _timeout: Duration) -> bool {
        false
    }
    fn plant_present(&self) -> bool {
        self.0.board.writers.get() > 0
    }
}

/// A controller's end of its in-memory command board.
#[derive(Debug)]
pub struct MemoryCommandTx {
    writer: Writer<TorqueCommand>,
    source: u32,
}

impl CommandTx for MemoryCommandTx {
    fn publish(&mut self, command: &TorqueCommand) -> bool {
        self.writer.0.write(*command);
        true
    }
    fn source(&self) -> u32 {
        self.source
    }
}

/// The plant's end of the in-memory command boards: the watched sources' plain boards.
#[derive(Debug)]
pub struct MemoryCommandRx {
    hub: Hub,
    watched: Vec<(u32, Reader<TorqueCommand>)>,
}

impl CommandRx for MemoryCommandRx {
    type Error = Infallible;

    fn drain_where(
        &mut self,
        boards: impl Fn(u32) -> u64,
        mut f: impl FnMut(&TorqueCommand, PortId),
    ) -> usize {
        let mut n = 0;
        for (source, reader) in &mut self.watched {
            if boards(*source) & 1 == 0 {
                continue;
            }
            if let Some(cmd) = reader.take() {
                f(&cmd, PortId::board(*source));
                n += 1;
            }
        }
        n
    }
    fn writers(&self) -> usize {
        self.watched
            .iter()
            .filter(|(_, r)| r.board.writers.get() > 0)
            .count()
    }
    fn watch(&mut self, source: u32) -> Result<(), Infallible> {
        if !self.watches(source) {
            self.watched.push((
                source,
                Reader::new(self.hub.0.command(source), |c| (c.seq, c.send_ns), false),
            ));
        }
        Ok(())
    }
    fn unwatch(&mut self, source: u32) {
        self.watched.retain(|(s, _)| *s != source);
    }
    fn watches(&self, source: u32) -> bool {
        self.watched.iter().any(|(s, _)| *s == source)
    }
}

/// A controller's in-memory status board: two entries by the seq's parity, as on iceoryx2,
/// so the status of k − 1 is still there while the incumbent computes k.
#[derive(Debug)]
pub struct MemoryStatusTx(Rc<[Board<ControllerStatus>; 2]>);

impl StatusBoardTx for MemoryStatusTx {
    fn publish(&mut self, status: &ControllerStatus) {
        self.0[(status.seq % 2) as usize].write(*status);
    }
}

/// The in-memory status boards, as a follower reads them.
#[derive(Debug)]
pub struct MemoryStatusRx(Hub);

impl StatusBoardRx for MemoryStatusRx {
    fn of(&self, source: u32, seq: u64) -> Option<ControllerStatus> {
        let boards = self.0 .0.statuses.borrow();
        let entry = &boards.get(&source)?[(seq % 2) as usize];
        let status = entry.value.get();
        (entry.generation.get() > 0 && status.seq == seq && status.source_id == source)
            .then_some(status)
    }
}

/// Simulated time for a lockstep loop in one thread: cycle k starts at k · period, and every
/// reading of the clock moves it on by 1 ns. Whoever shares its [`VirtualTime`] reads the same
/// time base, and moves it on by whole steps where a wait made no progress, so that a wait
/// with a timeout ends soon when nothing will ever answer.
#[derive(Debug)]
pub struct VirtualClock {
    period_ns: u64,
    timeout_ns: u64,
    now: VirtualTime,
}

/// The time base of a [`VirtualClock`], shared (cloning shares it).
#[derive(Debug, Clone, Default)]
pub struct VirtualTime(Rc<Cell<u64>>);

impl VirtualTime {
    /// Reads the time and moves it on by 1 ns.
    pub fn now_ns(&self) -> u64 {
        let now = self.0.get() + 1;
        self.0.set(now);
        now
    }
    /// Moves the time on by `ns` (a wait that made no progress).
    pub fn advance(&self, ns: u64) {
        self.0.set(self.0.get().saturating_add(ns));
    }
}

impl VirtualClock {
    /// Cycles `period_ns` apart; a command may take `timeout_ns` of simulated time.
    pub fn new(period_ns: u64, timeout_ns: u64) -> Self {
        Self {
            period_ns,
            timeout_ns,
            now: VirtualTime::default(),
        }
    }
    /// Its time base, for the other side of the loop.
    pub fn time(&self) -> VirtualTime {
        self.now.clone()
    }
}

impl LoopClock for VirtualClock {
    fn is_lockstep(&self) -> bool {
        true
    }
    fn start(&mut self, seq: u64) -> CycleStart {
        let ideal_ns = seq * self.period_ns;
        let cell = &self.now.0;
        cell.set(cell.get().max(ideal_ns));
        CycleStart {
            ideal_ns,
            actual_ns: cell.get(),
            overruns: 0,
        }
    }
    fn command_deadline(&self, _started: &CycleStart, publish_ns: u64) -> u64 {
        publish_ns + self.timeout_ns
    }
    fn now_ns(&self) -> u64 {
        self.now.now_ns()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(source: u32, seq: u64) -> TorqueCommand {
        TorqueCommand {
            source_id: source,
            seq,
            ..Default::default()
        }
    }

    #[test]
    fn a_sensor_reader_hands_out_each_write_once_starting_with_the_one_in_flight() {
        let hub = Hub::new();
        let mut tx = hub.sensor_tx();
        tx.publish(&SensorSample {
            seq: 1,
            ..Default::default()
        });
        let mut rx = hub.sensor_rx();
        assert_eq!(
            rx.receive().map(|s| s.seq),
            Some(1),
            "the sample in flight, as a blackboard reader hands it out"
        );
        assert_eq!(rx.receive(), None);
        assert!(rx.plant_present());
        assert_eq!(tx.readers(), 1);
        let sample = SensorSample {
            seq: 2,
            ..Default::default()
        };
        tx.publish(&sample);
        assert_eq!(rx.receive(), Some(sample));
        assert_eq!(rx.receive(), None);
        tx.publish(&sample);
        assert_eq!(rx.receive(), None, "a resend of the same sample is not new");
        let later = SensorSample {
            publish_ns: 9,
            ..sample
        };
        tx.publish(&later);
        assert_eq!(
            rx.receive(),
            Some(later),
            "the same seq sent again later is"
        );
        drop(tx);
        assert!(!rx.plant_present());
    }

    #[test]
    fn commands_arrive_with_their_board_and_only_from_watched_sources() {
        let hub = Hub::new();
        let mut rx = hub.command_rx();
        rx.watch(1).unwrap();
        let mut one = hub.command_tx(1);
        let mut two = hub.command_tx(2);
        assert_eq!(rx.writers(), 1);
        one.publish(&command(1, 5));
        two.publish(&command(2, 5));
        let mut got = Vec::new();
        assert_eq!(rx.drain(|c, p| got.push((c.seq, p))), 1);
        assert_eq!(got, vec![(5, PortId::board(1))]);
        rx.watch(2).unwrap();
        assert_eq!(rx.drain(|_, _| {}), 0, "what was on 2 counts as seen");
        two.publish(&command(2, 6));
        assert_eq!(rx.drain_where(|s| u64::from(s != 2), |_, _| {}), 0);
        rx.unwatch(2);
        assert!(!rx.watches(2) && rx.watches(1));
    }

    #[test]
    fn a_status_board_keeps_the_last_two_seqs() {
        let hub = Hub::new();
        let mut tx = hub.status_tx(3);
        let rx = hub.status_rx();
        assert_eq!(rx.of(3, 0), None);
        for seq in 0..3 {
            tx.publish(&ControllerStatus {
                seq,
                source_id: 3,
                ..Default::default()
            });
        }
        assert_eq!(rx.of(3, 0), None, "overwritten by seq 2");
        assert_eq!(rx.of(3, 1).map(|s| s.seq), Some(1));
        assert_eq!(rx.of(3, 2).map(|s| s.seq), Some(2));
        assert_eq!(rx.of(4, 2), None);
    }

    #[test]
    fn virtual_time_starts_each_cycle_at_its_instant_and_moves_on_when_read() {
        let mut clock = VirtualClock::new(2_500_000, 1_000);
        let start = clock.start(2);
        assert_eq!((start.ideal_ns, start.actual_ns), (5_000_000, 5_000_000));
        let now = clock.now_ns();
        assert!(now > 5_000_000 && clock.now_ns() > now);
        assert_eq!(clock.command_deadline(&start, now), now + 1_000);
        let shared = clock.time();
        shared.advance(1_000_000);
        assert!(clock.now_ns() > now + 1_000_000, "one time base");
        assert_eq!(clock.start(2).actual_ns, clock.now_ns() - 1, "never back");
    }
}
