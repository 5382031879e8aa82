//! The wire types: the fixed-size samples the torqueloop processes exchange through iceoryx2.
//!
//! Every type is `#[repr(C)]`, self-contained (no pointers), `ZeroCopySend` with an explicit
//! `type_name` (feature `zero-copy`), and starts with a `layout_version` ([`LAYOUT_VERSION`]).
//! Joint vectors have room for [`MAX_JOINTS`] joints and parameter vectors for [`MAX_PARAMS`]
//! parameters; each payload says how many it uses (`dof`, `params`): entries beyond them are
//! zero (NaN in a bump) and carry nothing. So one layout serves every arm of up to 8 joints. Sizes and offsets are pinned by
//! compile-time asserts below and documented byte for byte in `docs/protocol.md` (a test keeps
//! the document in step), so a client in another language can read the samples.

#[cfg(feature = "zero-copy")]
use iceoryx2::prelude::ZeroCopySend;

/// Joints a wire payload has room for: an arm of 1 to 8 joints.
pub const MAX_JOINTS: usize = 8;
/// Parameters a wire payload has room for: 11 a joint (10 inertial and the viscous friction) at
/// [`MAX_JOINTS`].
pub const MAX_PARAMS: usize = 88;
/// Bumped whenever any layout below changes.
pub const LAYOUT_VERSION: u32 = 4;

/// `v` in a wire vector of capacity `CAP`, zero beyond it (`v` longer than `CAP` is cut).
#[inline]
pub fn padded<const CAP: usize>(v: &[f64]) -> [f64; CAP] {
    let mut a = [0.0; CAP];
    let n = v.len().min(CAP);
    a[..n].copy_from_slice(&v[..n]);
    a
}

/// The Euclidean norm of `v`, by `hypot` (for two joints, `v[0].hypot(v[1])` to the bit).
#[inline]
pub fn norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |acc: f64, x| acc.hypot(*x))
}

/// The first `n` entries of a wire vector (at most its capacity): what a payload's `dof` or
/// `params` says it uses.
#[inline]
pub fn used(v: &[f64], n: u32) -> &[f64] {
    &v[..(n as usize).min(v.len())]
}

/// Sample k from the board: encoders and velocity at the tick. Plant → controller.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::SensorSample"))]
pub struct SensorSample {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`sensor_status`](crate::sensor_status) bits.
    pub status: u32,
    /// Sequence number k; the command for this sample must carry it.
    pub seq: u64,
    /// The sample instant: k · Ts in lockstep, the ideal tick (CLOCK_MONOTONIC ns) in realtime.
    pub sample_time_ns: u64,
    /// CLOCK_MONOTONIC when the sample was published (ns).
    pub publish_ns: u64,
    /// The source whose commands the plant applies as it takes this sample: a controller
    /// learns from it whether it is the active one or a standby.
    pub active_source: u32,
    /// The arm's joints N (1 to [`MAX_JOINTS`]): the entries of `q` and `dq` in use.
    pub dof: u32,
    /// Measured joint positions (rad), base to tip.
    pub q: [f64; MAX_JOINTS],
    /// Measured or estimated joint velocities (rad/s).
    pub dq: [f64; MAX_JOINTS],
}

/// The torque command for one sample. Controller → plant.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::TorqueCommand"))]
pub struct TorqueCommand {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// The controller process that sent it; the plant applies only its active source.
    pub source_id: u32,
    /// The sample it answers.
    pub seq: u64,
    /// The law that computed it (`Variant::wire_id`).
    pub variant: u32,
    /// [`command_flags`](crate::command_flags) bits.
    pub flags: u32,
    /// CLOCK_MONOTONIC when the controller received the sample (ns).
    pub receive_ns: u64,
    /// CLOCK_MONOTONIC just before the command was sent (ns).
    pub send_ns: u64,
    /// The joints of `u`; the plant refuses a command whose `dof` is not its arm's.
    pub dof: u32,
    /// The entries of `theta_hat` in use (the law's parameter count P).
    pub params: u32,
    /// u (N·m).
    pub u: [f64; MAX_JOINTS],
    /// θ̂ after this step's adaptation (recorded by the plant with the cycle).
    pub theta_hat: [f64; MAX_PARAMS],
}

