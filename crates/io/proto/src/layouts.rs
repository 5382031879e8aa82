//! The wire types' layouts as the compiler laid them out, for clients in other languages to
//! check their declarations against (`clients/python`: `python3 -m
//! torqueloop_client.layout_check FILE`, run by `tests/tests/python_client.rs`).
//!
//! [`describe`] lists every type of [`crate::wire`] with its iceoryx2 `type_name`, size,
//! alignment and every field's name, Rust type, offset and size, all read from the compiler
//! (`size_of`, `align_of`, `offset_of!`, `ZeroCopySend::type_name`); nothing here is typed in
//! by hand but the field names, and those are checked too: each type's list must name every
//! field of the struct (an exhaustive destructuring pattern, so a field added to a wire type
//! and not here fails to compile). [`constants`] gives the numbers a client needs besides the
//! layouts (flag bits, QoS limits). [`to_json`] writes both as one JSON document.

use crate::services::{self, PubSubQos};
use crate::wire::*;
use crate::{command_flags, cycle_flags, notice_kind, reject_reason, sensor_status};
use iceoryx2::prelude::ZeroCopySend;

/// One field of a wire type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldLayout {
    /// Its name in the Rust struct.
    pub name: &'static str,
    /// Its Rust type as `core::any::type_name` writes it: `u32`, `u64`, `f64`, `[f64; 2]`,
    /// `[u8; 1024]`.
    pub ty: &'static str,
    /// Its offset from the start of the struct (bytes).
    pub offset: usize,
    /// Its size (bytes).
    pub size: usize,
}

/// One wire type: what iceoryx2 matches a service's payload by (type name, size, alignment)
/// and where each field lies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeLayout {
    /// The Rust type's name (`SensorSample`).
    pub name: &'static str,
    /// The iceoryx2 type name (`#[type_name(...)]`: `torqueloop::SensorSample`).
    pub type_name: &'static str,
    /// `size_of` (bytes).
    pub size: usize,
    /// `align_of` (bytes).
    pub align: usize,
    /// Every field, in declaration (and offset) order.
    pub fields: Vec<FieldLayout>,
}

/// The type of the field that `_field` projects to.
fn field_type<S, F>(_field: fn(&S) -> &F) -> &'static str {
    core::any::type_name::<F>()
}

/// The size of the field that `_field` projects to.
fn field_size<S, F>(_field: fn(&S) -> &F) -> usize {
    core::mem::size_of::<F>()
}

/// The iceoryx2 type name of `T`.
fn iceoryx2_type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` only returns the `&'static str` of the type's `#[type_name(...)]`
    // attribute; its safety contract is that every declaration of that name, in any language,
    // has T's layout, which is what this module reports so that clients can check it.
    unsafe { <T as ZeroCopySend>::type_name() }
}

macro_rules! layout {
    ($t:ident { $($field:ident),* $(,)? }) => {{
        // Every field of the struct is listed (no `..`): a new field fails to compile here.
        let _exhaustive = |v: &$t| {
            let $t { $($field: _),* } = v;
        };
        TypeLayout {
            name: stringify!($t),
            type_name: iceoryx2_type_name::<$t>(),
            size: core::mem::size_of::<$t>(),
            align: core::mem::align_of::<$t>(),
            fields: vec![$(FieldLayout {
                name: stringify!($field),
                ty: field_type(|v: &$t| &v.$field),
                offset: core::mem::offset_of!($t, $field),
                size: field_size(|v: &$t| &v.$field),
            }),*],
        }
    }};
}

/// Every wire type of [`crate::wire`], as the compiler laid it out.
pub fn describe() -> Vec<TypeLayout> {
    vec![
        layout!(SensorSample {
            layout_version,
            status,
            seq,
            sample_time_ns,
            publish_ns,
            active_source,
            dof,
            q,
            dq,
        }),
        layout!(TorqueCommand {
            layout_version,
            source_id,
            seq,
            variant,
            flags,
            receive_ns,
            send_ns,
            dof,
            params,
            u,
            theta_hat,
        }),
        layout!(CycleRecord {
            layout_version,
            flags,
            seq,
            ideal_tick_ns,
            actual_tick_ns,
            sample_publish_ns,
            command_arrival_ns,
            controller_receive_ns,
            controller_send_ns,
            active_source,
            variant,
            rejected,
            rejected_count,
            saturated,
            standby_commands,
            dof,
            params,
            q,
            error,
            u,
            tau,
            theta_hat,
        }),
        layout!(ControllerStatus {
            layout_version,
            variant,
            seq,
            source_id,
            gap,
            compute_ns,
            dof,
            params,
            error,
            u,
            theta_hat,
        }),
        layout!(SwitchRequest {
            layout_version,
            variant,
            at_seq,
            blend_cycles,
            overrides_len,
            overrides,
        }),
        layout!(SwitchResponse {
            layout_version,
            accepted,
            requested_seq,
            effective_seq,
            latency_ns,
            bump,
            message_len,
            dof,
            message,
        }),
        layout!(HandoverRequest {
            layout_version,
            to_source,
            at_seq,
            window_cycles,
            standby_pid,
            owner_token,
        }),
        layout!(HandoverResponse {
            layout_version,
            accepted,
            requested_seq,
            effective_seq,
            from_source,
            to_source,
            latency_ns,
            bump,
            message_len,
            dof,
            message,
        }),
        layout!(SwapNotice {
            layout_version,
            kind,
            requested_seq,
            effective_seq,
            latency_ns,
            variant,
            accepted,
            from_source,
            to_source,
            dof,
            reserved,
            bump,
            message_len,
            blend_cycles,
            message,
        }),
    ]
}

