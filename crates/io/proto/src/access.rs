//! Owner-only iceoryx2 files: who may use an instance, checked before every node is created.
//!
//! iceoryx2 0.10 makes every file of an instance owner-only (data segments and node monitors
//! 0600, static service and node files 0400, directories 0750) except one: the instance's node
//! counter in `/dev/shm/<prefix><hash>_node.<version>.global_mgmt`, which it creates with
//! `enable_global_access(true)` and fchmods to 0666 explicitly (so neither a config setting nor
//! the umask changes it; only the `dev_permissions` feature, which widens everything else too).
//! Another local user could then pre-create or overwrite it and block every later start of the
//! instance. So, before [`crate::ipc::node`] creates a node, [`check`]:
//!
//! * refuses a management file of the instance that belongs to another user or is not a
//!   regular file, naming it and saying what to remove;
//! * makes a management file of our own owner-only (0600) if iceoryx2 (or anyone) left it
//!   wider;
//! * refuses an iceoryx2 directory (root, `nodes`, `services`) that we cannot create files in,
//!   that belongs to another user (root excepted) or that others may write;
//!
//! and after the node is created (or failed), [`tighten`] makes the management file it may have
//! just created owner-only. When node or service creation fails anyway, [`explain`] turns
//! iceoryx2's bare `InternalError` into "permission denied: … belongs to uid N …" when a file of
//! the instance is another user's.

use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use iceoryx2::prelude::Config;

/// Where POSIX shared memory lives (iceoryx2's data segments and the management file).
pub const SHM_DIR: &str = "/dev/shm";

/// The mode owner-only files get.
pub const OWNER_ONLY: u32 = 0o600;

