//! The services of one instance: their names and their QoS.
//!
//! Every process opens a service with the same numbers ([`crate::ipc`] reads them from here),
//! because iceoryx2 refuses to open a service whose limits differ from the ones it was created
//! with. The numbers are documented in `docs/protocol.md` (a test keeps the two in step).

/// Subscriber buffer of the cycle and status services: a slow supervisor may lag this many
/// cycles (≈ 40 s at 400 Hz, a fraction of a second in lockstep, where it writes each record
/// to cycles.csv as it comes) before the oldest records are overwritten.
pub const LOG_BUFFER: usize = 16384;
/// Controllers an instance serves at once: one per command source the plant watches
/// (`ipc.sources`, at most 4). Each publishes its status; with the plant they publish notices.
pub const MAX_CONTROLLERS: usize = 4;
/// Subscribers allowed on every publish-subscribe service.
pub const MAX_SUBSCRIBERS: usize = 8;
/// Nodes allowed on every publish-subscribe service.
pub const MAX_NODES: usize = 16;
/// Subscriber buffer of the swap-events service.
pub const NOTICE_BUFFER: usize = 64;
/// Notices each swap-events publisher keeps for a supervisor that subscribes late.
pub const NOTICE_HISTORY: usize = 16;
/// Clients allowed on the switch and handover services.
pub const MAX_CLIENTS: usize = 8;
/// Servers allowed on the switch service (the controllers' swap threads).
pub const MAX_SWITCH_SERVERS: usize = 4;
/// Servers allowed on the handover service (the plant's handover thread).
pub const MAX_HANDOVER_SERVERS: usize = 1;

/// The QoS of one publish-subscribe service, as [`crate::ipc`] creates or opens it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubQos {
    /// The leaf of its name (`torqueloop/<instance>/<leaf>`).
    pub leaf: &'static str,
    /// Publishers allowed at once.
    pub max_publishers: usize,
    /// Subscribers allowed at once.
    pub max_subscribers: usize,
    /// Nodes allowed at once.
    pub max_nodes: usize,
    /// Samples a subscriber's buffer holds.
    pub subscriber_buffer: usize,
    /// Samples a publisher keeps for a late subscriber.
    pub history: usize,
    /// A full buffer drops its oldest sample (`true`) instead of refusing or blocking the sender.
    pub safe_overflow: bool,
}

const fn pubsub(
    leaf: &'static str,
    max_publishers: usize,
    subscriber_buffer: usize,
    history: usize,
) -> PubSubQos {
    PubSubQos {
        leaf,
        max_publishers,
        max_subscribers: MAX_SUBSCRIBERS,
        max_nodes: MAX_NODES,
        subscriber_buffer,
        history,
        safe_overflow: true,
    }
}

/// `cycle`: one publisher (the plant), deep buffer with safe overflow, so a slow supervisor
/// loses the oldest records instead of blocking the plant.
pub const CYCLE: PubSubQos = pubsub("cycle", 1, LOG_BUFFER, 0);
/// `status`: like `cycle`, one publisher per controller.
pub const STATUS: PubSubQos = pubsub("status", MAX_CONTROLLERS, LOG_BUFFER, 0);
/// `swap-events`: every controller and the plant publish, off their hard threads; each
/// publisher keeps its last notices for a late supervisor.
pub const SWAP_EVENTS: PubSubQos = pubsub(
    "swap-events",
    MAX_CONTROLLERS + 1,
    NOTICE_BUFFER,
    NOTICE_HISTORY,
);

/// Every publish-subscribe service of an instance: the fan-out to monitors.
pub const PUBSUB: [PubSubQos; 3] = [CYCLE, STATUS, SWAP_EVENTS];

/// Writer generations of every board: a writer killed with SIGKILL keeps its entry's producer
/// flag (iceoryx2 0.10 does not release it when it cleans up the dead node), so each board has
/// this many sets of entries and a new writer takes the first free set.
pub const BOARD_GENERATIONS: u64 = 8;