/// The numbers a client needs besides the layouts, by name: [`LAYOUT_VERSION`], the array
/// lengths, every named bit of [`crate::flags`], and the QoS of every service
/// ([`crate::services`]; `services.<leaf>.<limit>`, `safe_overflow` as 0 or 1; the hard
/// path's boards as `boards.<sensor|command|status>.<limit>`).
pub fn constants() -> Vec<(String, u64)> {
    let mut c: Vec<(String, u64)> = vec![
        ("LAYOUT_VERSION".into(), u64::from(LAYOUT_VERSION)),
        ("MAX_JOINTS".into(), MAX_JOINTS as u64),
        ("MAX_PARAMS".into(), MAX_PARAMS as u64),
        ("SWITCH_TEXT".into(), SWITCH_TEXT as u64),
        ("SWITCH_MESSAGE".into(), SWITCH_MESSAGE as u64),
        ("NOTICE_MESSAGE".into(), NOTICE_MESSAGE as u64),
    ];
    let mut bits = |group: &str, named: &[(&str, u32)]| {
        for (name, value) in named {
            c.push((format!("{group}.{name}"), u64::from(*value)));
        }
    };
    bits(
        "sensor_status",
        &[
            ("LOCKSTEP", sensor_status::LOCKSTEP),
            ("SAFE_TORQUE", sensor_status::SAFE_TORQUE),
            ("HELD", sensor_status::HELD),
        ],
    );
    bits("command_flags", &[("STANDBY", command_flags::STANDBY)]);
    bits(
        "cycle_flags",
        &[
            ("DEADLINE_MISSED", cycle_flags::DEADLINE_MISSED),
            ("HELD", cycle_flags::HELD),
            ("SAFE_TORQUE", cycle_flags::SAFE_TORQUE),
            ("APPLIED", cycle_flags::APPLIED),
            ("LOCKSTEP", cycle_flags::LOCKSTEP),
            ("HANDOVER", cycle_flags::HANDOVER),
            ("FALLBACK", cycle_flags::FALLBACK),
        ],
    );
    bits(
        "reject_reason",
        &[
            ("AHEAD", reject_reason::AHEAD),
            ("FOREIGN", reject_reason::FOREIGN),
            ("NON_FINITE", reject_reason::NON_FINITE),
            ("LATE", reject_reason::LATE),
            ("VERSION", reject_reason::VERSION),
            ("IMPOSTOR", reject_reason::IMPOSTOR),
            ("UNBOUND", reject_reason::UNBOUND),
            ("SHAPE", reject_reason::SHAPE),
        ],
    );
    bits(
        "notice_kind",
        &[
            ("SWAP", notice_kind::SWAP),
            ("HANDOVER", notice_kind::HANDOVER),
            ("FALLBACK", notice_kind::FALLBACK),
        ],
    );
    for PubSubQos {
        leaf,
        max_publishers,
        max_subscribers,
        max_nodes,
        subscriber_buffer,
        history,
        safe_overflow,
    } in services::PUBSUB
    {
        for (limit, value) in [
            ("max_publishers", max_publishers as u64),
            ("max_subscribers", max_subscribers as u64),
            ("max_nodes", max_nodes as u64),
            ("subscriber_buffer", subscriber_buffer as u64),
            ("history", history as u64),
            ("safe_overflow", u64::from(safe_overflow)),
        ] {
            c.push((format!("services.{leaf}.{limit}"), value));
        }
    }
    for board in services::BOARDS {
        // `command/<source>` → `boards.command.…`.
        let name = board.leaf.split('/').next().unwrap_or(board.leaf);
        for (limit, value) in [
            ("max_readers", board.max_readers as u64),
            ("max_nodes", board.max_nodes as u64),
            ("generations", board.generations),
            ("per_generation", board.per_generation),
        ] {
            c.push((format!("boards.{name}.{limit}"), value));
        }
    }
    for (leaf, servers) in [
        ("switch", services::MAX_SWITCH_SERVERS),
        ("handover", services::MAX_HANDOVER_SERVERS),
    ] {
        c.push((format!("services.{leaf}.max_servers"), servers as u64));
        c.push((
            format!("services.{leaf}.max_clients"),
            services::MAX_CLIENTS as u64,
        ));
    }
    c
}