/// Why an instance's iceoryx2 files may not be used by this process.
#[derive(Debug, thiserror::Error)]
pub enum AccessError {
    /// A file of the instance belongs to another user and we may not use it.
    #[error(
        "permission denied: instance `{instance}` belongs to uid {owner}, not to you (uid {me}): \
         {path} is owned by uid {owner} (mode {mode:04o}); run as uid {owner}, or pick another \
         ipc.instance (if the file is stale, uid {owner} or root can remove it: rm {path})"
    )]
    Denied {
        /// The instance.
        instance: String,
        /// The file.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// Our effective uid.
        me: u32,
        /// Its permission bits.
        mode: u32,
    },
    /// A management file of the instance belongs to another user (we could open it, but its
    /// content is theirs), or is not a regular file.
    #[error(
        "refusing to use {path}: {why}; another user may have created it to block instance \
         `{instance}`: remove it (rm {path}) or pick another ipc.instance"
    )]
    Foreign {
        /// The instance.
        instance: String,
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// An iceoryx2 directory we cannot create files in.
    #[error(
        "permission denied: the iceoryx2 directory {path} belongs to uid {owner} (mode \
         {mode:04o}) and you (uid {me}) cannot create files in it; iceoryx2 0.10 keeps the node \
         and service files of every instance on this host there, so run torqueloop as uid \
         {owner}"
    )]
    DirDenied {
        /// The directory.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// Our effective uid.
        me: u32,
        /// Its permission bits.
        mode: u32,
    },
    /// An iceoryx2 directory another user controls.
    #[error(
        "refusing to use the iceoryx2 directory {path}: {why}; another user could remove or \
         replace the files of every instance in it: stop the iceoryx2 processes of this host and \
         remove it (rm -r {path})"
    )]
    UnsafeDir {
        /// The directory.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// Making a management file owner-only failed.
    #[error("cannot make {path} owner-only (chmod 0600): {source}; remove it (rm {path}) and start again")]
    Chmod {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

/// Our effective uid.
pub fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions, touches no memory of ours and cannot fail.
    unsafe { libc::geteuid() }
}

/// Whether this process (its effective ids and groups) may access `path` with `mode`
/// (`libc::R_OK | libc::W_OK | libc::X_OK` bits).
fn may(path: &Path, mode: libc::c_int) -> bool {
    let Ok(c) = CString::new(path.as_os_str().as_bytes()) else {
        return false;
    };
    // SAFETY: `c` is a valid NUL-terminated string that outlives the call; faccessat only
    // reads it and dereferences nothing else.
    unsafe { libc::faccessat(libc::AT_FDCWD, c.as_ptr(), mode, libc::AT_EACCESS) == 0 }
}

/// The instance named by an iceoryx2 prefix `tl_<instance>_` (for messages).
fn instance_of(cfg: &Config) -> String {
    let prefix = cfg.global.prefix.to_string();
    prefix
        .strip_prefix("tl_")
        .and_then(|p| p.strip_suffix('_'))
        .unwrap_or(&prefix)
        .to_owned()
}

/// Whether `name` is a shared-memory file of the instance with iceoryx2 prefix `prefix`:
/// `<prefix><40 hex digits of a type hash>_…`. (The hash keeps instance `a` from matching the
/// files of instance `a_b`.)
pub fn is_instance_shm_file(name: &str, prefix: &str) -> bool {
    let Some(rest) = name.strip_prefix(prefix) else {
        return false;
    };
    let b = rest.as_bytes();
    b.len() > 41 && b[..40].iter().all(u8::is_ascii_hexdigit) && b[40] == b'_'
}

/// The instance's files in `shm_dir` (normally [`SHM_DIR`]).
fn shm_files(shm_dir: &Path, cfg: &Config) -> Vec<PathBuf> {
    let prefix = cfg.global.prefix.to_string();
    let Ok(dir) = std::fs::read_dir(shm_dir) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = dir
        .filter_map(Result::ok)
        .filter(|e| is_instance_shm_file(&e.file_name().to_string_lossy(), &prefix))
        .map(|e| e.path())
        .collect();
    files.sort();
    files
}

/// The instance's management files in `shm_dir` (one per iceoryx2 version that used it).
fn mgmt_files(shm_dir: &Path, cfg: &Config) -> Vec<PathBuf> {
    let suffix = cfg.global.node.global_mgmt_suffix.to_string();
    shm_files(shm_dir, cfg)
        .into_iter()
        .filter(|p| p.to_string_lossy().ends_with(&suffix))
        .collect()
}

/// The iceoryx2 directories every node of `cfg` creates files in.
fn iceoryx2_dirs(cfg: &Config) -> Vec<PathBuf> {
    let dir = |p: String| PathBuf::from(p.trim_end_matches('/'));
    vec![
        dir(cfg.global.root_path().to_string()),
        dir(cfg.global.node_dir().to_string()),
        dir(cfg.global.service_dir().to_string()),
    ]
}

fn check_dir(path: &Path, me: u32) -> Result<(), AccessError> {
    let Ok(meta) = std::fs::symlink_metadata(path) else {
        return Ok(()); // iceoryx2 creates it (0750)
    };
    let mode = meta.mode() & 0o7777;
    if !meta.is_dir() {
        return Err(AccessError::UnsafeDir {
            path: path.into(),
            why: "it is not a directory (a symbolic link or a file)".into(),
        });
    }
    if !may(path, libc::W_OK | libc::X_OK) {
        return Err(AccessError::DirDenied {
            path: path.into(),
            owner: meta.uid(),
            me,
            mode,
        });
    }
    if meta.uid() != me && meta.uid() != 0 {
        return Err(AccessError::UnsafeDir {
            path: path.into(),
            why: format!("it is owned by uid {} (not you, uid {me})", meta.uid()),
        });
    }
    if mode & 0o022 != 0 {
        return Err(AccessError::UnsafeDir {
            path: path.into(),
            why: format!("it is writable by others (mode {mode:04o})"),
        });
    }
    Ok(())
}

/// The verdict on one management file that exists: refused, or ours (made owner-only).
fn check_mgmt(path: &Path, instance: &str, me: u32) -> Result<(), AccessError> {
    let Ok(meta) = std::fs::symlink_metadata(path) else {
        return Ok(()); // gone meanwhile: iceoryx2 creates a fresh one
    };
    let mode = meta.mode() & 0o7777;
    if !meta.file_type().is_file() {
        return Err(AccessError::Foreign {
            instance: instance.into(),
            path: path.into(),
            why: "it is not a regular file".into(),
        });
    }
    if meta.uid() != me {
        if me != 0 && !may(path, libc::R_OK | libc::W_OK) {
            return Err(AccessError::Denied {
                instance: instance.into(),
                path: path.into(),
                owner: meta.uid(),
                me,
                mode,
            });
        }
        let writable = if mode & 0o022 != 0 {
            " and writable by others"
        } else {
            ""
        };
        return Err(AccessError::Foreign {
            instance: instance.into(),
            path: path.into(),
            why: format!(
                "it is owned by uid {} (not you, uid {me}){writable} (mode {mode:04o})",
                meta.uid()
            ),
        });
    }
    make_owner_only(path, mode)
}

fn make_owner_only(path: &Path, mode: u32) -> Result<(), AccessError> {
    if mode & 0o077 == 0 {
        return Ok(());
    }
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(OWNER_ONLY)).map_err(|source| {
        AccessError::Chmod {
            path: path.into(),
            source,
        }
    })
}

