//! The wire: the fixed-size samples the torqueloop processes exchange through iceoryx2, and the
//! names and QoS of the services that carry them.
//!
//! Every type is `#[repr(C)]`, self-contained (no pointers), `ZeroCopySend` with an explicit
//! `type_name`, sized for the 2-DOF arm (N = 2 joints, P = 7 parameters) at compile time, and
//! starts with a `layout_version` ([`LAYOUT_VERSION`]). Sizes and offsets are pinned by
//! compile-time asserts below and documented byte for byte in `docs/protocol.md`, so a client in
//! another language can read the samples.
#![deny(missing_docs)]

use iceoryx2::prelude::ZeroCopySend;

/// Joints of the arm on the wire.
pub const JOINTS: usize = 2;
/// Parameters of the arm on the wire.
pub const PARAMS: usize = 7;
/// Bumped whenever any layout below changes.
pub const LAYOUT_VERSION: u32 = 2;

/// Status bits of a [`SensorSample`].
pub mod sensor_status {
    /// The clock is simulated (lockstep): `sample_time_ns` is k · Ts, not wall time.
    pub const LOCKSTEP: u32 = 1 << 0;
    /// The torque applied in the previous period was the safe (zero) torque.
    pub const SAFE_TORQUE: u32 = 1 << 1;
    /// The previous period reused a held torque (no valid command in time).
    pub const HELD: u32 = 1 << 2;
}

/// Sample k from the board: encoders and velocity at the tick. Plant → controller.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::SensorSample")]
pub struct SensorSample {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`sensor_status`] bits.
    pub status: u32,
    /// Sequence number k; the command for this sample must carry it.
    pub seq: u64,
    /// The sample instant: k · Ts in lockstep, the ideal tick (CLOCK_MONOTONIC ns) in realtime.
    pub sample_time_ns: u64,
    /// CLOCK_MONOTONIC when the sample was published (ns).
    pub publish_ns: u64,
    /// Measured joint positions (rad).
    pub q: [f64; JOINTS],
    /// Measured or estimated joint velocities (rad/s).
    pub dq: [f64; JOINTS],
    /// The source whose commands the plant applies as it takes this sample: a controller
    /// learns from it whether it is the active one or a standby.
    pub active_source: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// The torque command for one sample. Controller → plant.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::TorqueCommand")]
pub struct TorqueCommand {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// The controller process that sent it; the plant applies only its active source.
    pub source_id: u32,
    /// The sample it answers.
    pub seq: u64,
    /// The law that computed it (`Variant::wire_id`).
    pub variant: u32,
    /// [`command_flags`] bits.
    pub flags: u32,
    /// u (N·m).
    pub u: [f64; JOINTS],
    /// θ̂ after this step's adaptation (recorded by the plant with the cycle).
    pub theta_hat: [f64; PARAMS],
    /// CLOCK_MONOTONIC when the controller received the sample (ns).
    pub receive_ns: u64,
    /// CLOCK_MONOTONIC just before the command was sent (ns).
    pub send_ns: u64,
}

/// Bits of [`TorqueCommand::flags`].
pub mod command_flags {
    /// Sent by a standby controller (`torqueloop-controller --standby`): while its source is not
    /// the active one the plant counts it as a standby command, not as a foreign one.
    pub const STANDBY: u32 = 1 << 0;
}

/// Bits of [`CycleRecord::flags`].
pub mod cycle_flags {
    /// No valid command by the deadline.
    pub const DEADLINE_MISSED: u32 = 1 << 0;
    /// The last valid torque was held.
    pub const HELD: u32 = 1 << 1;
    /// Zero torque was applied after `board.hold_periods` without a valid command.
    pub const SAFE_TORQUE: u32 = 1 << 2;
    /// A valid command was applied.
    pub const APPLIED: u32 = 1 << 3;
    /// The clock is simulated (lockstep).
    pub const LOCKSTEP: u32 = 1 << 4;
    /// A handover took effect: the first cycle whose applied command came from the new source.
    pub const HANDOVER: u32 = 1 << 5;
    /// The active source missed its deadline and the backup's command was applied instead.
    pub const FALLBACK: u32 = 1 << 6;
}