/// What the plant did in cycle k. Plant → supervisor (and the run's records).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::CycleRecord"))]
pub struct CycleRecord {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`cycle_flags`](crate::cycle_flags) bits.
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
    /// [`reject_reason`](crate::reject_reason) bits of the commands refused this cycle.
    pub rejected: u32,
    /// How many commands were refused this cycle.
    pub rejected_count: u32,
    /// Bit i set when |u_i| ≥ T_i.
    pub saturated: u32,
    /// Commands seen this cycle from standby or backup sources (never applied, not rejected).
    pub standby_commands: u32,
    /// The arm's joints: the entries of `q`, `error`, `u` and `tau` in use.
    pub dof: u32,
    /// The entries of `theta_hat` in use (0 when no command has been applied yet).
    pub params: u32,
    /// Measured q at the tick (rad).
    pub q: [f64; MAX_JOINTS],
    /// q̄ = q − qd at the tick (rad).
    pub error: [f64; MAX_JOINTS],
    /// u of the applied command, or the held / zero torque command (N·m).
    pub u: [f64; MAX_JOINTS],
    /// τ the drives applied (N·m).
    pub tau: [f64; MAX_JOINTS],
    /// θ̂ of the applied command.
    pub theta_hat: [f64; MAX_PARAMS],
}

/// The controller's view of cycle k. Controller → supervisor.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::ControllerStatus"))]
pub struct ControllerStatus {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// The active law (`Variant::wire_id`).
    pub variant: u32,
    /// k.
    pub seq: u64,
    /// This controller's source id.
    pub source_id: u32,
    /// Seqs since the previous sample this controller stepped on (1 when it missed none; 0 on
    /// its first step): a recording tells from it which samples the law saw.
    pub gap: u32,
    /// Time spent computing u (ns).
    pub compute_ns: u64,
    /// The joints of `error` and `u`.
    pub dof: u32,
    /// The entries of `theta_hat` in use.
    pub params: u32,
    /// q̄ (rad).
    pub error: [f64; MAX_JOINTS],
    /// u (N·m).
    pub u: [f64; MAX_JOINTS],
    /// θ̂.
    pub theta_hat: [f64; MAX_PARAMS],
}

/// `Default` as the boards are created: all zero. (`derive(Default)` stops at arrays of 32.)
macro_rules! all_zero_default {
    ($($t:ty),*) => {$(
        impl Default for $t {
            fn default() -> Self {
                // SAFETY: every field of the type is a u32, a u64 or an array of f64, for each
                // of which all-zero bytes are a valid value (0, 0.0); repr(C) has no padding
                // here (the layouts are pinned below), so no byte is left undefined either.
                unsafe { core::mem::zeroed() }
            }
        }
    )*};
}

all_zero_default!(TorqueCommand, CycleRecord, ControllerStatus);

/// A torque command as the plant keeps it for its records: all of a [`TorqueCommand`] but its
/// θ̂, which a recording takes from the command's cycle or its controller's status. 104 bytes
/// instead of 816, so the plant's recorder ring carries two a cycle without its rows tripling.
/// Not on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct KeptCommand {
    /// The command's source.
    pub source_id: u32,
    /// Its law (`Variant::wire_id`).
    pub variant: u32,
    /// The sample it answers.
    pub seq: u64,
    /// Its [`command_flags`](crate::command_flags).
    pub flags: u32,
    /// The joints of `u`.
    pub dof: u32,
    /// CLOCK_MONOTONIC when its controller received the sample (ns).
    pub receive_ns: u64,
    /// CLOCK_MONOTONIC just before it was sent (ns).
    pub send_ns: u64,
    /// u (N·m), the first `dof`.
    pub u: [f64; MAX_JOINTS],
}

impl From<&TorqueCommand> for KeptCommand {
    fn from(c: &TorqueCommand) -> Self {
        Self {
            source_id: c.source_id,
            variant: c.variant,
            seq: c.seq,
            flags: c.flags,
            dof: c.dof,
            receive_ns: c.receive_ns,
            send_ns: c.send_ns,
            u: c.u,
        }
    }
}

/// Bytes of `--set` text a [`SwitchRequest`] carries.
pub const SWITCH_TEXT: usize = 2048;
/// Bytes of message a [`SwitchResponse`] carries.
pub const SWITCH_MESSAGE: usize = 1024;