/// The limits of one blackboard service of the hard path, as `torqueloop_transport::blackboard`
/// creates or opens it (every key is a `u64`; every entry starts as the value's all-zero
/// default).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardQos {
    /// The leaf of its name (`torqueloop/<instance>/<leaf>`; `<source>` is a source id).
    pub leaf: &'static str,
    /// Readers allowed at once.
    pub max_readers: usize,
    /// Nodes allowed at once.
    pub max_nodes: usize,
    /// Sets of entries, one per writer generation ([`BOARD_GENERATIONS`]).
    pub generations: u64,
    /// Entries of one generation: keys `g · per_generation …` (g the generation).
    pub per_generation: u64,
}

impl BoardQos {
    /// Keys the board holds: `0 … generations · per_generation − 1`.
    pub const fn keys(&self) -> u64 {
        self.generations * self.per_generation
    }
}

/// `sensor`: the plant writes (its one writer: a second plant is refused); controllers and
/// monitors read.
pub const SENSOR_BOARD: BoardQos = BoardQos {
    leaf: "sensor",
    max_readers: MAX_SUBSCRIBERS,
    max_nodes: MAX_NODES,
    generations: BOARD_GENERATIONS,
    per_generation: 1,
};
/// `command/<source>`: that source's controller writes; the plant (a monitor, spares) reads.
/// A bound plant's keyed boards (`crate::bind`) have one generation: one controller start each.
pub const COMMAND_BOARD: BoardQos = BoardQos {
    leaf: "command/<source>",
    max_readers: 4,
    max_nodes: MAX_NODES,
    generations: BOARD_GENERATIONS,
    per_generation: 1,
};
/// `status/<source>`: that source's controller writes its status after each command, by
/// `seq % 2` (two entries a generation); standbys following it read.
pub const STATUS_BOARD: BoardQos = BoardQos {
    leaf: "status/<source>",
    max_readers: MAX_SUBSCRIBERS,
    max_nodes: MAX_NODES,
    generations: BOARD_GENERATIONS,
    per_generation: 2,
};
/// Every blackboard service of an instance: the hard path and the standbys' view of it.
pub const BOARDS: [BoardQos; 3] = [SENSOR_BOARD, COMMAND_BOARD, STATUS_BOARD];

/// `torqueloop/<instance>/<leaf>`.
pub fn name(instance: &str, leaf: &str) -> String {
    format!("torqueloop/{instance}/{leaf}")
}