/// `s` as a JSON string literal.
fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for ch in s.chars() {
        match ch {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// [`describe`] and [`constants`] as one JSON document:
///
/// ```text
/// {"layout_version": 3,
///  "types": [{"name": "SensorSample", "type_name": "torqueloop::SensorSample", "size": 72,
///             "align": 8, "fields": [{"name": "layout_version", "type": "u32", "offset": 0,
///             "size": 4}, …]}, …],
///  "constants": {"LAYOUT_VERSION": 3, "sensor_status.LOCKSTEP": 1, …}}
/// ```
pub fn to_json() -> String {
    let types: Vec<String> = describe()
        .iter()
        .map(|t| {
            let fields: Vec<String> = t
                .fields
                .iter()
                .map(|f| {
                    format!(
                        "{{\"name\": {}, \"type\": {}, \"offset\": {}, \"size\": {}}}",
                        json_string(f.name),
                        json_string(f.ty),
                        f.offset,
                        f.size
                    )
                })
                .collect();
            format!(
                "    {{\"name\": {}, \"type_name\": {}, \"size\": {}, \"align\": {}, \"fields\": [\n      {}\n    ]}}",
                json_string(t.name),
                json_string(t.type_name),
                t.size,
                t.align,
                fields.join(",\n      ")
            )
        })
        .collect();
    let constants: Vec<String> = constants()
        .iter()
        .map(|(k, v)| format!("    {}: {v}", json_string(k)))
        .collect();
    format!(
        "{{\n  \"layout_version\": {LAYOUT_VERSION},\n  \"types\": [\n{}\n  ],\n  \"constants\": {{\n{}\n  }}\n}}\n",
        types.join(",\n"),
        constants.join(",\n")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_is_described_with_its_iceoryx2_name() {
        let names: Vec<&str> = describe().iter().map(|t| t.name).collect();
        assert_eq!(
            names,
            [
                "SensorSample",
                "TorqueCommand",
                "CycleRecord",
                "ControllerStatus",
                "SwitchRequest",
                "SwitchResponse",
                "HandoverRequest",
                "HandoverResponse",
                "SwapNotice"
            ]
        );
        for t in describe() {
            assert_eq!(t.type_name, format!("torqueloop::{}", t.name));
            assert_eq!(t.align, 8, "{}", t.name);
        }
    }

    /// The fields tile each struct: no implicit padding anywhere, none at the end
    /// (docs/protocol.md promises it; a client may rely on it).
    #[test]
    fn fields_tile_every_struct_without_padding() {
        for t in describe() {
            let mut end = 0;
            for f in &t.fields {
                assert_eq!(f.offset, end, "{}.{}: padding before it", t.name, f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, t.size, "{}: padding at the end", t.name);
        }
    }

    #[test]
    fn field_types_are_spelt_as_a_client_reads_them() {
        let sample = &describe()[0];
        let ty = |name: &str| sample.fields.iter().find(|f| f.name == name).unwrap().ty;
        assert_eq!(ty("layout_version"), "u32");
        assert_eq!(ty("seq"), "u64");
        assert_eq!(ty("q"), "[f64; 8]");
        assert_eq!(ty("dof"), "u32");
        let notice = describe().into_iter().last().unwrap();
        assert_eq!(notice.fields.last().unwrap().ty, "[u8; 256]");
    }

    #[test]
    fn json_names_every_type_field_and_constant() {
        let json = to_json();
        for t in describe() {
            assert!(json.contains(&format!("\"type_name\": \"{}\"", t.type_name)));
        }
        assert!(json.contains("\"services.status.max_publishers\": 4"));
        assert!(json.contains("\"boards.command.max_readers\": 4"));
        assert!(json.contains("\"boards.status.per_generation\": 2"));
        assert!(
            !json.contains("services.command."),
            "no command pub/sub service"
        );
        assert!(json.contains(&format!("\"LAYOUT_VERSION\": {LAYOUT_VERSION}")));
        assert_eq!(json_string("a\"b\\c\n"), "\"a\\\"b\\\\c\\u000a\"");
    }
}
