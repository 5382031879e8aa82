//! Which torqueloop instances run on this host, found the way iceoryx2 keeps them: every
//! service of instance `x` has a static description `tl_x_<hash>.service` in iceoryx2's
//! service directory (`torqueloop_proto::services::prefix`), and an instance is up while it
//! has a live plant or controller node (`torqueloop_proto::ipc::live_nodes`, which also
//! removes what dead nodes left).

use std::collections::BTreeSet;
use std::path::PathBuf;
use torqueloop_proto::{ipc, nodes};

/// iceoryx2's service directory (`/tmp/iceoryx2/services` by default).
pub fn service_dir() -> PathBuf {
    let cfg = iceoryx2::config::Config::default();
    PathBuf::from(cfg.global.root_path().as_str()).join(cfg.global.service.directory.as_str())
}

/// The instance a service file name belongs to: `tl_<instance>_<40 hex digits>.service`.
pub fn instance_of_file(name: &str) -> Option<&str> {
    let rest = name.strip_prefix("tl_")?.strip_suffix(".service")?;
    let (instance, hash) = rest.rsplit_once('_')?;
    let hex = hash.len() == 40 && hash.bytes().all(|b| b.is_ascii_hexdigit());
    let valid = !instance.is_empty()
        && instance
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    (hex && valid).then_some(instance)
}

/// Every instance that has service files on this host (up or not), by name.
pub fn instances_with_services() -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    if let Ok(entries) = std::fs::read_dir(service_dir()) {
        for e in entries.flatten() {
            if let Some(instance) = e.file_name().to_str().and_then(instance_of_file) {
                found.insert(instance.to_owned());
            }
        }
    }
    found
}

/// Whether `instance` has a live plant or controller.
pub fn is_up(instance: &str) -> bool {
    !ipc::live_nodes(instance, |n| {
        n == nodes::PLANT
            || n.strip_prefix(nodes::CONTROLLER)
                .is_some_and(|rest| rest.is_empty() || rest.starts_with('/'))
    })
    .is_empty()
}

/// Which instances a bridge serves: `--instances` patterns (`*` any run of characters, `?`
/// one); none given serves every instance.
#[derive(Debug, Clone, Default)]
pub struct Filter {
    patterns: Vec<String>,
}

impl Filter {
    /// Serves the instances matching any of `patterns` (all when empty).
    pub fn new(patterns: Vec<String>) -> Self {
        Self { patterns }
    }

    /// Whether `instance` is served.
    pub fn matches(&self, instance: &str) -> bool {
        self.patterns.is_empty() || self.patterns.iter().any(|p| glob(p, instance))
    }
}

/// `*` matches any run of characters, `?` one; everything else itself.
pub fn glob(pattern: &str, text: &str) -> bool {
    let p: Vec<char> = pattern.chars().collect();
    let t: Vec<char> = text.chars().collect();
    // Iterative matching with one backtrack point (the last `*`).
    let (mut i, mut j) = (0usize, 0usize);
    let mut star: Option<(usize, usize)> = None;
    while j < t.len() {
        if i < p.len() && (p[i] == '?' || p[i] == t[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some((i, j));
            i += 1;
        } else if let Some((si, sj)) = star {
            i = si + 1;
            j = sj + 1;
            star = Some((si, sj + 1));
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_files_name_their_instance() {
        let hash = "45dc1683765b1bb9df6d474512ac131532a3a094";
        assert_eq!(
            instance_of_file(&format!("tl_lab1_{hash}.service")),
            Some("lab1")
        );
        assert_eq!(
            instance_of_file(&format!("tl_a_b-c_{hash}.service")),
            Some("a_b-c")
        );
        assert_eq!(instance_of_file(&format!("iox2_{hash}.service")), None);
        assert_eq!(instance_of_file("tl_lab1_xyz.service"), None);
        assert_eq!(instance_of_file(&format!("tl_lab1_{hash}.dynamic")), None);
    }

    #[test]
    fn patterns_select_instances() {
        assert!(glob("*", "anything"));
        assert!(glob("t123*", "t123fleet-a"));
        assert!(!glob("t123*", "t124fleet-a"));
        assert!(glob("lab?", "lab1"));
        assert!(!glob("lab?", "lab12"));
        assert!(glob("*-a", "t1-a"));
        assert!(glob("a*b*c", "aXXbYYc"));
        assert!(!glob("a*b*c", "aXXbYY"));
        assert!(Filter::default().matches("x"));
        assert!(!Filter::new(vec!["y*".into()]).matches("x"));
    }
}
