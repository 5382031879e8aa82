//! Whose board the plant applies when it is bound: the plant checks the process behind the
//! writer of every command board it watches against what it was told at start (the run key's
//! keyed boards, the expected controllers' pids, the children of the launcher) and what an
//! authorised handover admitted since.
//!
//! The hard thread reads one atomic per board ([`TrustTable::trusted`]); a helper thread
//! ([`spawn_watch`]) lists the boards' writers every [`WATCH_PERIOD`], finds the process
//! behind each (iceoryx2 node id → node → pid, and the pid's parent from `/proc`), and moves
//! each board through [`BoardState`]. A board's commands are applied only while it is
//! [`BoardState::Trusted`]; a writer that is not allowed is named once on stderr and in
//! plant.json (`foreign_writers`).
//!
//! A keyed board (`torqueloop_proto::bind`) has one writer entry, taken for good by the first
//! writer: once a bound controller took it nobody else can write it, and when that controller
//! is gone the board is retired (its successor writes the next board). A plain board (a plant
//! given only `--expect-controller`) keeps its eight writer generations, so between a bound
//! controller's death and the next listing (≤ [`WATCH_PERIOD`]) a process that takes its writer
//! could be applied: the run key closes that window.

use crate::startup;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use torqueloop_proto::bind::{keyed_command_board_name, RunKey};
use torqueloop_report::artifacts::{ForeignWriter, PlantFile};
use torqueloop_rt::helpers::{HelperError, Helpers};
use torqueloop_transport::{blackboard, PortId};

/// How often the helper lists the boards' writers (a restarted controller is applied within
/// about this long after it took its board).
pub const WATCH_PERIOD: Duration = Duration::from_millis(10);
/// How often a bound plant looks for writers on the plain boards of its sources (which it
/// never reads), to name them.
pub const PLAIN_BOARD_PERIOD: Duration = Duration::from_millis(500);
/// Writers' processes the helper remembers (forgotten all at once past this).
const WRITERS_REMEMBERED: usize = 256;
/// Boards a source may have at most (controller starts of one run: `--max-restarts` + 1).
pub const MAX_BOARDS_PER_SOURCE: u32 = 64;

/// What the plant was told about who may drive the arm.
#[derive(Debug, Clone, Default)]
pub struct Binding {
    /// The run key: read the keyed boards (`torqueloop_proto::bind`) instead of the plain ones.
    pub key: Option<RunKey>,
    /// Keyed boards per source (controller starts the run allows).
    pub boards_per_source: u32,
    /// Processes allowed to write any watched board (`--expect-controller`).
    pub expected_pids: Vec<u32>,
    /// Children of this process are allowed (`--controllers-of`: the launcher's pid).
    pub children_of: Option<u32>,
}

impl Binding {
    /// Whether the plant is bound at all (otherwise any writer of a watched board is applied,
    /// as the unbound protocol says).
    pub fn enabled(&self) -> bool {
        self.key.is_some() || !self.expected_pids.is_empty() || self.children_of.is_some()
    }

    /// Whether a pid rule applies (otherwise the key alone binds: any writer of a keyed board).
    fn has_pid_rule(&self) -> bool {
        !self.expected_pids.is_empty() || self.children_of.is_some()
    }

    /// The boards to watch for `source` on `instance`: its keyed boards, or its plain one.
    pub fn boards(&self, instance: &str, source: u32) -> Vec<String> {
        match &self.key {
            Some(key) => (0..self.boards_per_source.max(1))
                .map(|i| keyed_command_board_name(instance, source, &key.board_tag(source, i)))
                .collect(),
            None => vec![torqueloop_proto::services::command(instance, source)],
        }
    }
}

pub use torqueloop_cycle::collect::BoardState;

fn state_from_u8(v: u8) -> BoardState {
    match v {
        1 => BoardState::Trusted,
        2 => BoardState::Foreign,
        3 => BoardState::Retired,
        _ => BoardState::Unknown,
    }
}