/// Bits of [`CycleRecord::rejected`]: why commands seen this cycle were not applied.
pub mod reject_reason {
    /// It answered another seq (stale or from the future).
    pub const STALE: u32 = 1 << 0;
    /// Its source is not the active one.
    pub const FOREIGN: u32 = 1 << 1;
    /// u held NaN or ∞.
    pub const NON_FINITE: u32 = 1 << 2;
    /// It arrived after the deadline.
    pub const LATE: u32 = 1 << 3;
    /// Its layout version is not ours.
    pub const VERSION: u32 = 1 << 4;
    /// Its source id is bound to another iceoryx2 port (the publisher that claimed it first in
    /// this run), or its port is bound to another source id.
    pub const IMPOSTOR: u32 = 1 << 5;
}

/// What the plant did in cycle k. Plant → supervisor (and the run's records).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::CycleRecord")]
pub struct CycleRecord {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`cycle_flags`] bits.
    pub flags: u32,
    /// k.
    pub seq: u64,
    /// The ideal tick (ns; k · Ts in lockstep).
    pub ideal_tick_ns: u64,
    /// CLOCK_MONOTONIC at wake-up (ns).
    pub actual_tick_ns: u64,
    /// CLOCK_MONOTONIC when sample k was published (ns).
    pub sample_publish_ns: u64,
    /// CLOCK_MONOTONIC when the applied command arrived at the plant (ns); 0 if none.
    pub command_arrival_ns: u64,
    /// The applied command's receive stamp at the controller (ns); 0 if none.
    pub controller_receive_ns: u64,
    /// The applied command's send stamp at the controller (ns); 0 if none.
    pub controller_send_ns: u64,
    /// The source whose command was applied (with none applied: the active source).
    pub active_source: u32,
    /// The variant of the applied command.
    pub variant: u32,
    /// [`reject_reason`] bits of the commands refused this cycle.
    pub rejected: u32,
    /// How many commands were refused this cycle.
    pub rejected_count: u32,
    /// Bit i set when |u_i| ≥ T_i.
    pub saturated: u32,
    /// Commands seen this cycle from standby or backup sources (never applied, not rejected).
    pub standby_commands: u32,
    /// Measured q at the tick (rad).
    pub q: [f64; JOINTS],
    /// q̄ = q − qd at the tick (rad).
    pub error: [f64; JOINTS],
    /// u of the applied command, or the held / zero torque command (N·m).
    pub u: [f64; JOINTS],
    /// τ the drives applied (N·m).
    pub tau: [f64; JOINTS],
    /// θ̂ of the applied command.
    pub theta_hat: [f64; PARAMS],
}

/// The controller's view of cycle k. Controller → supervisor.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::ControllerStatus")]
pub struct ControllerStatus {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// The active law (`Variant::wire_id`).
    pub variant: u32,
    /// k.
    pub seq: u64,
    /// This controller's source id.
    pub source_id: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Time spent computing u (ns).
    pub compute_ns: u64,
    /// q̄ (rad).
    pub error: [f64; JOINTS],
    /// u (N·m).
    pub u: [f64; JOINTS],
    /// θ̂.
    pub theta_hat: [f64; PARAMS],
}

/// Bytes of `--set` text a [`SwitchRequest`] carries.
pub const SWITCH_TEXT: usize = 2048;
/// Bytes of message a [`SwitchResponse`] carries.
pub const SWITCH_MESSAGE: usize = 1024;

/// A request to swap the controller's law. CLI (or supervisor) → controller.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::SwitchRequest")]
pub struct SwitchRequest {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// The new law (`Variant::wire_id`).
    pub variant: u32,
    /// Take effect at this seq; `u64::MAX`: at the next cycle.
    pub at_seq: u64,
    /// Cycles of output blending (0: at once).
    pub blend_cycles: u32,
    /// Bytes used in `overrides`.
    pub overrides_len: u32,
    /// `controller.key=value` lines, UTF-8, newline-separated.
    pub overrides: [u8; SWITCH_TEXT],
}

/// The controller's answer to a [`SwitchRequest`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::SwitchResponse")]
pub struct SwitchResponse {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// 1: carried out; 0: refused.
    pub accepted: u32,
    /// The seq it was requested for.
    pub requested_seq: u64,
    /// The first seq computed by the new law.
    pub effective_seq: u64,
    /// From the request reaching the controller to the swap (ns).
    pub latency_ns: u64,
    /// |u_new − u_old| per joint on the switching cycle.
    pub bump: [f64; JOINTS],
    /// Bytes used in `message`.
    pub message_len: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Why it was refused, or the (11) warnings of an accepted law; UTF-8.
    pub message: [u8; SWITCH_MESSAGE],
}

impl Default for SwitchRequest {
    fn default() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            variant: 0,
            at_seq: u64::MAX,
            blend_cycles: 0,
            overrides_len: 0,
            overrides: [0; SWITCH_TEXT],
        }
    }
}

