//! Owner-only everything: no iceoryx2 file of an instance is writable by others, a management
//! file planted by another user is refused with what to remove, and another user's attempt on
//! an instance gets "permission denied", not iceoryx2's "InternalError". Each test runs on its
//! own instance. The parts that need a second user (chown, setpriv) run as root only (CI does);
//! elsewhere they say so and return.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};
use torqueloop_proto::access;
use torqueloop_system_tests::{
    bin_dir, binary, read_json_file, temp_dir, wait_with_timeout, KillOnDrop,
};

/// The uid the other user's processes run as (nobody).
const OTHER: u32 = 65534;

fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// Every file of `inst` in /dev/shm and under the iceoryx2 root, and the root's directories
/// that hold any of them.
fn instance_paths(inst: &str) -> Vec<PathBuf> {
    fn walk(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) -> bool {
        let mut any = false;
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let path = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                if walk(&path, prefix, out) {
                    out.push(path);
                    any = true;
                }
            } else if e.file_name().to_string_lossy().starts_with(prefix) {
                out.push(path);
                any = true;
            }
        }
        any
    }
    let prefix = torqueloop_proto::services::prefix(inst);
    let mut out: Vec<PathBuf> = std::fs::read_dir(access::SHM_DIR)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| access::is_instance_shm_file(&e.file_name().to_string_lossy(), &prefix))
        .map(|e| e.path())
        .collect();
    let root = Path::new("/tmp/iceoryx2");
    if walk(root, &prefix, &mut out) {
        out.push(root.into());
    }
    out
}

/// The instance's management file in /dev/shm, if there is one.
fn mgmt_file(inst: &str) -> Option<PathBuf> {
    instance_paths(inst)
        .into_iter()
        .find(|p| p.to_string_lossy().ends_with(".global_mgmt"))
}

fn mode(p: &Path) -> u32 {
    std::fs::symlink_metadata(p).unwrap().mode() & 0o7777
}