/// One watched board, as the helper and the hard thread share it.
#[derive(Debug)]
pub struct BoardTrust {
    /// Its port id ([`PortId::board_at`]).
    pub port: PortId,
    /// Its source.
    pub source: u32,
    /// Its service name.
    pub name: String,
    /// Whether it is keyed (one writer entry, retired after its writer).
    pub keyed: bool,
    state: AtomicU8,
    /// Whether the helper has seen a writer on it (before that the loop does not read it).
    written: AtomicBool,
}

impl BoardTrust {
    /// Where it stands now.
    pub fn state(&self) -> BoardState {
        state_from_u8(self.state.load(Ordering::Acquire))
    }
    fn set(&self, s: BoardState) {
        self.state.store(s as u8, Ordering::Release);
        if s == BoardState::Trusted {
            self.written.store(true, Ordering::Release);
        }
    }
}

/// The watched boards and where each stands. Fixed at start-up.
#[derive(Debug)]
pub struct TrustTable {
    /// Source by source, board by board: board i of `sources[j]` is `boards[j * per + i]`.
    boards: Vec<BoardTrust>,
    sources: Vec<u32>,
    per: usize,
    /// Per source (in `sources` order), the boards the loop reads: bit i set once board i had a
    /// writer, cleared when it is retired.
    readable: Vec<std::sync::atomic::AtomicU64>,
}

impl TrustTable {
    /// The boards of `sources` that `binding` watches on `instance`, none trusted yet.
    pub fn new(binding: &Binding, instance: &str, sources: &[u32]) -> Self {
        let per = binding.boards(instance, 0).len();
        let boards = sources
            .iter()
            .flat_map(|&source| {
                binding
                    .boards(instance, source)
                    .into_iter()
                    .enumerate()
                    .map(move |(i, name)| BoardTrust {
                        port: PortId::board_at(source, i as u32),
                        source,
                        name,
                        keyed: binding.key.is_some(),
                        state: AtomicU8::new(BoardState::Unknown as u8),
                        written: AtomicBool::new(false),
                    })
            })
            .collect();
        Self {
            boards,
            sources: sources.to_vec(),
            per,
            readable: sources
                .iter()
                .map(|_| std::sync::atomic::AtomicU64::new(0))
                .collect(),
        }
    }

    /// The boards of `source` the loop reads, as a bit mask for `CommandRx::drain_where`: those
    /// that had a writer and are not retired (a keyed board of a later controller start, or of
    /// a controller gone, is skipped, so the loop's poll costs the same however many restarts
    /// the run allows). Cost: a compare per watched source and one atomic load.
    #[inline]
    pub fn readable(&self, source: u32) -> u64 {
        self.sources
            .iter()
            .position(|&s| s == source)
            .map_or(0, |j| self.readable[j].load(Ordering::Acquire))
    }

    /// Sets board `i`'s state by hand (tests and benchmarks of the loop's side).
    #[doc(hidden)]
    pub fn set_for_test(&self, i: usize, s: BoardState) {
        self.boards[i].set(s);
        self.refresh_readable(i);
    }

    /// Updates board `i`'s bit of the loop's read mask from its state.
    fn refresh_readable(&self, i: usize) {
        let (j, bit) = (i / self.per, 1u64 << (i % self.per));
        let b = &self.boards[i];
        if b.written.load(Ordering::Acquire) && b.state() != BoardState::Retired {
            self.readable[j].fetch_or(bit, Ordering::AcqRel);
        } else {
            self.readable[j].fetch_and(!bit, Ordering::AcqRel);
        }
    }

    /// The board of `port`, found by arithmetic (its source's position, its index).
    #[inline]
    fn board(&self, port: PortId) -> Option<&BoardTrust> {
        let source = port.source();
        let index = port.board_index() as usize;
        let j = self.sources.iter().position(|&s| s == source)?;
        (index < self.per)
            .then(|| self.boards.get(j * self.per + index))
            .flatten()
    }

    /// Whether commands from `port` may be applied. Cost: a few compares and one atomic load;
    /// no allocation, no lock.
    #[inline]
    pub fn trusted(&self, port: PortId) -> bool {
        self.state(port) == BoardState::Trusted
    }