impl Default for SwitchResponse {
    fn default() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            accepted: 0,
            requested_seq: 0,
            effective_seq: 0,
            latency_ns: 0,
            bump: [0.0; JOINTS],
            message_len: 0,
            reserved: 0,
            message: [0; SWITCH_MESSAGE],
        }
    }
}

/// A request to hand the loop over to another controller process. CLI → plant.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::HandoverRequest")]
pub struct HandoverRequest {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// The source to make active (a standby controller's `--source-id`).
    pub to_source: u32,
    /// The first seq the new source may be applied at; `u64::MAX`: the next cycle.
    pub at_seq: u64,
    /// Cycles from `at_seq` to wait for a valid command of the new source before refusing.
    pub window_cycles: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Default for HandoverRequest {
    fn default() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            to_source: 0,
            at_seq: u64::MAX,
            window_cycles: 400,
            reserved: 0,
        }
    }
}

/// The plant's answer to a [`HandoverRequest`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::HandoverResponse")]
pub struct HandoverResponse {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// 1: carried out; 0: refused.
    pub accepted: u32,
    /// The seq it was requested for.
    pub requested_seq: u64,
    /// The first seq whose applied command came from the new source.
    pub effective_seq: u64,
    /// The source that was active (now the backup).
    pub from_source: u32,
    /// The source now active.
    pub to_source: u32,
    /// From the request reaching the plant to the handover (ns).
    pub latency_ns: u64,
    /// |u_new − u_old| per joint on the handover cycle (both answered the same sample); NaN if
    /// the old source had not answered by then.
    pub bump: [f64; JOINTS],
    /// Bytes used in `message`.
    pub message_len: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Why it was refused; UTF-8.
    pub message: [u8; SWITCH_MESSAGE],
}

impl Default for HandoverResponse {
    fn default() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            accepted: 0,
            requested_seq: 0,
            effective_seq: 0,
            from_source: 0,
            to_source: 0,
            latency_ns: 0,
            bump: [0.0; JOINTS],
            message_len: 0,
            reserved: 0,
            message: [0; SWITCH_MESSAGE],
        }
    }
}

/// Bytes of message a [`SwapNotice`] carries.
pub const NOTICE_MESSAGE: usize = 256;

/// What a [`SwapNotice`] reports.
pub mod notice_kind {
    /// A controller swapped its law (or refused to).
    pub const SWAP: u32 = 0;
    /// The plant handed the loop to another source (or refused to).
    pub const HANDOVER: u32 = 1;
    /// The plant fell back to the backup source after the active one missed its deadline.
    pub const FALLBACK: u32 = 2;
}

/// One swap, handover or fallback, as it happened: controllers and plant → supervisor (its live
/// view). Sent off the hard threads.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("torqueloop::SwapNotice")]
pub struct SwapNotice {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`notice_kind`].
    pub kind: u32,
    /// The seq it was requested for.
    pub requested_seq: u64,
    /// The first seq under the new law or source; `u64::MAX` if refused.
    pub effective_seq: u64,
    /// From the request reaching the controller (or plant) to the swap (ns); 0 if unknown.
    pub latency_ns: u64,
    /// The new law (`Variant::wire_id`); for handovers the new source's.
    pub variant: u32,
    /// 1: carried out; 0: refused.
    pub accepted: u32,
    /// The source that was active (handover, fallback) or that swapped (swap).
    pub from_source: u32,
    /// The source now active (handover, fallback) or that swapped (swap).
    pub to_source: u32,
    /// |u_new − u_old| per joint on the switching cycle (NaN where unknown).
    pub bump: [f64; JOINTS],
    /// Bytes used in `message`.
    pub message_len: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Why it was refused; UTF-8.
    pub message: [u8; NOTICE_MESSAGE],
}

impl Default for SwapNotice {
    fn default() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            kind: notice_kind::SWAP,
            requested_seq: 0,
            effective_seq: u64::MAX,
            latency_ns: 0,
            variant: 0,
            accepted: 0,
            from_source: 0,
            to_source: 0,
            bump: [f64::NAN; JOINTS],
            message_len: 0,
            reserved: 0,
            message: [0; NOTICE_MESSAGE],
        }
    }
}

/// Copies `text` into `buf` (cut at a char boundary if too long); returns the bytes used.
pub fn put_text(buf: &mut [u8], text: &str) -> u32 {
    let mut n = text.len().min(buf.len());
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    buf[..n].copy_from_slice(&text.as_bytes()[..n]);
    n as u32
}

