//! The hard path over iceoryx2 0.10's blackboard pattern.
//!
//! # Services
//!
//! | service | key (u64) → value | writer (iceoryx2 allows exactly 1) | readers |
//! |---|---|---|---|
//! | `torqueloop/<instance>/sensor` | 0 → `torqueloop::SensorSample` | the plant | controllers, monitors: ≤ [`SENSOR_MAX_READERS`] |
//! | `torqueloop/<instance>/command/<source>` | 0 → `torqueloop::TorqueCommand` | the controller with `--source-id <source>` | the plant (a monitor): ≤ [`COMMAND_MAX_READERS`] |
//! | `torqueloop/<instance>/sample-ready` (event) | — | the plant notifies after each sample | controllers with `ipc.wait = "event"` |
//!
//! # Who creates what
//!
//! Either side opens a board or, if it does not exist yet, creates it, with the same limits
//! (readers as above, ≤ [`MAX_NODES`] nodes) and the initial value `Default::default()` (all
//! zero: `layout_version` 0, `publish_ns`/`send_ns` 0), so start-up order does not matter:
//! the plant creates the sensor board and the boards of the sources it watches if it comes
//! first, a controller creates the sensor board and its own command board if it does. A board
//! lives while any process holds it; a value outlives its writer (a restarted controller finds
//! the last command of its predecessor there; the plant, having marked it seen, ignores it).
//!
//! # New values
//!
//! A reader keeps the last `BlackboardValue` it copied and first asks the entry whether it is
//! still current (`is_up_to_date`: one atomic load of the generation counter, no copy). Only if
//! not does it copy the value (`get`), and it hands the value out only if its identity differs
//! from the last handed out: `(seq, publish_ns)` for samples, `(seq, send_ns)` for commands
//! (the generation counter may report a change that is not one; the identity filters those, and
//! a restarted plant's seq 0 is still new). The sensor board's initial value (`publish_ns` 0) is
//! never handed out; a command board's value when the plant starts watching counts as seen.
//!
//! # Authority
//!
//! iceoryx2 gives a blackboard one writer slot: while a controller of source s lives, creating a
//! second writer on `…/command/s` fails (`WriterCreateError::ExceedsMaxSupportedWriters`;
//! [`CommandWriter::open`] reports [`TransportError::WriterTaken`] with the holder's name and
//! pid), and the same holds for a second plant on the sensor board. So a command read from
//! board s was written by the process that holds s: its port is [`PortId::board`]`(s)`, and a
//! `source_id` other than s is an impostor.

use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::reader::{BlackboardValue, EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, Writer, WriterCreateError};
use iceoryx2::prelude::{PortFactory as _, ZeroCopySend};
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::port_factory::blackboard::PortFactory;
use iceoryx2::service::service_name::ServiceName;
use torqueloop_proto::{services, ControllerStatus, SensorSample, TorqueCommand};

use crate::{PortId, SensorOptions, Service, TransportError, MAX_WATCHED};

/// The board key of the first entry of every board.
pub const KEY: u64 = 0;
/// Writer generations of every board ([`services::BOARD_GENERATIONS`]). A board outlives its
/// writers while any reader holds it: after this many killed writers, restart the readers (the
/// plant for a command board, the controllers for the sensor board).
pub const GENERATIONS: u64 = services::BOARD_GENERATIONS;
/// Readers a sensor board admits (controllers, monitors): [`services::SENSOR_BOARD`].
pub const SENSOR_MAX_READERS: usize = services::SENSOR_BOARD.max_readers;
/// Readers a command board admits (the plant, a monitor, spares): [`services::COMMAND_BOARD`].
pub const COMMAND_MAX_READERS: usize = services::COMMAND_BOARD.max_readers;
/// Nodes that may hold one board.
pub const MAX_NODES: usize = services::SENSOR_BOARD.max_nodes;
/// Tries of open-or-create before giving up (a board being created or torn down by another
/// process at the same moment).
const OPEN_TRIES: u32 = 50;