    /// Where the board of `port` stands ([`BoardState::Foreign`] for a port not watched).
    /// Same cost as [`TrustTable::trusted`].
    #[inline]
    pub fn state(&self, port: PortId) -> BoardState {
        self.board(port)
            .map_or(BoardState::Foreign, BoardTrust::state)
    }

    /// Boards of `source` that are trusted now (the startup check counts them as its
    /// controllers).
    pub fn trusted_of(&self, source: u32) -> usize {
        self.boards
            .iter()
            .filter(|b| b.source == source && b.state() == BoardState::Trusted)
            .count()
    }

    /// The watched boards.
    pub fn boards(&self) -> &[BoardTrust] {
        &self.boards
    }
}

impl torqueloop_cycle::collect::WriterTrust for TrustTable {
    fn state(&self, port: PortId) -> BoardState {
        TrustTable::state(self, port)
    }
    fn readable(&self, source: u32) -> u64 {
        TrustTable::readable(self, source)
    }
}

/// Standbys an authorised handover request admitted: (source, pid). Written by the handover
/// worker, read by the helper; never touched by the hard thread.
pub type Admissions = Arc<Mutex<Vec<(u32, u32)>>>;

/// The foreign writers seen so far, for plant.json (bounded).
#[derive(Debug, Default)]
pub struct ForeignLog {
    /// The first [`PlantFile::MAX_LISTED`].
    pub listed: Vec<ForeignWriter>,
}

impl ForeignLog {
    fn note(&mut self, w: ForeignWriter) {
        if self.listed.len() < PlantFile::MAX_LISTED
            && !self
                .listed
                .iter()
                .any(|o| o.board == w.board && o.pid == w.pid)
        {
            torqueloop_rt::say!(
                "plant: {} is written by {} (pid {}), which is not a controller this plant is bound to: its commands are never applied",
                w.board, w.name, w.pid
            );
            self.listed.push(w);
        }
    }
}

/// A writer's process, as the helper found it.
#[derive(Debug, Clone)]
struct Writer {
    name: String,
    pid: u32,
    /// Allowed by the start-up rules (expected pid, child of the launcher, or the key alone).
    by_rule: bool,
}

/// The parent of `pid`, from `/proc/<pid>/stat` (`None` if it is gone).
pub fn parent_of(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "pid (comm) state ppid …": comm may hold spaces and parentheses; the last ')' ends it.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(1)?.parse().ok()
}

/// The helper: what it keeps between listings.
struct Watch {
    instance: String,
    binding: Binding,
    table: Arc<TrustTable>,
    admitted: Admissions,
    foreign: Arc<Mutex<ForeignLog>>,
    started: Instant,
    /// The boards, opened on the helper's own node (in table order).
    boards: Vec<Option<blackboard::Board>>,
    /// The writer node each trusted board was bound to.
    bound_node: Vec<Option<u128>>,
    /// Processes behind node ids seen.
    writers: HashMap<u128, Writer>,
    node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    last_plain: Instant,
}

impl Watch {
    fn writer(&mut self, id: u128) -> Option<Writer> {
        if let Some(w) = self.writers.get(&id) {
            return Some(w.clone());
        }
        let node = torqueloop_proto::ipc::live_nodes(&self.instance, |_| true)
            .into_iter()
            .find(|n| n.id == id)?;
        let by_rule = !self.binding.has_pid_rule()
            || self.binding.expected_pids.contains(&node.pid)
            || self
                .binding
                .children_of
                .is_some_and(|p| parent_of(node.pid) == Some(p));
        let w = Writer {
            name: node.name,
            pid: node.pid,
            by_rule,
        };
        // Bounded, whatever a process that keeps making writers does: the bound writers are
        // kept in `bound_node` and looked up again when needed.
        if self.writers.len() >= WRITERS_REMEMBERED {
            self.writers.clear();
        }
        self.writers.insert(id, w.clone());
        Some(w)
    }

    fn admitted(&self, source: u32, pid: u32) -> bool {
        self.admitted
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .contains(&(source, pid))
    }

    fn name_foreign(&self, board: &str, source: u32, w: &Writer) {
        self.foreign
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .note(ForeignWriter {
                board: board.to_owned(),
                source,
                name: w.name.clone(),
                pid: w.pid,
                first_seen_s: self.started.elapsed().as_secs_f64(),
            });
    }