/// The text of `buf[..len]` (lossy UTF-8).
pub fn get_text(buf: &[u8], len: u32) -> String {
    String::from_utf8_lossy(&buf[..(len as usize).min(buf.len())]).into_owned()
}

/// The services of one instance and their QoS.
pub mod services {
    /// Subscriber buffer of the sensor and command services: one sample in flight, one spare.
    pub const CONTROL_BUFFER: usize = 2;
    /// Subscriber buffer of the cycle and status services: a slow supervisor may lag this many
    /// cycles (≈ 40 s at 400 Hz, a fraction of a second in lockstep, where it writes each record
    /// to cycles.csv as it comes) before the oldest records are overwritten.
    pub const LOG_BUFFER: usize = 16384;
    /// Publishers allowed on the command service (the active controller, a standby, a foreign
    /// one that the plant refuses).
    pub const MAX_COMMAND_PUBLISHERS: usize = 4;

    /// `torqueloop/<instance>/<leaf>`.
    pub fn name(instance: &str, leaf: &str) -> String {
        format!("torqueloop/{instance}/{leaf}")
    }

    /// Samples, plant → controller.
    pub fn sensor(instance: &str) -> String {
        name(instance, "sensor")
    }
    /// Commands, controller → plant.
    pub fn command(instance: &str) -> String {
        name(instance, "command")
    }
    /// Cycle records, plant → supervisor.
    pub fn cycle(instance: &str) -> String {
        name(instance, "cycle")
    }
    /// Controller status, controller → supervisor.
    pub fn status(instance: &str) -> String {
        name(instance, "status")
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
        name(instance, "swap-events")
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
}

pub mod access;

/// iceoryx2 set-up shared by the processes: one isolated configuration per instance.
pub mod ipc {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;

    /// The iceoryx2 service flavour every torqueloop process uses (single-threaded ports).
    pub type Service = iceoryx2::service::ipc::Service;

    /// The iceoryx2 configuration of `instance`: default values with the instance's file prefix,
    /// so instances never see each other's nodes, services or shared memory.
    pub fn config(instance: &str) -> Config {
        let mut cfg = Config::default();
        if let Ok(prefix) = FileName::new(super::services::prefix(instance).as_bytes()) {
            cfg.global.prefix = prefix;
        }
        cfg
    }

    /// A node named `name` on `instance`. Signal handling is left to the process (signal-hook):
    /// iceoryx2 would otherwise install its own SIGINT/SIGTERM handlers on the first wait.
    ///
    /// Owner-only (see [`super::access`]): refuses an instance whose iceoryx2 files another user
    /// owns or may write, and makes the management file iceoryx2 creates world-writable
    /// owner-only; a failure caused by another user's files says "permission denied: …".
    pub fn node(instance: &str, name: &str) -> Result<Node<Service>, String> {
        set_log_level(LogLevel::Error);
        let node_name: NodeName = name
            .try_into()
            .map_err(|e| format!("invalid node name {name:?}: {e:?}"))?;
        let cfg = config(instance);
        super::access::check(&cfg).map_err(|e| e.to_string())?;
        let created = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Service>();
        let tightened = super::access::tighten(&cfg);
        match created {
            Ok(node) => tightened.map(|()| node).map_err(|e| e.to_string()),
            Err(e) => Err(match super::access::explain(&cfg) {
                Some(why) => why.to_string(),
                None => format!("cannot create iceoryx2 node {name} on instance {instance}: {e:?}"),
            }),
        }
    }

    /// The message of a failed service open: the permission problem behind it if there is one
    /// (see [`super::access::explain`]), else iceoryx2's error.
    fn service_error(
        node: &Node<Service>,
        what: &str,
        name: &str,
        e: impl core::fmt::Debug,
    ) -> String {
        match super::access::explain(node.config()) {
            Some(why) => why.to_string(),
            None => format!("cannot open {what} {name}: {e:?}"),
        }
    }

    /// A service name, or a message saying why it is not one.
    pub fn service_name(name: &str) -> Result<ServiceName, String> {
        name.try_into()
            .map_err(|e| format!("invalid service name {name:?}: {e:?}"))
    }

    /// A publish-subscribe service of this protocol.
    pub type PubSub<T> =
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Service, T, ()>;