/// Checks, before a node of `cfg`'s instance is created, that no file or directory it would
/// use belongs to or is writable by another user; makes the instance's management file
/// owner-only if it is ours.
pub fn check(cfg: &Config) -> Result<(), AccessError> {
    check_in(Path::new(SHM_DIR), cfg, true)
}

fn check_in(shm_dir: &Path, cfg: &Config, dirs: bool) -> Result<(), AccessError> {
    let me = euid();
    // The instance's own file first: "instance `x` belongs to uid N" says more than the
    // directory every instance shares.
    let instance = instance_of(cfg);
    for f in mgmt_files(shm_dir, cfg) {
        check_mgmt(&f, &instance, me)?;
    }
    if dirs {
        for d in iceoryx2_dirs(cfg) {
            check_dir(&d, me)?;
        }
    }
    Ok(())
}

/// Makes every management file of `cfg`'s instance that is ours owner-only (iceoryx2 has just
/// created it 0666); another user's is left alone ([`check`] refuses it).
pub fn tighten(cfg: &Config) -> Result<(), AccessError> {
    tighten_in(Path::new(SHM_DIR), cfg)
}

fn tighten_in(shm_dir: &Path, cfg: &Config) -> Result<(), AccessError> {
    let me = euid();
    for f in mgmt_files(shm_dir, cfg) {
        if let Ok(meta) = std::fs::symlink_metadata(&f) {
            if meta.file_type().is_file() && meta.uid() == me {
                make_owner_only(&f, meta.mode() & 0o7777)?;
            }
        }
    }
    Ok(())
}

/// Why creating a node or service of `cfg`'s instance failed, when permissions are the cause:
/// an iceoryx2 directory or management file [`check`] refuses, or a file of the instance (in
/// /dev/shm or under the iceoryx2 root) that belongs to another user and that we may not open.
pub fn explain(cfg: &Config) -> Option<AccessError> {
    explain_in(Path::new(SHM_DIR), cfg)
}

fn explain_in(shm_dir: &Path, cfg: &Config) -> Option<AccessError> {
    if let Err(e) = check_in(shm_dir, cfg, true) {
        return Some(e);
    }
    let me = euid();
    let instance = instance_of(cfg);
    let prefix = cfg.global.prefix.to_string();
    let mut files = shm_files(shm_dir, cfg);
    for d in iceoryx2_dirs(cfg).iter().skip(1) {
        collect_prefixed(d, &prefix, 2, &mut files);
    }
    files.into_iter().find_map(|path| {
        let meta = std::fs::symlink_metadata(&path).ok()?;
        (meta.uid() != me && !may(&path, libc::R_OK)).then(|| AccessError::Denied {
            instance: instance.clone(),
            owner: meta.uid(),
            me,
            mode: meta.mode() & 0o7777,
            path,
        })
    })
}