    fn poll(&mut self) {
        let table = self.table.clone();
        for (i, b) in table.boards.iter().enumerate() {
            let (source, keyed, name) = (b.source, b.keyed, b.name.clone());
            if self.boards[i].is_none() {
                self.boards[i] = blackboard::open_existing_command_board(&self.node, &name);
            }
            let Some(board) = &self.boards[i] else {
                continue;
            };
            let ids = blackboard::writer_node_ids(board);
            let state = b.state();
            let Some(&id) = ids.first() else {
                if state == BoardState::Trusted {
                    // Its controller left: a keyed board is never written again; a plain board
                    // waits for a writer to verify.
                    b.set(if keyed {
                        BoardState::Retired
                    } else {
                        BoardState::Unknown
                    });
                    self.bound_node[i] = None;
                } else if state == BoardState::Foreign {
                    b.set(BoardState::Unknown);
                }
                continue;
            };
            b.written.store(true, Ordering::Release);
            let Some(w) = self.writer(id) else {
                // Its node is not alive (being cleaned up): nothing new can come from it.
                continue;
            };
            let allowed = w.by_rule || self.admitted(source, w.pid);
            match state {
                BoardState::Retired => {
                    if self.bound_node[i] != Some(id) {
                        self.name_foreign(&name, source, &w);
                    }
                }
                BoardState::Trusted if self.bound_node[i] == Some(id) => {
                    if !allowed {
                        b.set(BoardState::Foreign);
                        self.bound_node[i] = None;
                    }
                }
                BoardState::Trusted => {
                    // Another writer replaced the bound one between two listings.
                    b.set(if keyed {
                        BoardState::Retired
                    } else {
                        BoardState::Unknown
                    });
                    self.bound_node[i] = None;
                    if !allowed {
                        self.name_foreign(&name, source, &w);
                    }
                }
                BoardState::Unknown | BoardState::Foreign => {
                    if allowed {
                        self.bound_node[i] = Some(id);
                        b.set(BoardState::Trusted);
                    } else {
                        b.set(BoardState::Foreign);
                        self.name_foreign(&name, source, &w);
                    }
                }
            }
        }
        for i in 0..table.boards.len() {
            table.refresh_readable(i);
        }
        if self.binding.key.is_some() && self.last_plain.elapsed() >= PLAIN_BOARD_PERIOD {
            self.last_plain = Instant::now();
            self.name_plain_writers();
        }
    }

    /// A bound plant never reads its sources' plain boards; whoever writes one is named.
    fn name_plain_writers(&mut self) {
        let mut sources: Vec<u32> = self.table.boards.iter().map(|b| b.source).collect();
        sources.dedup();
        for source in sources {
            let name = torqueloop_proto::services::command(&self.instance, source);
            let Some(board) = blackboard::open_existing_command_board(&self.node, &name) else {
                continue;
            };
            for id in blackboard::writer_node_ids(&board) {
                if let Some(w) = self.writer(id) {
                    self.name_foreign(&name, source, &w);
                }
            }
        }
    }
}

/// Starts the `trust` helper for `table` among the plant's `helpers`.
pub fn spawn_watch(
    helpers: &mut Helpers,
    instance: &str,
    binding: Binding,
    table: Arc<TrustTable>,
    admitted: Admissions,
    foreign: Arc<Mutex<ForeignLog>>,
) -> Result<(), HelperError> {
    let instance = instance.to_owned();
    helpers.spawn("trust", {
        move |stop| {
            let node = match torqueloop_proto::ipc::node(&instance, "torqueloop-plant-trust") {
                Ok(n) => n,
                Err(e) => {
                    // Nothing is ever trusted: the plant applies no command (fail closed).
                    torqueloop_rt::say!(
                        "plant: {e}; no controller can be verified, so none is applied"
                    );
                    return;
                }
            };
            let n = table.boards.len();
            let mut w = Watch {
                instance,
                binding,
                table,
                admitted,
                foreign,
                started: Instant::now(),
                boards: (0..n).map(|_| None).collect(),
                bound_node: vec![None; n],
                writers: HashMap::new(),
                node,
                last_plain: Instant::now() - PLAIN_BOARD_PERIOD,
            };
            while !stop.requested() {
                w.poll();
                std::thread::sleep(WATCH_PERIOD);
            }
        }
    })?;
    Ok(())
}