    fn open<T: core::fmt::Debug + ZeroCopySend>(
        node: &Node<Service>,
        name: &str,
        max_publishers: usize,
        buffer: usize,
    ) -> Result<PubSub<T>, String> {
        open_with_history(node, name, max_publishers, buffer, 0)
    }

    fn open_with_history<T: core::fmt::Debug + ZeroCopySend>(
        node: &Node<Service>,
        name: &str,
        max_publishers: usize,
        buffer: usize,
        history: usize,
    ) -> Result<PubSub<T>, String> {
        node.service_builder(&service_name(name)?)
            .publish_subscribe::<T>()
            .max_publishers(max_publishers)
            .max_subscribers(8)
            .max_nodes(16)
            .subscriber_max_buffer_size(buffer)
            .history_size(history)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| service_error(node, "service", name, e))
    }

    /// A publisher of this protocol.
    pub type Publisher<T> = iceoryx2::port::publisher::Publisher<Service, T, ()>;

    /// Loans a sample, writes `value` in place and sends it: the zero-copy publish of every
    /// hard loop. `false` when the loan or the send failed (the sample is lost, nothing blocks).
    #[inline]
    pub fn publish<T: core::fmt::Debug + ZeroCopySend>(publisher: &Publisher<T>, value: T) -> bool {
        match publisher.loan_uninit() {
            Ok(sample) => sample.write_payload(value).send().is_ok(),
            Err(_) => false,
        }
    }

    /// A loaned, not yet written sample of a [`Publisher`].
    pub type Loan<T> =
        iceoryx2::sample_mut_uninit::SampleMutUninit<Service, core::mem::MaybeUninit<T>, ()>;

    /// Writes `value` into a sample loaned earlier and sends it; `false` if the send failed.
    #[inline]
    pub fn send_loaned<T: core::fmt::Debug + ZeroCopySend>(loan: Loan<T>, value: T) -> bool {
        loan.write_payload(value).send().is_ok()
    }

    /// `torqueloop/<instance>/sensor`: one publisher (the plant), shallow buffer, no history.
    pub fn sensor(
        node: &Node<Service>,
        instance: &str,
    ) -> Result<PubSub<super::SensorSample>, String> {
        open(
            node,
            &super::services::sensor(instance),
            1,
            super::services::CONTROL_BUFFER,
        )
    }

    /// `torqueloop/<instance>/command`: a few publishers (active, standby, foreign), shallow
    /// buffer per publisher, no history.
    pub fn command(
        node: &Node<Service>,
        instance: &str,
    ) -> Result<PubSub<super::TorqueCommand>, String> {
        open(
            node,
            &super::services::command(instance),
            super::services::MAX_COMMAND_PUBLISHERS,
            super::services::CONTROL_BUFFER * super::services::MAX_COMMAND_PUBLISHERS,
        )
    }

    /// `torqueloop/<instance>/cycle`: deep buffer with safe overflow, so a slow supervisor loses
    /// the oldest records instead of blocking the plant.
    pub fn cycle(
        node: &Node<Service>,
        instance: &str,
    ) -> Result<PubSub<super::CycleRecord>, String> {
        open(
            node,
            &super::services::cycle(instance),
            1,
            super::services::LOG_BUFFER,
        )
    }

    /// `torqueloop/<instance>/status`: like the cycle service, one per controller publisher.
    pub fn status(
        node: &Node<Service>,
        instance: &str,
    ) -> Result<PubSub<super::ControllerStatus>, String> {
        open(
            node,
            &super::services::status(instance),
            super::services::MAX_COMMAND_PUBLISHERS,
            super::services::LOG_BUFFER,
        )
    }

    /// `torqueloop/<instance>/swap-events`: every controller and the plant publish, the
    /// supervisor subscribes; safe overflow, so nobody blocks. Each publisher keeps its last
    /// 16 notices for a supervisor that subscribes late (its publisher must update its
    /// connections to deliver them).
    pub fn swap_events(
        node: &Node<Service>,
        instance: &str,
    ) -> Result<PubSub<super::SwapNotice>, String> {
        open_with_history(
            node,
            &super::services::swap_events(instance),
            super::services::MAX_COMMAND_PUBLISHERS + 1,
            64,
            16,
        )
    }

    /// The swap request-response service.
    pub type Switch = iceoryx2::service::port_factory::request_response::PortFactory<
        Service,
        super::SwitchRequest,
        (),
        super::SwitchResponse,
        (),
    >;

    /// The handover request-response service.
    pub type Handover = iceoryx2::service::port_factory::request_response::PortFactory<
        Service,
        super::HandoverRequest,
        (),
        super::HandoverResponse,
        (),
    >;

