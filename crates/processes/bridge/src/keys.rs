//! The bridge's Zenoh key expressions: everything lives under `torqueloop/<host>/…`.
//!
//! | key | what | how |
//! |---|---|---|
//! | `torqueloop/<host>/<instance>/cycle` | cycle records, decimated to `--rate` | put |
//! | `torqueloop/<host>/<instance>/status/<source>` | each controller's status, decimated | put |
//! | `torqueloop/<host>/<instance>/events` | swap, handover and fallback notices | put |
//! | `torqueloop/<host>/<instance>/latency` | per second and stage: count, p50, p99, max | put, get |
//! | `torqueloop/<host>/<instance>/live` | the live line `fleet` shows | put, get |
//! | `torqueloop/<host>/bridge` | the bridge: host, instances, read-only or not, counters | get |
//! | `torqueloop/<host>/<instance>/switch` | remote `torqueloop switch` (`--allow-remote-control`) | get |
//! | `torqueloop/<host>/<instance>/handover` | remote `torqueloop handover` (likewise) | get |

/// The first chunk of every key.
pub const ROOT: &str = "torqueloop";

/// `torqueloop/<host>/<instance>/<leaf>`.
pub fn instance_key(host: &str, instance: &str, leaf: &str) -> String {
    format!("{ROOT}/{host}/{instance}/{leaf}")
}

/// Decimated cycle records.
pub fn cycle(host: &str, instance: &str) -> String {
    instance_key(host, instance, "cycle")
}

/// A controller's decimated status.
pub fn status(host: &str, instance: &str, source: u32) -> String {
    instance_key(host, instance, &format!("status/{source}"))
}

/// Swap, handover and fallback notices.
pub fn events(host: &str, instance: &str) -> String {
    instance_key(host, instance, "events")
}

/// The per-second latency summary.
pub fn latency(host: &str, instance: &str) -> String {
    instance_key(host, instance, "latency")
}

/// The live line.
pub fn live(host: &str, instance: &str) -> String {
    instance_key(host, instance, "live")
}

/// Remote swap requests.
pub fn switch(host: &str, instance: &str) -> String {
    instance_key(host, instance, "switch")
}

/// Remote handover requests.
pub fn handover(host: &str, instance: &str) -> String {
    instance_key(host, instance, "handover")
}

/// The bridge's own description.
pub fn bridge(host: &str) -> String {
    format!("{ROOT}/{host}/bridge")
}

/// The leaves a remote client may only query, naming one instance exactly.
pub const CONTROL_LEAVES: [&str; 2] = ["switch", "handover"];

/// A host or instance name usable as one chunk of a key expression: not empty, none of
/// `/ * $ # ?` and no white space or control character, not starting with `@`.
pub fn check_chunk(what: &str, name: &str) -> Result<(), String> {
    let bad = name
        .chars()
        .find(|c| matches!(c, '/' | '*' | '$' | '#' | '?') || c.is_whitespace() || c.is_control());
    if name.is_empty() {
        Err(format!("the {what} name is empty"))
    } else if let Some(c) = bad {
        Err(format!(
            "the {what} name `{name}` has {c:?}, which a Zenoh key chunk cannot hold; pick another with --{what}"
        ))
    } else if name.starts_with('@') {
        Err(format!(
            "the {what} name `{name}` starts with `@` (Zenoh's admin space); pick another"
        ))
    } else {
        Ok(())
    }
}

/// `(host, instance, leaf)` of `torqueloop/<host>/<instance>/<leaf…>`; `None` for any other
/// key (including the bridge's own `torqueloop/<host>/bridge`).
pub fn parse(key: &str) -> Option<(&str, &str, &str)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (host, rest) = rest.split_once('/')?;
    let (instance, leaf) = rest.split_once('/')?;
    Some((host, instance, leaf))
}

/// Whether a key expression holds a wildcard (`*`, `**`, `$*`).
pub fn has_wildcard(key: &str) -> bool {
    key.contains('*')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_live_under_the_host_and_instance() {
        assert_eq!(cycle("rig1", "lab"), "torqueloop/rig1/lab/cycle");
        assert_eq!(status("rig1", "lab", 2), "torqueloop/rig1/lab/status/2");
        assert_eq!(live("rig1", "lab"), "torqueloop/rig1/lab/live");
        assert_eq!(bridge("rig1"), "torqueloop/rig1/bridge");
        assert_eq!(
            parse("torqueloop/rig1/lab/status/2"),
            Some(("rig1", "lab", "status/2"))
        );
        assert_eq!(parse("torqueloop/rig1/bridge"), None);
        assert_eq!(parse("other/rig1/lab/live"), None);
        assert!(has_wildcard("torqueloop/*/lab/switch"));
        assert!(!has_wildcard("torqueloop/rig1/lab/switch"));
    }

    #[test]
    fn names_that_are_not_one_key_chunk_are_refused_saying_why() {
        assert!(check_chunk("host", "rig-1.lab").is_ok());
        assert!(check_chunk("host", "").unwrap_err().contains("empty"));
        assert!(check_chunk("host", "a/b").unwrap_err().contains("'/'"));
        assert!(check_chunk("host", "a*").unwrap_err().contains("'*'"));
        assert!(check_chunk("host", "a b").is_err());
        assert!(check_chunk("host", "@x").unwrap_err().contains("admin"));
    }
}
