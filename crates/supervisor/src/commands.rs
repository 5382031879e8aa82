//! Swap requests typed into the supervisor (its stdin), one per line:
//!
//! ```text
//! switch <variant> [at=<seq>] [blend=<cycles>] [<controller.key>=<value>]...
//! ```
//!
//! A line becomes the same request `torqueloop switch` sends; the answer is printed. This runs
//! on its own thread with its own iceoryx2 node, never near the loop. The thread is never
//! joined (a thread blocked reading stdin cannot be): the supervisor's exit ends it, so a stop
//! never waits on it. The controller checks every request's bounds; a line is refused here
//! already for what needs no period to know (`at=2^64 − 1`, a blend past the limit).

use std::io::BufRead;
use std::time::{Duration, Instant};
use torqueloop_config::limits;
use torqueloop_control::Variant;
use torqueloop_proto::{get_text, ipc, put_text, SwitchRequest, LAYOUT_VERSION, SWITCH_TEXT};

/// How to type a request.
pub const USAGE: &str =
    "switch <variant> [at=<seq>] [blend=<cycles>] [<controller.key>=<value>]...";

/// The request a line asks for, or what is wrong with it. Blank lines give `Ok(None)`.
pub fn parse(line: &str) -> Result<Option<SwitchRequest>, String> {
    let mut words = line.split_whitespace();
    let Some(command) = words.next() else {
        return Ok(None);
    };
    if command != "switch" {
        return Err(format!("unknown command `{command}`; type: {USAGE}"));
    }
    let variant = words
        .next()
        .ok_or_else(|| format!("which variant? type: {USAGE}"))?;
    let variant = Variant::from_id(variant).map_err(|e| e.to_string())?;
    let mut request = SwitchRequest {
        layout_version: LAYOUT_VERSION,
        variant: u32::from(variant.wire_id()),
        ..Default::default()
    };
    let mut overrides = Vec::new();
    for word in words {
        let (key, value) = word
            .split_once('=')
            .ok_or_else(|| format!("`{word}` is not key=value; type: {USAGE}"))?;
        match key {
            "at" => {
                request.at_seq = value
                    .parse()
                    .map_err(|_| format!("at={value}: a seq is a whole number"))?;
                if request.at_seq == u64::MAX {
                    return Err(format!(
                        "at={value} is reserved for \"the next cycle\"; leave at= out for that"
                    ));
                }
            }
            "blend" => {
                request.blend_cycles = value
                    .parse()
                    .map_err(|_| format!("blend={value}: cycles are a whole number"))?;
                if request.blend_cycles > limits::MAX_BLEND_CYCLES {
                    return Err(format!(
                        "blend={value} is more than the limit of {} cycles",
                        limits::MAX_BLEND_CYCLES
                    ));
                }
            }
            _ => overrides.push(word),
        }
    }
    let text = overrides.join("\n");
    if text.len() > SWITCH_TEXT {
        return Err(format!(
            "the overrides take {} bytes; a request carries at most {SWITCH_TEXT}",
            text.len()
        ));
    }
    request.overrides_len = put_text(&mut request.overrides, &text);
    Ok(Some(request))
}

/// Reads requests from stdin until it closes, sends each and prints the answer; runs off the
/// loop's cores (`loop_cores`, the configured `rt.*_core`).
pub fn serve_stdin(instance: String, loop_cores: [i64; 2]) {
    let _ = torqueloop_rt::host::keep_off(&loop_cores);
    for line in std::io::stdin().lock().lines() {
        let Ok(line) = line else { break };
        let request = match parse(&line) {
            Ok(Some(r)) => r,
            Ok(None) => continue,
            Err(e) => {
                torqueloop_rt::say_out!("supervisor: {e}");
                continue;
            }
        };
        let until = Instant::now() + Duration::from_secs(15);
        match ipc::request_switch(&instance, "torqueloop-supervisor-switch", request, until) {
            Ok(r) if r.accepted == 1 => torqueloop_rt::say_out!(
                "supervisor: switch carried out at seq {} (requested at seq {})",
                r.effective_seq,
                r.requested_seq
            ),
            Ok(r) => torqueloop_rt::say_out!(
                "supervisor: switch refused: {}",
                get_text(&r.message, r.message_len)
            ),
            Err(e) => torqueloop_rt::say_out!("supervisor: switch not sent: {e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_becomes_the_request_torqueloop_switch_would_send() {
        let r = parse("switch spdhc at=4000 blend=20 controller.kp=[900,80]")
            .unwrap()
            .unwrap();
        assert_eq!(r.variant, u32::from(Variant::Spdhc.wire_id()));
        assert_eq!((r.at_seq, r.blend_cycles), (4000, 20));
        assert_eq!(
            get_text(&r.overrides, r.overrides_len),
            "controller.kp=[900,80]"
        );
        let next = parse("  switch de99 ").unwrap().unwrap();
        assert_eq!(next.at_seq, u64::MAX, "the next cycle");
        assert!(parse("   ").unwrap().is_none());
    }

    #[test]
    fn bad_lines_say_what_is_wrong() {
        assert!(parse("swap spd")
            .unwrap_err()
            .contains("unknown command `swap`"));
        assert!(parse("switch").unwrap_err().contains("which variant"));
        assert!(parse("switch pid")
            .unwrap_err()
            .contains("unknown variant `pid`"));
        assert!(parse("switch spd at=soon")
            .unwrap_err()
            .contains("whole number"));
        assert!(parse("switch spd at=18446744073709551615")
            .unwrap_err()
            .contains("reserved"));
        assert!(parse("switch spd blend=100001")
            .unwrap_err()
            .contains("limit of 100000 cycles"));
        assert!(parse("switch spd blend=100000").is_ok());
        assert!(parse("switch spd fast")
            .unwrap_err()
            .contains("not key=value"));
    }
}