/// Peers for the start-up check of a bound plant: its controllers are the trusted boards of
/// the active source.
pub fn peers(table: &TrustTable, active: u32, base: startup::Peers) -> startup::Peers {
    startup::Peers {
        controllers: table.trusted_of(active),
        ..base
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use torqueloop_cycle::collect::{port_verdict, Verdict, WriterTrust};
    use torqueloop_proto::{TorqueCommand, LAYOUT_VERSION};

    #[test]
    fn the_loop_sees_a_board_as_the_trust_table_has_it() {
        let binding = Binding {
            expected_pids: vec![1],
            ..Default::default()
        };
        let table = TrustTable::new(&binding, "lab", &[1]);
        let board = PortId::board(1);
        let cmd = TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id: 1,
            ..Default::default()
        };
        let expected = [
            (BoardState::Unknown, Verdict::Unverified),
            (BoardState::Foreign, Verdict::Unbound),
            (BoardState::Trusted, Verdict::Admit),
            (BoardState::Retired, Verdict::Unbound),
        ];
        for (state, verdict) in expected {
            if state != BoardState::Unknown {
                table.set_for_test(0, state);
            }
            assert_eq!(WriterTrust::state(&table, board), state);
            assert_eq!(port_verdict(&cmd, board, &table), verdict, "{state:?}");
        }
        assert_eq!(WriterTrust::readable(&table, 9), 0, "no such source");
    }

    #[test]
    fn the_parent_of_this_process_is_read_from_proc() {
        // SAFETY: getppid has no preconditions and cannot fail.
        let ppid = unsafe { libc::getppid() } as u32;
        assert_eq!(parent_of(std::process::id()), Some(ppid));
        assert_eq!(parent_of(u32::MAX - 1), None);
    }

    #[test]
    fn a_bound_plant_watches_one_keyed_board_per_controller_start_and_trusts_none_at_first() {
        let key = RunKey::from_hex("000102030405060708090a0b0c0d0e0f").unwrap();
        let binding = Binding {
            key: Some(key.clone()),
            boards_per_source: 3,
            children_of: Some(1),
            ..Default::default()
        };
        assert!(binding.enabled());
        let table = TrustTable::new(&binding, "lab", &[1, 2]);
        assert_eq!(table.boards().len(), 6);
        let b = &table.boards()[4];
        assert_eq!(b.source, 2);
        assert_eq!(
            b.name,
            format!("torqueloop/lab/command/2/{}", key.board_tag(2, 1))
        );
        assert_eq!(b.port, PortId::board_at(2, 1));
        assert!(table.boards().iter().all(|b| !table.trusted(b.port)));
        assert_eq!(table.readable(2), 0, "nobody wrote one yet");
        b.set(BoardState::Trusted);
        table.refresh_readable(4);
        assert_eq!(table.readable(2), 0b10, "board 1 of source 2");
        assert_eq!(table.readable(1), 0);
        b.set(BoardState::Retired);
        table.refresh_readable(4);
        assert_eq!(table.readable(2), 0, "a retired board is not read");
        assert!(!table.trusted(PortId::board_at(2, 1)));
        b.set(BoardState::Trusted);
        assert!(table.trusted(PortId::board_at(2, 1)));
        assert!(!table.trusted(PortId::board_at(2, 0)));
        assert_eq!(table.trusted_of(2), 1);
        assert!(!table.trusted(PortId::board_at(2, 3)), "no such board");
        assert!(!table.trusted(PortId::board_at(9, 0)), "no such source");
        assert!(!Binding::default().enabled());
        assert_eq!(
            Binding {
                expected_pids: vec![7],
                ..Default::default()
            }
            .boards("lab", 1),
            vec!["torqueloop/lab/command/1".to_string()]
        );
    }
}