fn lockstep(inst: &str) -> Output {
    binary("torqueloop")
        .args([
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--quiet",
            "--json",
        ])
        .args(["--set", &format!("ipc.instance={inst}")])
        .output()
        .unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `torqueloop run` in realtime for `seconds`, its files in `dir`.
fn realtime(inst: &str, seconds: &str, dir: &Path) -> std::process::Child {
    binary("torqueloop")
        .args([
            "run",
            "--mode",
            "realtime",
            "--quiet",
            "--duration",
            seconds,
        ])
        .args(["--set", &format!("ipc.instance={inst}"), "--out"])
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Waits until the loop of `inst` runs (its ports are connected), at most 15 s.
fn wait_for_loop(inst: &str) {
    let until = Instant::now() + Duration::from_secs(15);
    while !instance_paths(inst)
        .iter()
        .any(|p| p.to_string_lossy().ends_with(".connection"))
    {
        assert!(Instant::now() < until, "the loop of {inst} did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    // the last nodes (helper threads, the supervisor) come up just after
    std::thread::sleep(Duration::from_millis(500));
}

/// `name` of the workspace, run as uid/gid [`OTHER`] with no supplementary groups, from a copy
/// it can execute if it cannot reach target/debug.
fn as_other_user(name: &str, scratch: &Path) -> Command {
    let _ = binary(name); // built
    let mut path = bin_dir().join(name);
    let reachable = Command::new("setpriv")
        .args(["--reuid", &OTHER.to_string(), "--regid", &OTHER.to_string()])
        .args(["--clear-groups", "test", "-x"])
        .arg(&path)
        .status()
        .is_ok_and(|s| s.success());
    if !reachable {
        std::fs::set_permissions(scratch, std::fs::Permissions::from_mode(0o755)).unwrap();
        let copy = scratch.join(name);
        std::fs::copy(&path, &copy).unwrap();
        std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755)).unwrap();
        path = copy;
    }
    let mut cmd = Command::new("setpriv");
    cmd.args(["--reuid", &OTHER.to_string(), "--regid", &OTHER.to_string()])
        .arg("--clear-groups")
        .arg(path)
        .current_dir("/");
    cmd
}

fn root_or_skip(what: &str) -> bool {
    let root = access::euid() == 0;
    if !root {
        eprintln!("skipped: {what} needs root (a second user); CI runs it as root");
    }
    root
}

#[test]
fn no_iceoryx2_file_of_a_running_instance_is_writable_by_others() {
    let inst = instance("own");
    let dir = temp_dir("perm-own");
    let mut run = realtime(&inst, "2", &dir);
    let _guard = KillOnDrop(vec![run.id()]);
    wait_for_loop(&inst);
    let me = access::euid();
    let paths = instance_paths(&inst);
    assert!(
        paths
            .iter()
            .any(|p| p.to_string_lossy().ends_with(".global_mgmt"))
            && paths.iter().any(|p| p.to_string_lossy().ends_with(".data"))
            && paths
                .iter()
                .any(|p| p.to_string_lossy().ends_with(".service")),
        "the running instance has a management file, data segments and services: {paths:?}"
    );
    for p in &paths {
        let m = std::fs::symlink_metadata(p).unwrap();
        assert_eq!(m.uid(), me, "{} is ours", p.display());
        assert_eq!(
            m.mode() & 0o022,
            0,
            "{} is writable by others (mode {:04o})",
            p.display(),
            m.mode() & 0o7777
        );
        if m.is_file() {
            assert_eq!(
                m.mode() & 0o077,
                0,
                "{} is owner-only (mode {:04o})",
                p.display(),
                m.mode() & 0o7777
            );
        }
    }
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    // The launcher removes what iceoryx2 0.10 keeps after the last node (the management file).
    assert_eq!(
        instance_paths(&inst),
        Vec::<PathBuf>::new(),
        "files of the instance outlived a clean stop"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The management file of `inst` as iceoryx2 made it while a run of the instance ran (path and
/// content); the run has ended and the launcher has removed it since.
fn management_file_of_a_run(inst: &str) -> (PathBuf, Vec<u8>) {
    let dir = temp_dir(&format!("perm-mgmt-{inst}"));
    let mut run = realtime(inst, "1", &dir);
    let _guard = KillOnDrop(vec![run.id()]);
    wait_for_loop(inst);
    let path = mgmt_file(inst).expect("a running instance has a management file");
    let content = std::fs::read(&path).unwrap();
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    assert!(!path.exists(), "a clean stop removes {}", path.display());
    let _ = std::fs::remove_dir_all(&dir);
    (path, content)
}

#[test]
fn a_planted_management_file_is_refused_naming_it_and_the_instance_works_once_it_is_removed() {
    let inst = instance("plant");
    let (mgmt, content) = management_file_of_a_run(&inst);

    // Ours but world-writable (as iceoryx2 0.10 leaves it after a crash): made owner-only, the
    // run works.
    std::fs::write(&mgmt, &content).unwrap();
    std::fs::set_permissions(&mgmt, std::fs::Permissions::from_mode(0o666)).unwrap();
    // Tightened by the first node, then removed at the clean stop; checked while it runs.
    let dir = temp_dir("perm-tighten");
    let mut run = realtime(&inst, "1", &dir);
    let _guard = KillOnDrop(vec![run.id()]);
    wait_for_loop(&inst);
    assert_eq!(mode(&mgmt), 0o600, "our own file is tightened");
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    let _ = std::fs::remove_dir_all(&dir);

    if !root_or_skip("a management file of another user") {
        let _ = std::fs::remove_file(&mgmt);
        return;
    }
    // Planted by another user: world-writable, theirs, content theirs (ours went with the
    // clean stop above).
    let _ = std::fs::remove_file(&mgmt);
    std::fs::write(&mgmt, [0u8; 16]).unwrap();
    std::fs::set_permissions(&mgmt, std::fs::Permissions::from_mode(0o666)).unwrap();
    std::os::unix::fs::chown(&mgmt, Some(OTHER), Some(OTHER)).unwrap();
    let out = binary("torqueloop-plant")
        .args(["--set", &format!("ipc.instance={inst}")])
        .args(["--set", "ipc.startup_timeout_s=2"])
        .output()
        .unwrap();
    let err = stderr(&out);
    assert!(!out.status.success(), "the plant refused to start: {err}");
    assert!(
        err.contains(&format!("refusing to use {}", mgmt.display())),
        "names the file: {err}"
    );
    assert!(
        err.contains(&format!("owned by uid {OTHER} (not you, uid 0)"))
            && err.contains("writable by others (mode 0666)"),
        "says what is wrong: {err}"
    );
    assert!(
        err.contains(&format!("rm {}", mgmt.display())) && err.contains("another ipc.instance"),
        "says what to do: {err}"
    );
    let m = std::fs::metadata(&mgmt).unwrap();
    assert_eq!(
        (m.uid(), mode(&mgmt)),
        (OTHER, 0o666),
        "their file is left as it was"
    );
    // The launcher refuses the same way (its plant does).
    let out = lockstep(&inst);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains(&format!("refusing to use {}", mgmt.display())),
        "{}",
        stderr(&out)
    );

    std::fs::remove_file(&mgmt).unwrap();
    let out = lockstep(&inst);
    assert!(out.status.success(), "works once removed: {}", stderr(&out));
    let _ = std::fs::remove_file(&mgmt);
}

#[test]
fn another_user_gets_permission_denied_and_the_running_loop_goes_on() {
    if !root_or_skip("starting processes as another user") {
        return;
    }
    let inst = instance("other");
    let dir = temp_dir("perm-other");
    let mut run = realtime(&inst, "3", &dir.join("run"));
    let _guard = KillOnDrop(vec![run.id()]);
    wait_for_loop(&inst);
    let mgmt = mgmt_file(&inst).unwrap();

    for name in ["torqueloop-controller", "torqueloop-plant"] {
        let out = as_other_user(name, &dir)
            .args(["--set", &format!("ipc.instance={inst}")])
            .args(["--set", "ipc.startup_timeout_s=1"])
            .output()
            .unwrap();
        let err = stderr(&out);
        assert!(!out.status.success(), "{name} as uid {OTHER}: {err}");
        assert!(
            err.contains("permission denied") && err.contains("belongs to uid 0"),
            "{name}: {err}"
        );
        assert!(err.contains(&mgmt.display().to_string()), "{name}: {err}");
        assert!(!err.contains("InternalError"), "{name}: {err}");
    }

    // A fresh instance of theirs: root's iceoryx2 directory is the obstacle, and they are told.
    let fresh = instance("fresh");
    let out = as_other_user("torqueloop-plant", &dir)
        .args(["--set", &format!("ipc.instance={fresh}")])
        .args(["--set", "ipc.startup_timeout_s=1"])
        .output()
        .unwrap();
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("permission denied: the iceoryx2 directory /tmp/iceoryx2")
            && err.contains("belongs to uid 0")
            && !err.contains("InternalError"),
        "{err}"
    );
    assert!(
        instance_paths(&fresh).is_empty(),
        "the refused attempt left nothing behind"
    );

    assert!(
        wait_with_timeout(&mut run, Duration::from_secs(20)).success(),
        "the root loop ran to its end"
    );
    let plant = read_json_file(&dir.join("run/plant.json"));
    assert!(plant["cycles"].as_u64().unwrap() >= 1000, "{plant}");
    let _ = std::fs::remove_file(&mgmt);
    let _ = std::fs::remove_dir_all(&dir);
}