/// A request to swap the controller's law. CLI (or supervisor) → controller.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::SwitchRequest"))]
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
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::SwitchResponse"))]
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
    /// |u_new − u_old| per joint on the switching cycle (the first `dof`).
    pub bump: [f64; MAX_JOINTS],
    /// Bytes used in `message`.
    pub message_len: u32,
    /// The joints of `bump` (0 when refused).
    pub dof: u32,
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
            bump: [0.0; MAX_JOINTS],
            message_len: 0,
            dof: 0,
            message: [0; SWITCH_MESSAGE],
        }
    }
}

/// A request to hand the loop over to another controller process. CLI → plant.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::HandoverRequest"))]
pub struct HandoverRequest {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// The source to make active (a standby controller's `--source-id`).
    pub to_source: u32,
    /// The first seq the new source may be applied at; `u64::MAX`: the next cycle.
    pub at_seq: u64,
    /// Cycles from `at_seq` to wait for a valid command of the new source before refusing.
    pub window_cycles: u32,
    /// The process the operator names as the new source's controller: a plant bound to a run
    /// key applies that source's board only while this process writes it. 0: none named (a
    /// bound plant refuses the request).
    pub standby_pid: u32,
    /// Shows the request comes from the instance owner: `RunKey::owner_token` of the plant's
    /// run key (torqueloop-proto's `bind`); all zero for a plant without one.
    pub owner_token: [u8; 16],
}

impl Default for HandoverRequest {
    fn default() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            to_source: 0,
            at_seq: u64::MAX,
            window_cycles: 400,
            standby_pid: 0,
            owner_token: [0; 16],
        }
    }
}

/// The plant's answer to a [`HandoverRequest`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::HandoverResponse"))]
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
    /// the old source had not answered by then (the first `dof`).
    pub bump: [f64; MAX_JOINTS],
    /// Bytes used in `message`.
    pub message_len: u32,
    /// The joints of `bump` (0 when refused before the loop took the request up).
    pub dof: u32,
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
            bump: [0.0; MAX_JOINTS],
            message_len: 0,
            dof: 0,
            message: [0; SWITCH_MESSAGE],
        }
    }
}

/// Bytes of message a [`SwapNotice`] carries.
pub const NOTICE_MESSAGE: usize = 256;

/// One swap, handover or fallback, as it happened: controllers and plant → supervisor (its live
/// view). Sent off the hard threads.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend))]
#[repr(C)]
#[cfg_attr(feature = "zero-copy", type_name("torqueloop::SwapNotice"))]
pub struct SwapNotice {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`notice_kind`](crate::notice_kind).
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
    /// The joints of `bump` (0 when unknown).
    pub dof: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// |u_new − u_old| per joint on the switching cycle (NaN where unknown).
    pub bump: [f64; MAX_JOINTS],
    /// Bytes used in `message`.
    pub message_len: u32,
    /// A swap's blend length in cycles (0 otherwise).
    pub blend_cycles: u32,
    /// Why it was refused; for a swap carried out, the law it replaced, then the new law's
    /// `--set` overrides, a line each. UTF-8.
    pub message: [u8; NOTICE_MESSAGE],
}