    /// `torqueloop/<instance>/handover`, served by the plant.
    pub fn handover(node: &Node<Service>, instance: &str) -> Result<Handover, String> {
        let name = super::services::handover(instance);
        node.service_builder(&service_name(&name)?)
            .request_response::<super::HandoverRequest, super::HandoverResponse>()
            .max_servers(1)
            .max_clients(8)
            .open_or_create()
            .map_err(|e| service_error(node, "service", &name, e))
    }

    /// `torqueloop/<instance>/switch`.
    pub fn switch(node: &Node<Service>, instance: &str) -> Result<Switch, String> {
        let name = super::services::switch(instance);
        node.service_builder(&service_name(&name)?)
            .request_response::<super::SwitchRequest, super::SwitchResponse>()
            .max_servers(4)
            .max_clients(8)
            .open_or_create()
            .map_err(|e| service_error(node, "service", &name, e))
    }

    /// Sends `request` over a request-response service: waits until `server_until` for a
    /// server (else `no_server`), then until `answer_until` for its answer.
    fn request<Req, Resp>(
        service: &iceoryx2::service::port_factory::request_response::PortFactory<
            Service,
            Req,
            (),
            Resp,
            (),
        >,
        request: Req,
        server_until: std::time::Instant,
        answer_until: std::time::Instant,
        no_server: impl FnOnce() -> String,
    ) -> Result<Resp, String>
    where
        Req: core::fmt::Debug + ZeroCopySend + Copy,
        Resp: core::fmt::Debug + ZeroCopySend + Copy,
    {
        let client = service
            .client_builder()
            .create()
            .map_err(|e| format!("cannot create a client: {e:?}"))?;
        while service.dynamic_config().number_of_servers() == 0 {
            if std::time::Instant::now() > server_until {
                return Err(no_server());
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let pending = client
            .send_copy(request)
            .map_err(|e| format!("cannot send the request: {e:?}"))?;
        loop {
            match pending.receive() {
                Ok(Some(r)) => return Ok(*r),
                Ok(None) => {}
                Err(e) => return Err(format!("receiving the answer: {e:?}")),
            }
            if std::time::Instant::now() > answer_until {
                return Err("no answer in time".into());
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }

    /// Sends one swap request to the controllers of `instance` (the active one answers) from a
    /// node named `node_name`, and waits until `until` for a server and its answer.
    pub fn request_switch(
        instance: &str,
        node_name: &str,
        request: super::SwitchRequest,
        until: std::time::Instant,
    ) -> Result<super::SwitchResponse, String> {
        let node = node(instance, node_name)?;
        self::request(&switch(&node, instance)?, request, until, until, || {
            format!("no controller serves swap requests on instance `{instance}` (is torqueloop-controller running with this instance?)")
        })
    }

    /// Sends one handover request to the plant of `instance` from a node named `node_name`:
    /// waits until `server_until` for the plant, then until `answer_until` for its answer
    /// (the plant answers once the handover took effect or its window ran out).
    pub fn request_handover(
        instance: &str,
        node_name: &str,
        request: super::HandoverRequest,
        server_until: std::time::Instant,
        answer_until: std::time::Instant,
    ) -> Result<super::HandoverResponse, String> {
        let node = node(instance, node_name)?;
        self::request(
            &handover(&node, instance)?,
            request,
            server_until,
            answer_until,
            || {
                format!("no plant serves handover requests on instance `{instance}` (is torqueloop-plant running with this instance?)")
            },
        )
    }

    /// The "sample ready" event of the `event` wait strategy.
    pub fn sample_event(
        node: &Node<Service>,
        instance: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Service>, String> {
        let name = super::services::sample_event(instance);
        node.service_builder(&service_name(&name)?)
            .event()
            .open_or_create()
            .map_err(|e| service_error(node, "event", &name, e))
    }

    /// Removes the resources of every dead node of `instance` (what a node start does anyway;
    /// for tools and tests that kill processes and start none after). Returns how many.
    pub fn remove_dead_nodes(instance: &str) -> usize {
        let mut removed = 0;
        let _ = Node::<Service>::list(&config(instance), |state| {
            if let NodeState::Dead(view) = state {
                removed += usize::from(view.try_remove_stale_resources().is_ok());
            }
            CallbackProgression::Continue
        });
        removed
    }

    /// Whether a live node named `name`, or `name/…` (a controller's node is
    /// `torqueloop-controller/source-<id>`, see [`super::nodes::controller`]), exists on
    /// `instance` (dead ones are cleaned up as seen).
    pub fn node_alive(instance: &str, name: &str) -> bool {
        !live_nodes(instance, |n| {
            n == name
                || n.strip_prefix(name)
                    .is_some_and(|rest| rest.starts_with('/'))
        })
        .is_empty()
    }

    /// A live node of an instance, as [`live_nodes`] lists it.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub struct LiveNode {
        /// Its name.
        pub name: String,
        /// The process it lives in.
        pub pid: u32,
        /// iceoryx2's id of it (`UniqueNodeId::value`).
        pub id: u128,
    }

    impl core::fmt::Display for LiveNode {
        fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
            write!(f, "{} (pid {})", self.name, self.pid)
        }
    }

    /// The live nodes of `instance` whose name `matches` (dead ones are cleaned up as seen).
    pub fn live_nodes(instance: &str, mut matches: impl FnMut(&str) -> bool) -> Vec<LiveNode> {
        let mut found = Vec::new();
        let _ = Node::<Service>::list(&config(instance), |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(d) = view.details().as_ref() {
                        if matches(d.name().as_str()) {
                            found.push(LiveNode {
                                name: d.name().as_str().to_owned(),
                                pid: d.process_id().value() as u32,
                                id: view.id().value(),
                            });
                        }
                    }
                }
                NodeState::Dead(view) => {
                    let _ = view.try_remove_stale_resources();
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        found
    }

    /// Who holds the publisher ports of `service`: one "name (pid N)" per publisher, its node
    /// looked up on `instance` (a node that is not alive reads "a dead node (pid N)").
    pub fn publisher_holders<T: core::fmt::Debug + ZeroCopySend>(
        service: &PubSub<T>,
        instance: &str,
    ) -> Vec<String> {
        let mut owners = Vec::new();
        service.dynamic_config().list_publishers(|p| {
            let pid = p
                .node_id
                .pid::<Service>()
                .map_or(0, |pid| pid.value() as u32);
            owners.push((p.node_id.value(), pid));
            CallbackProgression::Continue
        });
        let nodes = live_nodes(instance, |_| true);
        owners
            .into_iter()
            .map(|(id, pid)| match nodes.iter().find(|n| n.id == id) {
                Some(n) => n.to_string(),
                None => format!("a dead node (pid {pid})"),
            })
            .collect()
    }
}

/// Process (node) names.
pub mod nodes {
    /// The plant's node.
    pub const PLANT: &str = "torqueloop-plant";
    /// A controller's node: `torqueloop-controller/source-<id>` (see [`controller`]); match it
    /// with [`crate::ipc::node_alive`], which takes the `/…` suffix.
    pub const CONTROLLER: &str = "torqueloop-controller";

    /// The node name of the controller with command source `source_id`: one live controller per
    /// source id and instance.
    pub fn controller(source_id: u32) -> String {
        format!("{CONTROLLER}/source-{source_id}")
    }
    /// The supervisor's node.
    pub const SUPERVISOR: &str = "torqueloop-supervisor";
}

macro_rules! pin_layout {
    ($t:ty, size $size:expr, align $align:expr, { $($field:ident @ $offset:expr),* $(,)? }) => {
        const _: () = assert!(core::mem::size_of::<$t>() == $size);
        const _: () = assert!(core::mem::align_of::<$t>() == $align);
        $(const _: () = assert!(core::mem::offset_of!($t, $field) == $offset);)*
    };
}

pin_layout!(SensorSample, size 72, align 8, {
    layout_version @ 0, status @ 4, seq @ 8, sample_time_ns @ 16, publish_ns @ 24, q @ 32, dq @ 48,
    active_source @ 64, reserved @ 68,
});
pin_layout!(TorqueCommand, size 112, align 8, {
    layout_version @ 0, source_id @ 4, seq @ 8, variant @ 16, flags @ 20, u @ 24, theta_hat @ 40,
    receive_ns @ 96, send_ns @ 104,
});
pin_layout!(CycleRecord, size 208, align 8, {
    layout_version @ 0, flags @ 4, seq @ 8, ideal_tick_ns @ 16, actual_tick_ns @ 24,
    sample_publish_ns @ 32, command_arrival_ns @ 40, controller_receive_ns @ 48,
    controller_send_ns @ 56, active_source @ 64, variant @ 68, rejected @ 72, rejected_count @ 76,
    saturated @ 80, standby_commands @ 84, q @ 88, error @ 104, u @ 120, tau @ 136, theta_hat @ 152,
});
pin_layout!(ControllerStatus, size 120, align 8, {
    layout_version @ 0, variant @ 4, seq @ 8, source_id @ 16, reserved @ 20, compute_ns @ 24,
    error @ 32, u @ 48, theta_hat @ 64,
});
pin_layout!(SwitchRequest, size 2072, align 8, {});
pin_layout!(SwitchResponse, size 1080, align 8, {});
pin_layout!(HandoverRequest, size 24, align 8, {});
pin_layout!(HandoverResponse, size 1088, align 8, {});
pin_layout!(SwapNotice, size 328, align 8, {});

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field offset and struct size in docs/protocol.md is the one the compiler uses
    /// (the compile-time asserts above pin the code; this keeps the document from drifting).
    #[test]
    fn protocol_doc_matches_the_layouts() {
        use core::mem::{offset_of, size_of};
        macro_rules! fields {
            ($t:ty: $($f:ident),*) => {
                (stringify!($t), size_of::<$t>(), vec![$((stringify!($f), offset_of!($t, $f))),*])
            };
        }
        let types = [
            fields!(SensorSample: layout_version, status, seq, sample_time_ns, publish_ns, q, dq,
                active_source, reserved),
            fields!(TorqueCommand: layout_version, source_id, seq, variant, flags, u, theta_hat,
                receive_ns, send_ns),
            fields!(CycleRecord: layout_version, flags, seq, ideal_tick_ns, actual_tick_ns,
                sample_publish_ns, command_arrival_ns, controller_receive_ns, controller_send_ns,
                active_source, variant, rejected, rejected_count, saturated, standby_commands, q, error, u,
                tau, theta_hat),
            fields!(ControllerStatus: layout_version, variant, seq, source_id, reserved,
                compute_ns, error, u, theta_hat),
        ];
        let doc = include_str!("../../../docs/protocol.md");
        for (name, size, offsets) in types {
            let heading = format!("## `torqueloop::{name}` ({size} bytes)");
            let section = doc
                .split(&heading)
                .nth(1)
                .unwrap_or_else(|| panic!("docs/protocol.md lacks the heading {heading}"));
            let section = section.split("\n## ").next().unwrap();
            let mut documented = Vec::new();
            for row in section.lines().filter(|l| l.starts_with("| ")) {
                let cells: Vec<&str> = row.split('|').map(str::trim).collect();
                if let Ok(offset) = cells[1].parse::<usize>() {
                    // The field is the first word of the third column ("flags: bit 0 …").
                    let field = cells[3].split([' ', ':']).next().unwrap();
                    documented.push((field.to_owned(), offset));
                }
            }
            let expected: Vec<(String, usize)> =
                offsets.iter().map(|(f, o)| (f.to_string(), *o)).collect();
            assert_eq!(documented, expected, "docs/protocol.md, {name}");
        }
    }

    #[test]
    fn bytes_are_little_endian_repr_c() {
        let s = SensorSample {
            layout_version: LAYOUT_VERSION,
            status: 0x0102_0304,
            seq: 7,
            sample_time_ns: 0,
            publish_ns: 0,
            q: [1.5, -2.0],
            dq: [0.0; 2],
            active_source: 3,
            reserved: 0,
        };
        // SAFETY: SensorSample is repr(C), Copy, fully initialised and has no padding (72 bytes
        // of fields, pinned above), so viewing it as bytes reads only initialised memory.
        let bytes: [u8; 72] = unsafe { core::mem::transmute(s) };
        assert_eq!(&bytes[0..4], &LAYOUT_VERSION.to_le_bytes());
        assert_eq!(&bytes[4..8], &0x0102_0304u32.to_le_bytes());
        assert_eq!(&bytes[8..16], &7u64.to_le_bytes());
        assert_eq!(&bytes[32..40], &1.5f64.to_le_bytes());
        assert_eq!(&bytes[40..48], &(-2.0f64).to_le_bytes());
        assert_eq!(&bytes[64..68], &3u32.to_le_bytes());
    }

    #[test]
    fn service_names_live_under_the_instance() {
        assert_eq!(services::sensor("lab1"), "torqueloop/lab1/sensor");
        assert_eq!(services::command("lab1"), "torqueloop/lab1/command");
        assert_eq!(services::cycle("lab1"), "torqueloop/lab1/cycle");
        assert_eq!(services::status("lab1"), "torqueloop/lab1/status");
        assert_eq!(services::prefix("lab1"), "tl_lab1_");
    }
}
