//! The services of one instance: their names and their QoS.
//!
//! Every process opens a service with the same numbers ([`crate::ipc`] reads them from here),
//! because iceoryx2 refuses to open a service whose limits differ from the ones it was created
//! with. The numbers are documented in `docs/protocol.md` (a test keeps the two in step).

/// Subscriber buffer of the sensor and command services: one sample in flight, one spare.
pub const CONTROL_BUFFER: usize = 2;
/// Subscriber buffer of the cycle and status services: a slow supervisor may lag this many
/// cycles (≈ 40 s at 400 Hz, a fraction of a second in lockstep, where it writes each record
/// to cycles.csv as it comes) before the oldest records are overwritten.
pub const LOG_BUFFER: usize = 16384;
/// Publishers allowed on the command service (the active controller, a standby, a foreign
/// one that the plant refuses).
pub const MAX_COMMAND_PUBLISHERS: usize = 4;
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

/// `sensor`: one publisher (the plant; a second plant is refused), shallow buffer, no history.
pub const SENSOR: PubSubQos = pubsub("sensor", 1, CONTROL_BUFFER, 0);
/// `command`: a few publishers (active, standby, foreign), a shallow buffer per publisher.
pub const COMMAND: PubSubQos = pubsub(
    "command",
    MAX_COMMAND_PUBLISHERS,
    CONTROL_BUFFER * MAX_COMMAND_PUBLISHERS,
    0,
);
/// `cycle`: one publisher (the plant), deep buffer with safe overflow, so a slow supervisor
/// loses the oldest records instead of blocking the plant.
pub const CYCLE: PubSubQos = pubsub("cycle", 1, LOG_BUFFER, 0);
/// `status`: like `cycle`, one publisher per controller.
pub const STATUS: PubSubQos = pubsub("status", MAX_COMMAND_PUBLISHERS, LOG_BUFFER, 0);
/// `swap-events`: every controller and the plant publish, off their hard threads; each
/// publisher keeps its last notices for a late supervisor.
pub const SWAP_EVENTS: PubSubQos = pubsub(
    "swap-events",
    MAX_COMMAND_PUBLISHERS + 1,
    NOTICE_BUFFER,
    NOTICE_HISTORY,
);

/// Every publish-subscribe service of an instance.
pub const PUBSUB: [PubSubQos; 5] = [SENSOR, COMMAND, CYCLE, STATUS, SWAP_EVENTS];

/// `torqueloop/<instance>/<leaf>`.
pub fn name(instance: &str, leaf: &str) -> String {
    format!("torqueloop/{instance}/{leaf}")
}

/// Samples, plant → controller.
pub fn sensor(instance: &str) -> String {
    name(instance, SENSOR.leaf)
}
/// Commands, controller → plant.
pub fn command(instance: &str) -> String {
    name(instance, COMMAND.leaf)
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
        assert_eq!(command("lab1"), "torqueloop/lab1/command");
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