impl Default for SwapNotice {
    fn default() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            kind: crate::notice_kind::SWAP,
            requested_seq: 0,
            effective_seq: u64::MAX,
            latency_ns: 0,
            variant: 0,
            accepted: 0,
            from_source: 0,
            to_source: 0,
            dof: 0,
            reserved: 0,
            bump: [f64::NAN; MAX_JOINTS],
            message_len: 0,
            blend_cycles: 0,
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

macro_rules! pin_layout {
    ($t:ty, size $size:expr, align $align:expr, { $($field:ident @ $offset:expr),* $(,)? }) => {
        const _: () = assert!(core::mem::size_of::<$t>() == $size);
        const _: () = assert!(core::mem::align_of::<$t>() == $align);
        $(const _: () = assert!(core::mem::offset_of!($t, $field) == $offset);)*
    };
}

pin_layout!(SensorSample, size 168, align 8, {
    layout_version @ 0, status @ 4, seq @ 8, sample_time_ns @ 16, publish_ns @ 24,
    active_source @ 32, dof @ 36, q @ 40, dq @ 104,
});
pin_layout!(TorqueCommand, size 816, align 8, {
    layout_version @ 0, source_id @ 4, seq @ 8, variant @ 16, flags @ 20, receive_ns @ 24,
    send_ns @ 32, dof @ 40, params @ 44, u @ 48, theta_hat @ 112,
});
pin_layout!(CycleRecord, size 1056, align 8, {
    layout_version @ 0, flags @ 4, seq @ 8, ideal_tick_ns @ 16, actual_tick_ns @ 24,
    sample_publish_ns @ 32, command_arrival_ns @ 40, controller_receive_ns @ 48,
    controller_send_ns @ 56, active_source @ 64, variant @ 68, rejected @ 72, rejected_count @ 76,
    saturated @ 80, standby_commands @ 84, dof @ 88, params @ 92, q @ 96, error @ 160, u @ 224,
    tau @ 288, theta_hat @ 352,
});
pin_layout!(ControllerStatus, size 872, align 8, {
    layout_version @ 0, variant @ 4, seq @ 8, source_id @ 16, gap @ 20, compute_ns @ 24,
    dof @ 32, params @ 36, error @ 40, u @ 104, theta_hat @ 168,
});
pin_layout!(KeptCommand, size 104, align 8, {});
pin_layout!(SwitchRequest, size 2072, align 8, {});
pin_layout!(SwitchResponse, size 1128, align 8, {});
pin_layout!(HandoverRequest, size 40, align 8, {});
pin_layout!(HandoverResponse, size 1136, align 8, {});
pin_layout!(SwapNotice, size 384, align 8, {});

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
            fields!(SensorSample: layout_version, status, seq, sample_time_ns, publish_ns,
                active_source, dof, q, dq),
            fields!(TorqueCommand: layout_version, source_id, seq, variant, flags, receive_ns,
                send_ns, dof, params, u, theta_hat),
            fields!(CycleRecord: layout_version, flags, seq, ideal_tick_ns, actual_tick_ns,
                sample_publish_ns, command_arrival_ns, controller_receive_ns, controller_send_ns,
                active_source, variant, rejected, rejected_count, saturated, standby_commands,
                dof, params, q, error, u, tau, theta_hat),
            fields!(ControllerStatus: layout_version, variant, seq, source_id, gap,
                compute_ns, dof, params, error, u, theta_hat),
        ];
        let doc = include_str!("../../../../docs/protocol.md");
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
            // Where a table gives layout_version's value, it is ours.
            for row in section.lines().filter(|l| l.starts_with("| 0 |")) {
                let cells: Vec<&str> = row.split('|').map(str::trim).collect();
                if let Some(value) = cells.get(4).filter(|v| !v.is_empty()) {
                    assert_eq!(
                        *value,
                        LAYOUT_VERSION.to_string(),
                        "docs/protocol.md, {name}"
                    );
                }
            }
        }
        let current = format!("(currently **{LAYOUT_VERSION}**)");
        assert!(
            doc.contains(&current),
            "docs/protocol.md does not say {current}"
        );
    }

    #[test]
    fn bytes_are_little_endian_repr_c() {
        let s = SensorSample {
            layout_version: LAYOUT_VERSION,
            status: 0x0102_0304,
            seq: 7,
            sample_time_ns: 0,
            publish_ns: 0,
            active_source: 3,
            dof: 2,
            q: padded(&[1.5, -2.0]),
            dq: [0.0; MAX_JOINTS],
        };
        // SAFETY: SensorSample is repr(C), Copy, fully initialised and has no padding (168
        // bytes of fields, pinned above), so viewing it as bytes reads only initialised memory.
        let bytes: [u8; 168] = unsafe { core::mem::transmute(s) };
        assert_eq!(&bytes[0..4], &LAYOUT_VERSION.to_le_bytes());
        assert_eq!(&bytes[4..8], &0x0102_0304u32.to_le_bytes());
        assert_eq!(&bytes[8..16], &7u64.to_le_bytes());
        assert_eq!(&bytes[32..36], &3u32.to_le_bytes());
        assert_eq!(&bytes[36..40], &2u32.to_le_bytes());
        assert_eq!(&bytes[40..48], &1.5f64.to_le_bytes());
        assert_eq!(&bytes[48..56], &(-2.0f64).to_le_bytes());
        assert_eq!(&bytes[56..104], &[0u8; 48]);
        assert_eq!(used(&s.q, s.dof), &[1.5, -2.0]);
    }
}
