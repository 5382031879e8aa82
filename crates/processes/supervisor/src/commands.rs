//! Swap requests typed into the supervisor (its stdin), one per line:
//!
//! ```text
//! switch <variant> [at=<seq>] [blend=<cycles>] [<controller.key>=<value>]...
//! ```
//!
//! A line becomes the same request `torqueloop switch` sends; the answer is printed. This runs
//! on the supervisor's `commands` helper thread with its own iceoryx2 node, never near the
//! loop; it reads stdin a tenth of a second at a time, so it stops when told (a request in
//! flight finishes first). The controller checks every request's bounds; a line is refused
//! here already for what needs no period to know (`at=2^64 − 1`, a blend past the limit).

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

/// The longest line taken; a longer one is dropped whole, saying so.
pub const MAX_LINE: usize = 64 * 1024;

/// Splits the bytes read into lines of at most [`MAX_LINE`] bytes; a longer line is dropped
/// whole (up to its newline) and counted.
#[derive(Debug, Default)]
pub struct Lines {
    pending: Vec<u8>,
    skipping: bool,
    /// Lines dropped for their length.
    pub dropped: u64,
}

impl Lines {
    /// Takes `bytes`; calls `each` with every line they complete (without its line end).
    pub fn push(&mut self, bytes: &[u8], mut each: impl FnMut(&str)) {
        for &b in bytes {
            if b == b'\n' {
                if !self.skipping {
                    each(String::from_utf8_lossy(&self.pending).trim_end());
                }
                self.pending.clear();
                self.skipping = false;
            } else if self.skipping {
            } else if self.pending.len() == MAX_LINE {
                self.pending.clear();
                self.skipping = true;
                self.dropped += 1;
            } else {
                self.pending.push(b);
            }
        }
    }

    /// The input ended: calls `each` with its last line if that had no newline.
    pub fn finish(&mut self, mut each: impl FnMut(&str)) {
        if !self.skipping && !self.pending.is_empty() {
            each(String::from_utf8_lossy(&self.pending).trim_end());
        }
        self.pending.clear();
    }
}

/// Reads requests from stdin until it closes or `stop`, sends each and prints the answer.
pub fn serve_stdin(instance: &str, stop: &torqueloop_rt::helpers::StopFlag) {
    let mut lines = Lines::default();
    let mut buf = [0u8; 4096];
    while !stop.requested() {
        match torqueloop_rt::host::read_stdin_within(&mut buf, Duration::from_millis(100)) {
            Ok(None) => {}
            Ok(Some(0)) | Err(_) => {
                lines.finish(|line| serve_line(instance, line));
                return;
            }
            Ok(Some(n)) => {
                let dropped = lines.dropped;
                lines.push(&buf[..n], |line| serve_line(instance, line));
                if lines.dropped > dropped {
                    torqueloop_rt::say_out!(
                        "supervisor: a line of over {MAX_LINE} bytes was dropped"
                    );
                }
            }
        }
    }
}

/// Parses one line, sends its request and prints the answer.
fn serve_line(instance: &str, line: &str) {
    let request = match parse(line) {
        Ok(Some(r)) => r,
        Ok(None) => return,
        Err(e) => {
            torqueloop_rt::say_out!("supervisor: {e}");
            return;
        }
    };
    let until = Instant::now() + Duration::from_secs(15);
    match ipc::request_switch(instance, "torqueloop-supervisor-switch", request, until) {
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
    fn input_is_split_into_lines_and_an_overlong_one_is_dropped_whole() {
        let mut lines = Lines::default();
        let mut got = Vec::new();
        lines.push(b"switch spd\r\nswi", |l| got.push(l.to_owned()));
        lines.push(b"tch spdhc\n", |l| got.push(l.to_owned()));
        assert_eq!(got, ["switch spd", "switch spdhc"]);
        got.clear();
        let long = vec![b'x'; MAX_LINE + 10];
        lines.push(&long, |l| got.push(l.to_owned()));
        lines.push(b"still the long one\nswitch spsd\nlast", |l| {
            got.push(l.to_owned())
        });
        assert_eq!(got, ["switch spsd"]);
        assert_eq!(lines.dropped, 1);
        lines.finish(|l| got.push(l.to_owned()));
        assert_eq!(got, ["switch spsd", "last"]);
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