/// Samples, plant → controllers (a board).
pub fn sensor(instance: &str) -> String {
    name(instance, SENSOR_BOARD.leaf)
}
/// Commands of source `source`, its controller → plant (a board).
pub fn command(instance: &str, source: u32) -> String {
    name(instance, &format!("command/{source}"))
}
/// The status of source `source`, its controller → standbys (a board).
pub fn status_board(instance: &str, source: u32) -> String {
    name(instance, &format!("status/{source}"))
}
/// Cycle records, plant → supervisor.
pub fn cycle(instance: &str) -> String {
    name(instance, CYCLE.leaf)
}
/// Controller status, controller → supervisor.
pub fn status(instance: &str) -> String {
    name(instance, STATUS.leaf)
}
/// Swap requests, request-response: CLI or supervisor → controller.
pub fn switch(instance: &str) -> String {
    name(instance, "switch")
}
/// Handover requests, request-response: CLI → plant.
pub fn handover(instance: &str) -> String {
    name(instance, "handover")
}
/// Swap and handover notices, controllers and plant → supervisor.
pub fn swap_events(instance: &str) -> String {
    name(instance, SWAP_EVENTS.leaf)
}
/// "Sample published" event, for the controller's `event` wait strategy.
pub fn sample_event(instance: &str) -> String {
    name(instance, "sample-ready")
}
/// The iceoryx2 file prefix of an instance: every file it creates in /dev/shm and under the
/// iceoryx2 root starts with this, so instances (and parallel tests) never see each other.
pub fn prefix(instance: &str) -> String {
    format!("tl_{instance}_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_live_under_the_instance() {
        assert_eq!(sensor("lab1"), "torqueloop/lab1/sensor");
        assert_eq!(command("lab1", 2), "torqueloop/lab1/command/2");
        assert_eq!(status_board("lab1", 2), "torqueloop/lab1/status/2");
        assert_eq!(cycle("lab1"), "torqueloop/lab1/cycle");
        assert_eq!(status("lab1"), "torqueloop/lab1/status");
        assert_eq!(swap_events("lab1"), "torqueloop/lab1/swap-events");
        assert_eq!(prefix("lab1"), "tl_lab1_");
    }

    /// Every publish-subscribe row of docs/protocol.md's services table states the QoS that
    /// [`crate::ipc`] creates the service with, and every such service has a row.
    #[test]
    fn protocol_doc_matches_the_qos() {
        let doc = include_str!("../../../../docs/protocol.md");
        let table = doc
            .split("## Services")
            .nth(1)
            .expect("docs/protocol.md lacks the heading ## Services");
        let table = table.split("\n## ").next().unwrap();
        let mut seen = Vec::new();
        for qos in PUBSUB {
            let leaf = format!("`{}`", qos.leaf);
            let row = table
                .lines()
                .filter(|l| l.starts_with("| `"))
                .find(|r| r.split('|').nth(1).map(str::trim) == Some(&leaf))
                .unwrap_or_else(|| panic!("docs/protocol.md's services table lacks {leaf}"));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            // | leaf | payload | max publishers | max subscribers | max nodes | buffer | history |
            // overflow | …
            let number = |i: usize| -> usize {
                let first = cells[i].split([' ', '(']).next().unwrap();
                first
                    .parse()
                    .unwrap_or_else(|_| panic!("{leaf}: column {i} is not a number: {}", cells[i]))
            };
            let documented = PubSubQos {
                leaf: qos.leaf,
                max_publishers: number(3),
                max_subscribers: number(4),
                max_nodes: number(5),
                subscriber_buffer: number(6),
                history: number(7),
                safe_overflow: cells[8].starts_with("safe"),
            };
            assert_eq!(documented, qos, "docs/protocol.md, services table, {leaf}");
            seen.push(qos.leaf);
        }
        assert_eq!(seen.len(), PUBSUB.len());
        // | leaf | key → value | max readers | max nodes | generations | entries a generation | who |
        for qos in BOARDS {
            let leaf = format!("`{}`", qos.leaf);
            let row = table
                .lines()
                .find(|r| r.split('|').nth(1).map(str::trim) == Some(&leaf))
                .unwrap_or_else(|| panic!("docs/protocol.md's boards table lacks {leaf}"));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            let number = |i: usize| -> u64 {
                cells[i]
                    .parse()
                    .unwrap_or_else(|_| panic!("{leaf}: column {i} is not a number: {}", cells[i]))
            };
            let documented = BoardQos {
                leaf: qos.leaf,
                max_readers: number(3) as usize,
                max_nodes: number(4) as usize,
                generations: number(5),
                per_generation: number(6),
            };
            assert_eq!(documented, qos, "docs/protocol.md, boards table, {leaf}");
        }
        // | leaf | kind | servers | clients | who |
        for (leaf, servers) in [
            ("`switch`", MAX_SWITCH_SERVERS),
            ("`handover`", MAX_HANDOVER_SERVERS),
        ] {
            let row = table
                .lines()
                .find(|r| r.split('|').nth(1).map(str::trim) == Some(leaf))
                .unwrap_or_else(|| panic!("docs/protocol.md's services table lacks {leaf}"));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            assert_eq!(cells[3], servers.to_string(), "{leaf}: servers");
            assert_eq!(cells[4], MAX_CLIENTS.to_string(), "{leaf}: clients");
        }
    }
}
