//! The request-response client: one request, one answer, with deadlines.
//!
//! The CLI's `switch` and `handover` commands and the supervisor's request line send through
//! [`request_switch`] and [`request_handover`] (also reachable as `ipc::request_switch` and
//! `ipc::request_handover`). Requests travel off the hard threads; the client polls (every
//! 10 ms for a server, every 2 ms for the answer) and never blocks past its deadlines.

use std::time::{Duration, Instant};

use iceoryx2::prelude::ZeroCopySend;

pub use crate::error::RequestError;
use crate::ipc;
use crate::{HandoverRequest, HandoverResponse, SwitchRequest, SwitchResponse};

/// Who serves a request-response service: named in [`RequestError::NoServer`] and the other
/// errors of [`request`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Served {
    /// The server process (`torqueloop-controller`, `torqueloop-plant`).
    pub server: &'static str,
    /// What it serves (`swap`, `handover`).
    pub requests: &'static str,
}

/// Swap requests, served by the active controller.
pub const SWITCH: Served = Served {
    server: "torqueloop-controller",
    requests: "swap",
};

/// Handover requests, served by the plant.
pub const HANDOVER: Served = Served {
    server: "torqueloop-plant",
    requests: "handover",
};

/// Sends `request` over a request-response service of `instance`: waits until `server_until`
/// for a server (else [`RequestError::NoServer`]), then until `answer_until` for its answer
/// (else [`RequestError::Timeout`]).
pub fn request<Req, Resp>(
    service: &ipc::ReqResp<Req, Resp>,
    request: Req,
    instance: &str,
    served: Served,
    server_until: Instant,
    answer_until: Instant,
) -> Result<Resp, RequestError>
where
    Req: core::fmt::Debug + ZeroCopySend + Copy,
    Resp: core::fmt::Debug + ZeroCopySend + Copy,
{
    use iceoryx2::service::port_factory::PortFactory as _;
    let client = service
        .client_builder()
        .create()
        .map_err(|e| ipc::port_error("client", service.name(), e))?;
    while service.dynamic_config().number_of_servers() == 0 {
        if Instant::now() > server_until {
            return Err(RequestError::NoServer {
                server: served.server,
                service: served.requests,
                instance: instance.to_owned(),
            });
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let pending = client.send_copy(request).map_err(|e| RequestError::Send {
        service: served.requests,
        detail: format!("{e:?}"),
    })?;
    loop {
        match pending.receive() {
            Ok(Some(r)) => return Ok(*r),
            Ok(None) => {}
            Err(e) => {
                return Err(RequestError::Receive {
                    service: served.requests,
                    detail: format!("{e:?}"),
                })
            }
        }
        if Instant::now() > answer_until {
            return Err(RequestError::Timeout {
                service: served.requests,
            });
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Sends one swap request to the controllers of `instance` (the active one answers) from a
/// node named `node_name`, and waits until `until` for a server and its answer.
pub fn request_switch(
    instance: &str,
    node_name: &str,
    request: SwitchRequest,
    until: Instant,
) -> Result<SwitchResponse, RequestError> {
    let node = ipc::node(instance, node_name)?;
    let service = ipc::switch(&node, instance)?;
    self::request(&service, request, instance, SWITCH, until, until)
}

/// Sends one handover request to the plant of `instance` from a node named `node_name`:
/// waits until `server_until` for the plant, then until `answer_until` for its answer
/// (the plant answers once the handover took effect or its window ran out).
pub fn request_handover(
    instance: &str,
    node_name: &str,
    request: HandoverRequest,
    server_until: Instant,
    answer_until: Instant,
) -> Result<HandoverResponse, RequestError> {
    let node = ipc::node(instance, node_name)?;
    let service = ipc::handover(&node, instance)?;
    self::request(
        &service,
        request,
        instance,
        HANDOVER,
        server_until,
        answer_until,
    )
}

/// What the `switch` and `handover` commands say about an answer, whoever carried it (the
/// local `torqueloop switch`, or `torqueloop switch --connect` through the Zenoh bridge): the
/// text lines, the JSON object and the exit code, made once here so both say exactly the same.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// Carried out (exit 0) or refused (exit 3).
    pub accepted: bool,
    /// The text answer's lines on stdout (carried out).
    pub stdout: Vec<String>,
    /// The text answer's lines on stderr (refused).
    pub stderr: Vec<String>,
    /// The JSON answer's fields, in the order printed (by name, as serde_json prints a map).
    pub fields: Vec<(&'static str, AnswerValue)>,
}

/// One value of an [`Answer`]'s JSON object.
#[derive(Debug, Clone, PartialEq)]
pub enum AnswerValue {
    /// `null`.
    Null,
    /// `true` / `false`.
    Bool(bool),
    /// An unsigned integer.
    U64(u64),
    /// A string.
    Text(String),
    /// A list of numbers, one a joint (a non-finite one prints as `null`).
    Numbers(Vec<f64>),
}

impl AnswerValue {
    fn or_null<T>(value: Option<T>, f: impl FnOnce(T) -> Self) -> Self {
        value.map_or(AnswerValue::Null, f)
    }
}

impl Answer {
    /// The process's exit code: 0 carried out, 3 refused (2 is left for errors).
    pub fn exit_code(&self) -> u8 {
        if self.accepted {
            0
        } else {
            3
        }
    }

    /// The JSON object, on one line (keys, strings and numbers written as serde_json writes
    /// them).
    pub fn json(&self) -> String {
        let mut out = String::from("{");
        for (i, (key, value)) in self.fields.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            json_string(&mut out, key);
            out.push(':');
            match value {
                AnswerValue::Null => out.push_str("null"),
                AnswerValue::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
                AnswerValue::U64(v) => out.push_str(&v.to_string()),
                AnswerValue::Text(t) => json_string(&mut out, t),
                AnswerValue::Numbers(p) => {
                    out.push('[');
                    for (i, x) in p.iter().enumerate() {
                        if i > 0 {
                            out.push(',');
                        }
                        json_number(&mut out, *x);
                    }
                    out.push(']');
                }
            }
        }
        out.push('}');
        out
    }

    /// Prints the answer: the JSON object on stdout with `json`, else the text lines (stdout
    /// when carried out, stderr when refused).
    pub fn print(&self, json: bool) {
        if json {
            println!("{}", self.json());
            return;
        }
        for line in &self.stdout {
            println!("{line}");
        }
        for line in &self.stderr {
            eprintln!("{line}");
        }
    }
}

/// Appends `s` as a JSON string (escaped as serde_json escapes).
fn json_string(out: &mut String, s: &str) {
    use core::fmt::Write as _;
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            '\u{8}' => out.push_str("\\b"),
            '\u{c}' => out.push_str("\\f"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// Appends `x` as serde_json (ryu) writes an f64: the shortest digits that read back as `x`,
/// plain between 1e-5 and 1e16, else with an exponent; `null` when not finite.
fn json_number(out: &mut String, x: f64) {
    if !x.is_finite() {
        out.push_str("null");
        return;
    }
    if x == 0.0 {
        out.push_str(if x.is_sign_negative() { "-0.0" } else { "0.0" });
        return;
    }
    // `{:e}` gives the shortest round-trip digits: "-1.234e-5".
    let sci = format!("{x:e}");
    let (mantissa, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: isize = exp.parse().unwrap_or(0);
    let (sign, mantissa) = match mantissa.strip_prefix('-') {
        Some(m) => ("-", m),
        None => ("", mantissa),
    };
    let digits: String = mantissa.chars().filter(|c| *c != '.').collect();
    let length = digits.len() as isize;
    let kk = exp + 1; // 10^(kk-1) <= |x| < 10^kk
    let k = kk - length; // the exponent of the last digit
    out.push_str(sign);
    if 0 <= k && kk <= 16 {
        out.push_str(&digits);
        out.extend(core::iter::repeat_n('0', k as usize));
        out.push_str(".0");
    } else if 0 < kk && kk <= 16 {
        out.push_str(&digits[..kk as usize]);
        out.push('.');
        out.push_str(&digits[kk as usize..]);
    } else if -5 < kk && kk <= 0 {
        out.push_str("0.");
        out.extend(core::iter::repeat_n('0', (-kk) as usize));
        out.push_str(&digits);
    } else {
        out.push_str(&digits[..1]);
        if length > 1 {
            out.push('.');
            out.push_str(&digits[1..]);
        }
        out.push('e');
        out.push_str(&(kk - 1).to_string());
    }
}

/// `torqueloop switch`'s answer to `response`, for the law `variant_id` (its short name, as
/// typed) titled `variant_title`.
pub fn switch_answer(variant_id: &str, variant_title: &str, response: &SwitchResponse) -> Answer {
    use AnswerValue as V;
    let message = crate::get_text(&response.message, response.message_len);
    let accepted = response.accepted == 1;
    let bump = crate::used(&response.bump, response.dof).to_vec();
    let (mut stdout, mut stderr) = (Vec::new(), Vec::new());
    if accepted {
        stdout.push(format!(
            "{} took effect at seq {} (requested at seq {}), {:.1} µs after the request; bump |Δu| = {} N·m",
            variant_title,
            response.effective_seq,
            response.requested_seq,
            response.latency_ns as f64 / 1e3,
            joint_list(&bump),
        ));
        if !message.is_empty() {
            stdout.push(message.clone());
        }
    } else {
        stderr.push(format!(
            "torqueloop: switch to {variant_id} refused: {message}"
        ));
    }
    let when = |v: u64| if accepted { V::U64(v) } else { V::Null };
    Answer {
        accepted,
        stdout,
        stderr,
        fields: vec![
            ("accepted", V::Bool(accepted)),
            ("bump", if accepted { V::Numbers(bump) } else { V::Null }),
            ("effective_seq", when(response.effective_seq)),
            ("latency_ns", when(response.latency_ns)),
            ("message", V::Text(message.clone())),
            (
                "refused",
                V::or_null((!accepted).then_some(&message), |m| V::Text(m.clone())),
            ),
            ("requested_seq", when(response.requested_seq)),
            ("variant", V::Text(variant_id.to_owned())),
        ],
    }
}

/// `(a, b, …)`, four decimals each: a per-joint figure in a line for people.
fn joint_list(values: &[f64]) -> String {
    let parts: Vec<String> = values.iter().map(|v| format!("{v:.4}")).collect();
    format!("({})", parts.join(", "))
}

/// `torqueloop handover`'s answer to `response`, for a handover asked to `to_source`.
pub fn handover_answer(to_source: u32, response: &HandoverResponse) -> Answer {
    use AnswerValue as V;
    let message = crate::get_text(&response.message, response.message_len);
    let accepted = response.accepted == 1;
    let bump = crate::used(&response.bump, response.dof);
    let bump = (!bump.is_empty() && bump.iter().all(|b| b.is_finite())).then(|| bump.to_vec());
    let (mut stdout, mut stderr) = (Vec::new(), Vec::new());
    if accepted {
        let bump = bump
            .as_deref()
            .map_or("the old source had not answered that seq".into(), |b| {
                format!("bump |Δu| = {} N·m", joint_list(b))
            });
        stdout.push(format!(
            "source {} is active from seq {} (requested at seq {}, {:.1} ms after the request); source {} is its backup; {bump}",
            response.to_source,
            response.effective_seq,
            response.requested_seq,
            response.latency_ns as f64 / 1e6,
            response.from_source,
        ));
    } else {
        stderr.push(format!(
            "torqueloop: handover to source {to_source} refused: {message}"
        ));
    }
    let when = |v: u64| if accepted { V::U64(v) } else { V::Null };
    Answer {
        accepted,
        stdout,
        stderr,
        fields: vec![
            ("accepted", V::Bool(accepted)),
            ("bump", V::or_null(bump.filter(|_| accepted), V::Numbers)),
            ("effective_seq", when(response.effective_seq)),
            ("from_source", when(u64::from(response.from_source))),
            (
                "latency_cycles",
                when(
                    response
                        .effective_seq
                        .saturating_sub(response.requested_seq),
                ),
            ),
            ("latency_ns", when(response.latency_ns)),
            (
                "refused",
                V::or_null((!accepted).then_some(&message), |m| V::Text(m.clone())),
            ),
            ("requested_seq", when(response.requested_seq)),
            ("to_source", V::U64(u64::from(to_source))),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With nothing serving the instance, a request says who should have served it, after the
    /// server deadline.
    #[test]
    fn no_server_names_the_missing_process() {
        let instance = format!("proto-request-{}", std::process::id());
        let until = Instant::now() + Duration::from_millis(50);
        let err = request_handover(
            &instance,
            "proto-test-client",
            HandoverRequest::default(),
            until,
            until,
        )
        .unwrap_err();
        assert!(
            matches!(
                &err,
                RequestError::NoServer {
                    server: "torqueloop-plant",
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains(&format!("instance `{instance}`")));
        let err = request_switch(
            &instance,
            "proto-test-client",
            SwitchRequest::default(),
            until,
        )
        .unwrap_err();
        assert!(
            matches!(
                &err,
                RequestError::NoServer {
                    service: "swap",
                    ..
                }
            ),
            "{err:?}"
        );
        ipc::remove_dead_nodes(&instance);
    }

    /// The answers print as serde_json printed the `json!` objects they replace: keys in
    /// order, strings escaped, numbers as ryu writes them.
    #[test]
    fn answers_print_like_serde_json() {
        let mut out = String::new();
        for (x, text) in [
            (0.0, "0.0"),
            (1.0, "1.0"),
            (-2.5, "-2.5"),
            (2.3e-5, "0.000023"),
            (1.5e-6, "1.5e-6"),
            (1e15, "1000000000000000.0"),
            (1e16, "1e16"),
            (123.456, "123.456"),
            (6.02e23, "6.02e23"),
            (f64::NAN, "null"),
        ] {
            out.clear();
            json_number(&mut out, x);
            assert_eq!(out, text, "{x}");
        }
        out.clear();
        json_string(&mut out, "a \"b\"\n\\ µ\u{1}");
        assert_eq!(out, r#""a \"b\"\n\\ µ\u0001""#);

        let mut r = SwitchResponse {
            accepted: 1,
            requested_seq: 10,
            effective_seq: 11,
            latency_ns: 1500,
            dof: 2,
            bump: crate::padded(&[0.25, 2.3e-5]),
            ..Default::default()
        };
        let a = switch_answer("spdhc", "adaptive SPDhc+", &r);
        assert_eq!(a.exit_code(), 0);
        assert_eq!(
            a.json(),
            r#"{"accepted":true,"bump":[0.25,0.000023],"effective_seq":11,"latency_ns":1500,"message":"","refused":null,"requested_seq":10,"variant":"spdhc"}"#
        );
        assert_eq!(a.stdout.len(), 1);
        assert!(a.stdout[0]
            .starts_with("adaptive SPDhc+ took effect at seq 11 (requested at seq 10), 1.5 µs"));
        r.accepted = 0;
        r.message_len = crate::put_text(&mut r.message, "(25) fails");
        let a = switch_answer("spdhc", "adaptive SPDhc+", &r);
        assert_eq!(a.exit_code(), 3);
        assert_eq!(
            a.stderr,
            ["torqueloop: switch to spdhc refused: (25) fails"]
        );
        assert_eq!(
            a.json(),
            r#"{"accepted":false,"bump":null,"effective_seq":null,"latency_ns":null,"message":"(25) fails","refused":"(25) fails","requested_seq":null,"variant":"spdhc"}"#
        );
        let h = HandoverResponse {
            accepted: 1,
            requested_seq: 100,
            effective_seq: 103,
            from_source: 1,
            to_source: 2,
            latency_ns: 2_000_000,
            dof: 2,
            bump: crate::padded(&[f64::NAN, 0.0]),
            ..Default::default()
        };
        let a = handover_answer(2, &h);
        assert_eq!(
            a.json(),
            r#"{"accepted":true,"bump":null,"effective_seq":103,"from_source":1,"latency_cycles":3,"latency_ns":2000000,"refused":null,"requested_seq":100,"to_source":2}"#
        );
        assert!(a.stdout[0].ends_with("the old source had not answered that seq"));
    }
}