/// A blackboard service of this protocol (u64 keys).
pub type Board = PortFactory<Service, u64>;
/// A writer with the entry handles of its generation (the entries first: they drop first).
type WriterPorts<T> = (Vec<EntryHandleMut<Service, u64, T>>, Writer<Service, u64>);
/// A reader with the entry handles of every generation.
type ReaderPorts<T> = (Vec<EntryHandle<Service, u64, T>>, Reader<Service, u64>);

/// Opens board `name` or creates it with one entry [`KEY`] → `T::default()`.
pub fn open_or_create<T: ZeroCopySend + Copy + Default + 'static>(
    node: &Node<Service>,
    name: &str,
    max_readers: usize,
) -> Result<Board, TransportError> {
    let keys: Vec<u64> = (0..GENERATIONS).collect();
    open_or_create_keys::<T>(node, name, max_readers, &keys)
}

/// Opens board `name` or creates it with an entry `key` → `T::default()` per key.
pub fn open_or_create_keys<T: ZeroCopySend + Copy + Default + 'static>(
    node: &Node<Service>,
    name: &str,
    max_readers: usize,
    keys: &[u64],
) -> Result<Board, TransportError> {
    let error = |reason: String| TransportError::Service {
        service: name.to_owned(),
        reason,
    };
    let service_name: ServiceName = name
        .try_into()
        .map_err(|e| error(format!("invalid service name: {e:?}")))?;
    let mut last = String::new();
    for _ in 0..OPEN_TRIES {
        match node
            .service_builder(&service_name)
            .blackboard_opener::<u64>()
            .max_readers(max_readers)
            .max_nodes(MAX_NODES)
            .open()
        {
            Ok(board) => return Ok(board),
            Err(BlackboardOpenError::DoesNotExist) => {}
            // Transient while another process creates or removes it: a static config read
            // while its creator is still writing it does not deserialize ("corrupted").
            Err(
                e @ (BlackboardOpenError::IsMarkedForDestruction
                | BlackboardOpenError::HangsInCreation
                | BlackboardOpenError::ServiceInCorruptedState
                | BlackboardOpenError::InternalFailure),
            ) => {
                last = format!("{e:?}");
                std::thread::sleep(Duration::from_millis(2));
                continue;
            }
            Err(e) => {
                return Err(error(format!(
                    "{e:?} (another process created it with other limits, types or iceoryx2 version; stop it or use another ipc.instance)"
                )))
            }
        }
        let mut creator = node
            .service_builder(&service_name)
            .blackboard_creator::<u64>()
            .max_readers(max_readers)
            .max_nodes(MAX_NODES);
        for key in keys {
            creator = creator.add_with_default::<T>(*key);
        }
        match creator.create() {
            Ok(board) => return Ok(board),
            Err(
                e @ (BlackboardCreateError::AlreadyExists
                | BlackboardCreateError::IsBeingCreatedByAnotherInstance),
            ) => {
                last = format!("{e:?}");
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(error(format!("{e:?}"))),
        }
    }
    Err(error(format!(
        "still racing with another process after {OPEN_TRIES} tries: {last}"
    )))
}

/// The iceoryx2 node ids (`UniqueNodeId::value`) of `board`'s writers (at most one).
/// Allocates: for helper threads and start-up.
pub fn writer_node_ids(board: &Board) -> Vec<u128> {
    let mut ids = Vec::new();
    board.dynamic_config().list_writers(|w| {
        ids.push(w.node_id.value());
        iceoryx2::prelude::CallbackProgression::Continue
    });
    ids
}

/// Opens command board `name` if it exists (never creates it), with the command boards'
/// limits; `None` if it does not exist or cannot be opened.
pub fn open_existing_command_board(node: &Node<Service>, name: &str) -> Option<Board> {
    let service_name: ServiceName = name.try_into().ok()?;
    node.service_builder(&service_name)
        .blackboard_opener::<u64>()
        .max_readers(COMMAND_MAX_READERS)
        .max_nodes(MAX_NODES)
        .open()
        .ok()
}

/// The writer of `board` and the entries of the first free generation (`per` entries per
/// generation, keys `g·per … g·per + per − 1`), or [`TransportError::WriterTaken`] naming the
/// holder. A holder that died is cleaned up (iceoryx2's dead-node detection) and the creation
/// retried.
fn writer<T: ZeroCopySend + Copy + 'static>(
    node: &Node<Service>,
    instance: &str,
    board: &Board,
    name: &str,
    per: u64,
    generations: u64,
) -> Result<WriterPorts<T>, TransportError> {
    let port_error = |reason: String| TransportError::Port {
        port: "writer",
        service: name.to_owned(),
        reason,
    };
    let _ = node.try_cleanup_dead_nodes();
    let mut created = board.writer_builder().create();
    for _ in 0..20 {
        if !matches!(created, Err(WriterCreateError::ExceedsMaxSupportedWriters)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
        let _ = node.try_cleanup_dead_nodes();
        created = board.writer_builder().create();
    }
    let writer = match created {
        Ok(w) => w,
        Err(WriterCreateError::ExceedsMaxSupportedWriters) => {
            return Err(TransportError::WriterTaken {
                service: name.to_owned(),
                holders: crate::holders(instance, &writer_node_ids(board)),
            });
        }
        Err(e) => return Err(port_error(format!("{e:?}"))),
    };
    for g in 0..generations {
        let entries: Result<Vec<_>, _> = (0..per)
            .map(|k| writer.entry::<T>(&(g * per + k)))
            .collect();
        if let Ok(entries) = entries {
            return Ok((entries, writer));
        }
    }
    if generations == 1 {
        return Err(port_error(
            "its one writer entry is held by a writer that was killed: this keyed board belongs to one controller start; start the controller with the next --board".into(),
        ));
    }
    Err(port_error(format!(
        "all {GENERATIONS} writer generations of the board are held by writers that were killed (iceoryx2 0.10 keeps a killed writer's entry); stop the processes that read it (for a command board the plant, for the sensor board the controllers) so the board is made anew"
    )))
}

/// A reader of `board` with the entries of every generation (`per` per generation).
fn reader_all<T: ZeroCopySend + Copy + 'static>(
    board: &Board,
    name: &str,
    per: u64,
    generations: u64,
) -> Result<ReaderPorts<T>, TransportError> {
    let port_error = |reason: String| TransportError::Port {
        port: "reader",
        service: name.to_owned(),
        reason,
    };
    let reader = board
        .reader_builder()
        .create()
        .map_err(|e| port_error(format!("{e:?}")))?;
    let entries = (0..generations * per)
        .map(|key| {
            reader.entry::<T>(&key).map_err(|e| {
                port_error(format!(
                    "entry {key}: {e:?} (not a {} board of this build)",
                    core::any::type_name::<T>()
                ))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((entries, reader))
}

/// The plant's writer on the sensor board. Fields drop in order: entry, writer, board.
pub struct SensorWriter {
    entry: EntryHandleMut<Service, u64, SensorSample>,
    _spare: Vec<EntryHandleMut<Service, u64, SensorSample>>,
    notifier: Option<Notifier<Service>>,
    _writer: Writer<Service, u64>,
    board: Board,
}

impl SensorWriter {
    /// Opens (or creates) the sensor board and takes its one writer slot: a second plant on
    /// the instance gets [`TransportError::WriterTaken`].
    pub fn open(
        node: &Node<Service>,
        instance: &str,
        options: SensorOptions,
    ) -> Result<Self, TransportError> {
        let name = services::sensor(instance);
        let board = open_or_create::<SensorSample>(node, &name, SENSOR_MAX_READERS)?;
        let (mut entries, writer) =
            writer::<SensorSample>(node, instance, &board, &name, 1, GENERATIONS)?;
        Ok(Self {
            entry: entries.remove(0),
            _spare: entries,
            notifier: crate::notifier(node, instance, options)?,
            _writer: writer,
            board,
        })
    }
}

impl crate::SensorTx for SensorWriter {
    #[inline]
    fn publish(&mut self, sample: &SensorSample) -> bool {
        self.entry.update_with_copy(*sample);
        if let Some(n) = &self.notifier {
            let _ = n.notify();
        }
        true
    }
    fn readers(&self) -> usize {
        self.board.dynamic_config().number_of_readers()
    }
}

/// The newest value of an entry if it is not the last one handed out.
struct Follower<T: Copy> {
    last: Option<BlackboardValue<T>>,
    handed: (u64, u64),
}

impl<T: Copy> Follower<T> {
    #[inline]
    fn poll(
        &mut self,
        entry: &EntryHandle<Service, u64, T>,
        identity: impl Fn(&T) -> (u64, u64),
    ) -> Option<T> {
        if let Some(last) = &self.last {
            if entry.is_up_to_date(last) {
                return None;
            }
        }
        let value = entry.get();
        let v = *value;
        self.last = Some(value);
        let id = identity(&v);
        if id == self.handed {
            return None;
        }
        self.handed = id;
        Some(v)
    }
}

/// A controller's reader on the sensor board.
pub struct SensorReader {
    /// One per generation: only the live writer's entry changes.
    followers: Vec<Follower<SensorSample>>,
    entries: Vec<EntryHandle<Service, u64, SensorSample>>,
    listener: Option<Listener<Service>>,
    _reader: Reader<Service, u64>,
    board: Board,
}

impl SensorReader {
    /// Opens (or creates) the sensor board and a reader.
    pub fn open(
        node: &Node<Service>,
        instance: &str,
        options: SensorOptions,
    ) -> Result<Self, TransportError> {
        let name = services::sensor(instance);
        let board = open_or_create::<SensorSample>(node, &name, SENSOR_MAX_READERS)?;
        let (entries, reader) = reader_all::<SensorSample>(&board, &name, 1, GENERATIONS)?;
        // The newest sample on the board is the live plant's (a lockstep plant waits for its
        // answer): handed out at the first receive. What dead plants left on the other
        // generations is old: seen. (seq 0, publish_ns 0), the initial value, is never handed.
        let newest = entries
            .iter()
            .map(|e| e.get().publish_ns)
            .enumerate()
            .max_by_key(|&(_, ns)| ns)
            .map(|(i, _)| i);
        let followers = entries
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let now = e.get();
                if Some(i) == newest {
                    Follower {
                        last: None,
                        handed: (0, 0),
                    }
                } else {
                    let handed = (now.seq, now.publish_ns);
                    Follower {
                        last: Some(now),
                        handed,
                    }
                }
            })
            .collect();
        Ok(Self {
            followers,
            entries,
            listener: crate::listener(node, instance, options)?,
            _reader: reader,
            board,
        })
    }
}

impl crate::SensorRx for SensorReader {
    #[inline]
    fn receive(&mut self) -> Option<SensorSample> {
        let mut newest = None;
        for (f, e) in self.followers.iter_mut().zip(&self.entries) {
            if let Some(s) = f.poll(e, |s| (s.seq, s.publish_ns)) {
                newest = Some(s);
            }
        }
        newest
    }
    fn wait_event(&self, timeout: Duration) -> bool {
        crate::wait_on(self.listener.as_ref(), timeout)
    }
    fn plant_present(&self) -> bool {
        self.board.dynamic_config().number_of_writers() > 0
    }
}

/// A controller's writer on its own command board.
pub struct CommandWriter {
    source: u32,
    entry: EntryHandleMut<Service, u64, TorqueCommand>,
    _spare: Vec<EntryHandleMut<Service, u64, TorqueCommand>>,
    _writer: Writer<Service, u64>,
    _board: Board,
}

impl CommandWriter {
    /// Opens (or creates) `torqueloop/<instance>/command/<source>` and takes its one writer
    /// slot: while another live process holds it, [`TransportError::WriterTaken`].
    pub fn open(node: &Node<Service>, instance: &str, source: u32) -> Result<Self, TransportError> {
        let name = services::command(instance, source);
        Self::open_named(node, instance, source, &name, GENERATIONS)
    }

    /// Opens (or creates) the keyed board `name` (`torqueloop_proto::bind`) of `source`, with
    /// its single writer entry: the board of one controller start, which nobody else can
    /// write once this writer took it.
    pub fn open_keyed(
        node: &Node<Service>,
        instance: &str,
        source: u32,
        name: &str,
    ) -> Result<Self, TransportError> {
        Self::open_named(node, instance, source, name, 1)
    }

    fn open_named(
        node: &Node<Service>,
        instance: &str,
        source: u32,
        name: &str,
        generations: u64,
    ) -> Result<Self, TransportError> {
        let keys: Vec<u64> = (0..generations).collect();
        let board = open_or_create_keys::<TorqueCommand>(node, name, COMMAND_MAX_READERS, &keys)?;
        let (mut entries, writer) =
            writer::<TorqueCommand>(node, instance, &board, name, 1, generations)?;
        Ok(Self {
            source,
            entry: entries.remove(0),
            _spare: entries,
            _writer: writer,
            _board: board,
        })
    }
}

impl crate::CommandTx for CommandWriter {
    #[inline]
    fn publish(&mut self, command: &TorqueCommand) -> bool {
        self.entry.update_with_copy(*command);
        true
    }
    fn source(&self) -> u32 {
        self.source
    }
}

/// One command board being read.
struct BoardRead {
    /// [`PortId::board_at`] of it.
    port: PortId,
    /// One per generation: only the live writer's entry changes.
    followers: Vec<Follower<TorqueCommand>>,
    entries: Vec<EntryHandle<Service, u64, TorqueCommand>>,
    _reader: Reader<Service, u64>,
    board: Board,
}

impl BoardRead {
    /// A reader of board `name` (`generations` entries): what is on it now was written
    /// before the plant listened, so it counts as seen.
    fn open(
        node: &Node<Service>,
        name: &str,
        port: PortId,
        generations: u64,
    ) -> Result<Self, TransportError> {
        let keys: Vec<u64> = (0..generations).collect();
        let board = open_or_create_keys::<TorqueCommand>(node, name, COMMAND_MAX_READERS, &keys)?;
        let (entries, reader) = reader_all::<TorqueCommand>(&board, name, 1, generations)?;
        let followers = entries
            .iter()
            .map(|e| {
                let now = e.get();
                let handed = (now.seq, now.send_ns);
                Follower {
                    last: Some(now),
                    handed,
                }
            })
            .collect();
        Ok(Self {
            port,
            followers,
            entries,
            _reader: reader,
            board,
        })
    }
}

/// One watched source: its plain board, or its keyed boards (one per controller start).
struct Watched {
    source: u32,
    boards: Vec<BoardRead>,
}

/// The plant's readers on the command boards of the sources it watches (≤ [`MAX_WATCHED`]).
pub struct CommandReader {
    slots: [Option<Watched>; MAX_WATCHED],
    node: Node<Service>,
    instance: String,
}

impl CommandReader {
    /// Node name of the plant's command readers (its own node: iceoryx2 nodes are not shared
    /// between owners, and [`crate::CommandRx::watch`] opens boards on it later).
    pub const NODE: &'static str = "torqueloop-plant-commands";

    /// Watching nothing yet, on a node of its own ([`CommandReader::NODE`]) of `instance`.
    pub fn new(instance: &str) -> Result<Self, TransportError> {
        let node = torqueloop_proto::ipc::node(instance, Self::NODE).map_err(|e| {
            TransportError::Service {
                service: format!("node {} of instance {instance}", Self::NODE),
                reason: e.to_string(),
            }
        })?;
        Ok(Self {
            slots: Default::default(),
            node,
            instance: instance.to_owned(),
        })
    }

    /// The watched sources, in slot order.
    pub fn sources(&self) -> impl Iterator<Item = u32> + '_ {
        self.slots.iter().flatten().map(|w| w.source)
    }

    /// Whether `source`'s board has a writer (its controller is up). A few atomic loads.
    pub fn writer_present(&self, source: u32) -> bool {
        self.slots.iter().flatten().any(|w| {
            w.source == source
                && w.boards
                    .iter()
                    .any(|b| b.board.dynamic_config().number_of_writers() > 0)
        })
    }

    /// Watches `source` on its keyed boards (`names[i]` is the board of controller start i,
    /// [`PortId::board_at`]`(source, i)`; `torqueloop_proto::bind`) instead of its plain one.
    /// Opens every board now, at start-up: the loop never opens a service.
    pub fn watch_keyed(&mut self, source: u32, names: &[String]) -> Result<(), TransportError> {
        crate::CommandRx::unwatch(self, source);
        let Some(free) = self.slots.iter().position(Option::is_none) else {
            return Err(TransportError::TooManySources {
                source_id: source,
                max: MAX_WATCHED,
            });
        };
        let boards = names
            .iter()
            .enumerate()
            .map(|(i, name)| {
                BoardRead::open(&self.node, name, PortId::board_at(source, i as u32), 1)
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.slots[free] = Some(Watched { source, boards });
        Ok(())
    }
}

impl crate::CommandRx for CommandReader {
    type Error = TransportError;

    #[inline]
    fn drain_where(
        &mut self,
        boards: impl Fn(u32) -> u64,
        mut f: impl FnMut(&TorqueCommand, PortId),
    ) -> usize {
        let mut n = 0;
        for w in self.slots.iter_mut().flatten() {
            let mut mask = boards(w.source);
            while mask != 0 {
                let i = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                let Some(b) = w.boards.get_mut(i) else {
                    break;
                };
                for (follower, entry) in b.followers.iter_mut().zip(&b.entries) {
                    if let Some(cmd) = follower.poll(entry, |c| (c.seq, c.send_ns)) {
                        f(&cmd, b.port);
                        n += 1;
                    }
                }
            }
        }
        n
    }
    fn writers(&self) -> usize {
        self.slots
            .iter()
            .flatten()
            .flat_map(|w| w.boards.iter())
            .map(|b| b.board.dynamic_config().number_of_writers())
            .sum()
    }
    fn watch(&mut self, source: u32) -> Result<(), TransportError> {
        if self.watches(source) {
            return Ok(());
        }
        let Some(free) = self.slots.iter().position(Option::is_none) else {
            return Err(TransportError::TooManySources {
                source_id: source,
                max: MAX_WATCHED,
            });
        };
        let name = services::command(&self.instance, source);
        let board = BoardRead::open(&self.node, &name, PortId::board(source), GENERATIONS)?;
        self.slots[free] = Some(Watched {
            source,
            boards: vec![board],
        });
        Ok(())
    }
    fn unwatch(&mut self, source: u32) {
        for slot in &mut self.slots {
            if slot.as_ref().is_some_and(|w| w.source == source) {
                *slot = None;
            }
        }
    }
    fn watches(&self, source: u32) -> bool {
        self.sources().any(|s| s == source)
    }
}

/// The command sources whose boards exist on `instance` now (their controllers are up, or
/// were, or the plant watches them), sorted. Lists the instance's services: allocates; for a
/// helper thread or start-up, e.g. to find a standby before a handover.
pub fn command_sources(instance: &str) -> Vec<u32> {
    use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
    use iceoryx2::service::Service as _;
    let prefix = services::command(instance, 0);
    let prefix = &prefix[..prefix.len() - 1];
    let mut found = Vec::new();
    let _ = Service::list(&torqueloop_proto::ipc::config(instance), |s| {
        let c = &s.static_details;
        if matches!(c.messaging_pattern(), MessagingPattern::Blackboard(_)) {
            if let Some(id) = c
                .name()
                .as_str()
                .strip_prefix(prefix)
                .and_then(|rest| rest.parse::<u32>().ok())
            {
                found.push(id);
            }
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    found.sort_unstable();
    found.dedup();
    found
}

/// Readers a status board admits (standbys and backups following the incumbent, monitors):
/// [`services::STATUS_BOARD`].
pub const STATUS_MAX_READERS: usize = services::STATUS_BOARD.max_readers;

/// A controller's own status board: written on its hard thread after each command, so a
/// standby that follows it reads θ̂ at once, with no loan and no queue. Two entries per writer
/// generation, by `seq % 2`: the status of seq k − 1 stays readable while the writer is already
/// at k, which is what a follower computing k needs. Fields drop in order.
pub struct StatusTx {
    entries: Vec<EntryHandleMut<Service, u64, ControllerStatus>>,
    _writer: Writer<Service, u64>,
    _board: Board,
}

fn status_board(
    node: &Node<Service>,
    instance: &str,
    source: u32,
) -> Result<Board, TransportError> {
    let keys: Vec<u64> = (0..services::STATUS_BOARD.keys()).collect();
    open_or_create_keys::<ControllerStatus>(
        node,
        &services::status_board(instance, source),
        STATUS_MAX_READERS,
        &keys,
    )
}

impl StatusTx {
    /// Takes the writer of `source`'s status board (refused while another live process holds
    /// it: [`TransportError::WriterTaken`]).
    pub fn open(node: &Node<Service>, instance: &str, source: u32) -> Result<Self, TransportError> {
        let name = services::status_board(instance, source);
        let board = status_board(node, instance, source)?;
        let (entries, writer) = writer::<ControllerStatus>(
            node,
            instance,
            &board,
            &name,
            services::STATUS_BOARD.per_generation,
            GENERATIONS,
        )?;
        Ok(Self {
            entries,
            _writer: writer,
            _board: board,
        })
    }
}

impl crate::StatusBoardTx for StatusTx {
    /// Writes `status` (into its generation's entry `status.seq % 2`). Cost: one copy into
    /// shared memory and a generation-counter update; no allocation, no system call.
    #[inline]
    fn publish(&mut self, status: &ControllerStatus) {
        self.entries[(status.seq % 2) as usize].update_with_copy(*status);
    }
}

/// One status board being read: every generation's two entries.
struct StatusReader {
    source: u32,
    entries: Vec<EntryHandle<Service, u64, ControllerStatus>>,
    _reader: Reader<Service, u64>,
    _board: Board,
}

/// Readers of the status boards of a fixed set of sources (at most [`MAX_WATCHED`]), opened at
/// start-up: what a standby reads to follow whichever of them is active.
pub struct StatusRx {
    slots: [Option<StatusReader>; MAX_WATCHED],
}

impl StatusRx {
    /// Opens (or creates) the status boards of `sources` (the first [`MAX_WATCHED`]).
    pub fn open(
        node: &Node<Service>,
        instance: &str,
        sources: &[u32],
    ) -> Result<Self, TransportError> {
        let mut slots: [Option<StatusReader>; MAX_WATCHED] = Default::default();
        for (slot, &source) in slots.iter_mut().zip(sources) {
            let name = services::status_board(instance, source);
            let board = status_board(node, instance, source)?;
            let (entries, reader) = reader_all::<ControllerStatus>(
                &board,
                &name,
                services::STATUS_BOARD.per_generation,
                GENERATIONS,
            )?;
            *slot = Some(StatusReader {
                source,
                entries,
                _reader: reader,
                _board: board,
            });
        }
        Ok(Self { slots })
    }
}

impl crate::StatusBoardRx for StatusRx {
    /// The status `source` published for `seq`, if it is one of the boards read and an entry
    /// of that parity holds it (a newer seq of the same parity overwrites it). Cost: one copy
    /// out of shared memory per writer generation; no allocation.
    #[inline]
    fn of(&self, source: u32, seq: u64) -> Option<ControllerStatus> {
        let r = self.slots.iter().flatten().find(|r| r.source == source)?;
        r.entries
            .iter()
            .skip((seq % 2) as usize)
            .step_by(2)
            .map(|e| *e.get())
            .find(|st| st.layout_version != 0 && st.seq == seq && st.source_id == source)
    }
}
