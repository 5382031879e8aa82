//! Removing what an instance left in `/dev/shm` and in iceoryx2's directories once none of its
//! processes is alive: the management file iceoryx2 0.10 keeps after the last node leaves, and
//! the files of nodes that were killed.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use crate::access::{is_instance_shm_file, SHM_DIR};
use crate::ipc;

/// Why an instance was not cleaned.
#[derive(Debug, thiserror::Error)]
pub enum CleanError {
    /// A process of the instance still runs.
    #[error("instance `{instance}` is in use by {who}: stop it first (nothing was removed)")]
    InUse {
        /// The instance.
        instance: String,
        /// Its live nodes, as `name (pid N)`.
        who: String,
    },
    /// A file could not be removed.
    #[error("cannot remove {path}: {source}")]
    Remove {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Every file of `instance` in `/dev/shm` and in iceoryx2's root, node and service directories.
pub fn instance_files(instance: &str) -> Vec<PathBuf> {
    let cfg = ipc::config(instance);
    let prefix = cfg.global.prefix.to_string();
    let dir = |p: String| PathBuf::from(p.trim_end_matches('/'));
    let mut files = files_of(Path::new(SHM_DIR), &prefix);
    let node_dir = dir(cfg.global.node_dir().to_string());
    for d in [
        dir(cfg.global.root_path().to_string()),
        node_dir.clone(),
        dir(cfg.global.service_dir().to_string()),
    ] {
        files.extend(files_of(&d, &prefix));
        files.extend(iceoryx2_files_of(&d, &prefix));
    }
    // A dead node's directory (named by its node id) holding only the instance's tags.
    for e in std::fs::read_dir(&node_dir).into_iter().flatten().flatten() {
        let path = e.path();
        if !path.is_dir() {
            continue;
        }
        let entries: Vec<String> = std::fs::read_dir(&path)
            .into_iter()
            .flatten()
            .flatten()
            .map(|f| f.file_name().to_string_lossy().into_owned())
            .collect();
        if !entries.is_empty() && entries.iter().all(|n| is_iceoryx2_file(n, &prefix)) {
            files.push(path);
        }
    }
    files.sort();
    files.dedup();
    files
}

/// Whether `name`, in one of iceoryx2's directories, is a file of the instance whose file
/// prefix is `prefix`: the prefix, a service hash (40 hex digits) or node id (decimal), then
/// `.` and the kind (`.service`, `.node_monitor`, `.service_tag`, `.port_tag`, …); or the
/// prefix and `node.details` (in a node's directory).
fn is_iceoryx2_file(name: &str, prefix: &str) -> bool {
    let Some(rest) = name.strip_prefix(prefix) else {
        return false;
    };
    // A node's own directory holds `<prefix>node.details`.
    if rest.starts_with("node.") {
        return true;
    }
    let id = rest.bytes().take_while(u8::is_ascii_hexdigit).count();
    id >= 16 && rest.as_bytes().get(id) == Some(&b'.')
}

/// The files of iceoryx2's directory `dir` that [`is_iceoryx2_file`] names for `prefix`.
fn iceoryx2_files_of(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| is_iceoryx2_file(&e.file_name().to_string_lossy(), prefix))
        .map(|e| e.path())
        .collect()
}

/// The entries of `dir` (files, or a dead node's directory) named for `prefix`.
fn files_of(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .filter_map(Result::ok)
        .filter(|e| is_instance_shm_file(&e.file_name().to_string_lossy(), prefix))
        .map(|e| e.path())
        .collect()
}

/// Removes every file of `instance` once none of its processes is alive (dead nodes are
/// removed through iceoryx2 first, the rest by name). Returns the paths removed; refuses,
/// removing nothing, while a node of the instance lives. A process that is starting on the
/// instance at that moment (its node not yet listed) loses its files: clean after a crash, not
/// during a start.
pub fn clean_instance(instance: &str) -> Result<Vec<PathBuf>, CleanError> {
    // What is there before anything looks: listing the nodes already lets iceoryx2 remove some
    // of a dead node's files, and all of them count as removed.
    let before = instance_files(instance);
    let live = ipc::live_nodes(instance, |_| true);
    if !live.is_empty() {
        let who: Vec<String> = live
            .iter()
            .map(|n| format!("{} (pid {})", n.name, n.pid))
            .collect();
        return Err(CleanError::InUse {
            instance: instance.into(),
            who: who.join(", "),
        });
    }
    ipc::remove_dead_nodes(instance);
    let mut removed: Vec<PathBuf> = before
        .into_iter()
        .filter(|p| std::fs::symlink_metadata(p).is_err())
        .collect();
    for path in instance_files(instance) {
        // Another user's file (planted, see crate::access) is theirs to remove: left as it is.
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.uid() == crate::access::euid() => {}
            _ => continue,
        }
        let result = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match result {
            Ok(()) => removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(CleanError::Remove { path, source }),
        }
    }
    Ok(removed)
}

/// The instances that have files in `/dev/shm` (named `tl_<instance>_<hash>_…`) or in
/// iceoryx2's node and service directories; an instance whose name holds `_` is found under
/// each reading of its name that matches a file.
pub fn instances_with_files() -> Vec<String> {
    let mut out = Vec::new();
    instances_named_in(Path::new(SHM_DIR), is_instance_shm_file, &mut out);
    // An instance whose /dev/shm files are gone may still have files in iceoryx2's
    // directories (a killed node's monitor and tags, a service's static config).
    let cfg = ipc::config("x");
    let dir = |p: String| PathBuf::from(p.trim_end_matches('/'));
    for d in [cfg.global.node_dir(), cfg.global.service_dir()] {
        instances_named_in(&dir(d.to_string()), is_iceoryx2_file, &mut out);
    }
    out.sort();
    out
}

/// Adds to `out` each instance that names a file of `dir` (`tl_<instance>_…`, as `is_file_of`
/// reads a name for an instance's file prefix), once.
fn instances_named_in(dir: &Path, is_file_of: fn(&str, &str) -> bool, out: &mut Vec<String>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("tl_") else {
            continue;
        };
        for (i, _) in rest.match_indices('_') {
            let instance = &rest[..i];
            if !instance.is_empty()
                && is_file_of(&name, &crate::services::prefix(instance))
                && !out.iter().any(|o| o == instance)
            {
                out.push(instance.to_owned());
            }
        }
    }
}