/// Files under `dir` (to `depth` levels) whose names start with `prefix`.
fn collect_prefixed(dir: &Path, prefix: &str, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.filter_map(Result::ok) {
        let path = e.path();
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            if depth > 1 {
                collect_prefixed(&path, prefix, depth - 1, out);
            }
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HASH: &str = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tl-access-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn mgmt(dir: &Path, instance: &str, mode: u32) -> PathBuf {
        let p = dir.join(format!(
            "{}{HASH}_node.0_10_0.global_mgmt",
            crate::services::prefix(instance)
        ));
        std::fs::write(&p, [0u8; 16]).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        p
    }

    fn mode(p: &Path) -> u32 {
        std::fs::metadata(p).unwrap().mode() & 0o7777
    }

    #[test]
    fn instance_files_are_told_apart_by_the_type_hash() {
        let name = format!("tl_a_{HASH}_node.0_10_0.global_mgmt");
        assert!(is_instance_shm_file(&name, "tl_a_"));
        assert!(!is_instance_shm_file(&name, "tl_b_"));
        let other = format!("tl_a_b_{HASH}_node.0_10_0.global_mgmt");
        assert!(!is_instance_shm_file(&other, "tl_a_"));
        assert!(is_instance_shm_file(&other, "tl_a_b_"));
        assert!(!is_instance_shm_file("tl_a_short_node", "tl_a_"));
    }

    #[test]
    fn our_world_writable_management_file_is_made_owner_only() {
        let dir = scratch("own");
        let cfg = crate::ipc::config("acc1");
        let p = mgmt(&dir, "acc1", 0o666);
        let untouched = mgmt(&dir, "acc1x", 0o666);
        check_in(&dir, &cfg, false).unwrap();
        assert_eq!(mode(&p), 0o600);
        assert_eq!(
            mode(&untouched),
            0o666,
            "another instance's file is left alone"
        );
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        tighten_in(&dir, &cfg).unwrap();
        assert_eq!(mode(&p), 0o600);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_management_file_that_is_not_a_regular_file_is_refused() {
        let dir = scratch("lnk");
        let cfg = crate::ipc::config("acc2");
        let target = dir.join("elsewhere");
        std::fs::write(&target, b"x").unwrap();
        let link = dir.join(format!("tl_acc2_{HASH}_node.0_10_0.global_mgmt"));
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let err = check_in(&dir, &cfg, false).unwrap_err().to_string();
        assert!(
            err.contains("refusing to use") && err.contains("not a regular file"),
            "{err}"
        );
        assert!(err.contains(&format!("rm {}", link.display())), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_foreign_management_file_is_refused_with_what_to_remove() {
        if euid() != 0 {
            eprintln!("skipped: needs root to give a file to another uid");
            return;
        }
        let dir = scratch("foreign");
        let cfg = crate::ipc::config("acc3");
        let p = mgmt(&dir, "acc3", 0o666);
        std::os::unix::fs::chown(&p, Some(65534), Some(65534)).unwrap();
        let err = check_in(&dir, &cfg, false).unwrap_err().to_string();
        assert!(
            err.contains(&format!("refusing to use {}", p.display())),
            "{err}"
        );
        assert!(err.contains("owned by uid 65534 (not you, uid 0)"), "{err}");
        assert!(err.contains("writable by others (mode 0666)"), "{err}");
        assert!(err.contains(&format!("rm {}", p.display())), "{err}");
        assert_eq!(mode(&p), 0o666, "another user's file is not changed");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_world_writable_directory_is_refused() {
        let dir = scratch("dir");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let err = check_dir(&dir, euid()).unwrap_err().to_string();
        assert!(err.contains("writable by others (mode 0777)"), "{err}");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o750)).unwrap();
        check_dir(&dir, euid()).unwrap();
        check_dir(&dir.join("absent"), euid()).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
