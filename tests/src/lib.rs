//! Helpers for the system tests: find the workspace's binaries and configs, run them, parse
//! their JSON.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The directory holding the built binaries (`target/debug`), found from the test executable.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/debug/deps/<test> → target/debug
    exe.parent()
        .and_then(|deps| deps.parent())
        .expect("target directory")
        .to_path_buf()
}

/// Builds the workspace's binaries once per test process, in the profile and target directory
/// the tests were built with — unless nextest's setup script did before the tests started.
///
/// `cargo test` and `cargo nextest run` build a package's binaries only for that package's own
/// integration tests, so the binaries of the other packages these tests start may be missing or
/// stale. Cargo's build lock serialises the test processes that call this at once; after the
/// first, the build is a no-op check.
fn ensure_built() {
    static BUILT: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    BUILT.get_or_init(|| {
        // `cargo nextest run`'s setup script (tests/build-bins.sh) built them before any test.
        if std::env::var_os("TORQUELOOP_BINS_BUILT").is_some() {
            return;
        }
        let dir = bin_dir();
        let profile = dir.file_name().and_then(|n| n.to_str()).unwrap_or("debug");
        let target_dir = dir.parent().expect("target directory");
        let mut cargo = Command::new(option_env!("CARGO").unwrap_or("cargo"));
        cargo
            .current_dir(workspace_root())
            .args(["build", "--workspace", "--bins", "--quiet", "--target-dir"])
            .arg(target_dir);
        match profile {
            "debug" => {}
            "release" => {
                cargo.arg("--release");
            }
            other => {
                cargo.args(["--profile", other]);
            }
        }
        let out = cargo.output().expect("cargo starts");
        assert!(
            out.status.success(),
            "building the workspace binaries failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    });
}

/// The workspace's root directory.
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// A command for the workspace binary `name`, built first if it is missing or stale.
pub fn binary(name: &str) -> Command {
    ensure_built();
    clean_up_at_exit();
    let path = bin_dir().join(name);
    assert!(
        path.exists(),
        "{} is not a binary of the workspace",
        path.display()
    );
    Command::new(path)
}

/// `configs/<name>` of the workspace.
pub fn config(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(name)
}

/// Runs `cmd`, returning its output; panics with stderr if it could not start.
pub fn run(cmd: &mut Command) -> Output {
    cmd.output().expect("binary starts")
}

/// stdout parsed as one JSON object; panics with both streams if it is not.
pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not one JSON object ({e}):\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// Set to keep what the tests made (their temporary directories, their instances' iceoryx2
/// files), to look at after a failure.
pub const KEEP_TEST_FILES: &str = "TORQUELOOP_KEEP_TEST_FILES";

/// Makes this test process remove, when it exits, what it made: its temporary directories
/// ([`temp_dir`]: `torqueloop-test-<tag>-<pid>`) and the /dev/shm and iceoryx2 files of its
/// instances (`t<pid><tag>` or `t<tag><pid>` by the tests' convention), as `torqueloop clean` does — what the
/// processes it started by hand and killed left. Unless [`KEEP_TEST_FILES`] is set.
pub fn clean_up_at_exit() {
    static REGISTERED: std::sync::Once = std::sync::Once::new();
    REGISTERED.call_once(|| {
        // SAFETY: `atexit` takes a plain `extern "C" fn()` that lives as long as the program;
        // ours touches only the file system and never unwinds (it catches every panic).
        unsafe {
            libc::atexit(remove_what_this_test_made);
        }
    });
}

extern "C" fn remove_what_this_test_made() {
    let _ = std::panic::catch_unwind(remove_files_of_process);
}

/// Removes the temporary directories and instance files of this process (see
/// [`clean_up_at_exit`]); returns what it removed.
pub fn remove_files_of_process() -> Vec<PathBuf> {
    if std::env::var_os(KEEP_TEST_FILES).is_some() {
        return Vec::new();
    }
    let pid = std::process::id();
    let mut removed = Vec::new();
    let suffix = format!("-{pid}");
    for e in std::fs::read_dir(std::env::temp_dir())
        .into_iter()
        .flatten()
        .flatten()
    {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("torqueloop-test-")
            && name.ends_with(&suffix)
            && std::fs::remove_dir_all(e.path()).is_ok()
        {
            removed.push(e.path());
        }
    }
    let pid_text = pid.to_string();
    let prefix = format!("t{pid}");
    for instance in torqueloop_proto::clean::instances_with_files() {
        // `t<pid><tag>` (the system tests) or `t<tag><pid>` (the crates' tests); a pid next
        // to another digit is another process's (a longer pid).
        let ours = instance
            .strip_prefix(&prefix)
            .is_some_and(|rest| !rest.starts_with(|c: char| c.is_ascii_digit()))
            || instance.starts_with('t')
                && instance
                    .strip_suffix(&pid_text)
                    .is_some_and(|rest| !rest.ends_with(|c: char| c.is_ascii_digit()));
        if ours {
            if let Ok(files) = torqueloop_proto::clean::clean_instance(&instance) {
                removed.extend(files);
            }
        }
    }
    removed
}

/// A fresh, empty temporary directory unique to this test, removed when the test process
/// exits ([`clean_up_at_exit`]).
pub fn temp_dir(tag: &str) -> PathBuf {
    clean_up_at_exit();
    let dir = std::env::temp_dir().join(format!("torqueloop-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// This test process's instance for `tag`: `t<pid><tag>`, which the clean-up at exit finds.
pub fn instance(tag: &str) -> String {
    format!("t{}{tag}", std::process::id())
}

/// stdout and stderr of `out` together, for a failure's message.
pub fn output_text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A finished `torqueloop run --mode lockstep` of the paper's SPD+ preset for `duration_s`
/// seconds of loop time, with `--set` overrides `sets`, on its own instance: its `--out`
/// directory (fresh, removed at exit).
pub fn lockstep_run(tag: &str, duration_s: f64, sets: &[&str]) -> PathBuf {
    let dir = temp_dir(tag).join("run");
    let mut cmd = binary("torqueloop");
    cmd.args(["run", "--mode", "lockstep", "--quiet", "--duration"])
        .arg(duration_s.to_string())
        .arg("--config")
        .arg(config("paper-spd.toml"))
        .args(["--set", &format!("ipc.instance={}", instance(tag))]);
    for s in sets {
        cmd.args(["--set", s]);
    }
    let out = run(cmd.arg("--out").arg(&dir));
    assert!(out.status.success(), "{}", output_text(&out));
    dir
}

/// `torqueloop run --controller external` on the built-in default configuration (nothing set
/// but the instance), its JSON report on stdout and its files in `out_dir`, spawned: it waits
/// for an external controller on the active source's board.
pub fn spawn_external_run(inst: &str, mode: &str, duration_s: u32, out_dir: &Path) -> Child {
    binary("torqueloop")
        .args([
            "run",
            "--controller",
            "external",
            "--mode",
            mode,
            "--duration",
        ])
        .arg(duration_s.to_string())
        .args([
            "--json",
            "--quiet",
            "--set",
            &format!("ipc.instance={inst}"),
        ])
        .arg("--out")
        .arg(out_dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("torqueloop starts")
}

/// Runs `cmd`, requires success (else panics with its stderr) and parses its stdout as JSON.
pub fn run_json(cmd: &mut Command) -> serde_json::Value {
    let out = run(cmd);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    json(&out)
}

/// A JSON file a run left.
pub fn read_json_file(path: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

/// `--config configs/<preset> --set ipc.instance=<instance>` plus `--set` of each extra
/// override: the arguments every hand-started process of a test shares.
pub fn process_args(preset: &str, instance: &str, overrides: &[&str]) -> Vec<String> {
    let mut args = vec![
        "--config".to_string(),
        config(preset).display().to_string(),
        "--set".into(),
        format!("ipc.instance={instance}"),
    ];
    for o in overrides {
        args.push("--set".into());
        args.push((*o).to_owned());
    }
    args
}

/// Starts the workspace binary `name` with `args`, stdout discarded, stderr into `log`.
pub fn spawn_quiet(name: &str, args: &[String], log: &Path) -> Child {
    let f = std::fs::File::create(log).expect("log file");
    binary(name)
        .args(args)
        .stdout(Stdio::null())
        .stderr(f)
        .spawn()
        .expect("binary starts")
}

/// Waits for `child` to exit; kills it and panics if it has not within `limit`.
pub fn wait_with_timeout(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let until = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait().expect("child status") {
            return s;
        }
        if Instant::now() > until {
            let _ = child.kill();
            panic!("process did not stop within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A CSV file a run left (cycles.csv), as named columns.
pub struct Csv {
    header: Vec<String>,
    /// The rows, as text cells.
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    /// Reads `path`; panics if it cannot.
    pub fn read(path: &Path) -> Self {
        let text = std::fs::read_to_string(path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let mut lines = text.lines();
        let header = lines
            .next()
            .unwrap_or_default()
            .split(',')
            .map(String::from)
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(String::from).collect())
            .collect();
        Self { header, rows }
    }

    /// Column `name` of row `i`, parsed.
    pub fn get<T: std::str::FromStr>(&self, i: usize, name: &str) -> T {
        let col = self
            .header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}"));
        self.rows[i][col]
            .parse()
            .unwrap_or_else(|_| panic!("row {i}, column {name}: {:?}", self.rows[i][col]))
    }
}

/// Kills the torqueloop processes it was given when dropped, so that a failing test leaves no
/// process behind (children that already exited are skipped).
pub struct KillOnDrop(pub Vec<u32>);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        for &pid in &self.0 {
            let ours = std::fs::read(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).contains("torqueloop"));
            if ours {
                let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
            }
        }
    }
}

/// The live children of process `pid`, as (pid, executable name), found by scanning /proc for
/// their parent pid (`/proc/PID/task/*/children` is not on every kernel).
pub fn children_of(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in entries.flatten() {
        let Some(child) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{child}/stat")) else {
            continue;
        };
        // pid (comm) state ppid …: comm may hold spaces, so split after the last ')'.
        let mut rest = stat
            .rsplit_once(')')
            .map_or("", |(_, r)| r)
            .split_whitespace();
        let state = rest.next().unwrap_or("");
        let ppid = rest.next().and_then(|p| p.parse::<u32>().ok());
        if ppid != Some(pid) || state == "Z" {
            continue;
        }
        let cmdline = std::fs::read(format!("/proc/{child}/cmdline")).unwrap_or_default();
        let argv0 = cmdline.split(|&b| b == 0).next().unwrap_or_default();
        let name = String::from_utf8_lossy(argv0)
            .rsplit('/')
            .next()
            .unwrap_or_default()
            .to_string();
        out.push((child, name));
    }
    out
}

/// Waits until process `parent` has a live child named `name` and returns its pid; panics after
/// `limit`.
pub fn wait_for_child(parent: u32, name: &str, limit: Duration) -> u32 {
    let until = Instant::now() + limit;
    loop {
        if let Some((pid, _)) = children_of(parent).into_iter().find(|(_, n)| n == name) {
            return pid;
        }
        if Instant::now() > until {
            panic!("process {parent} had no child {name} within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Whether process `pid` is alive (exists and is not a zombie).
pub fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        s.rsplit_once(')')
            .and_then(|(_, r)| r.split_whitespace().next())
            .is_some_and(|state| state != "Z")
    })
}

/// Sends `signal` (a name for kill(1): `INT`, `TERM`, `KILL`) to every process of process group
/// `pgid`, as a terminal's Ctrl-C does to its foreground group.
pub fn signal_group(pgid: u32, signal: &str) {
    let status = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg("--")
        .arg(format!("-{pgid}"))
        .status()
        .expect("kill(1) starts");
    assert!(status.success(), "kill -{signal} -- -{pgid} failed");
}

/// The closed-loop figures of a report (or of `torqueloop sim`'s metrics) that a lockstep run
/// must reproduce bit for bit.
pub fn closed_loop_figures(j: &serde_json::Value) -> Vec<serde_json::Value> {
    [
        "rms_error",
        "max_abs_u",
        "max_abs_tau",
        "settle_time_s",
        "theta_hat_final",
        "cycles",
        "saturated_cycles",
    ]
    .iter()
    .map(|k| j[k].clone())
    .collect()
}

/// `torqueloop run --mode lockstep --json` of `configs/paper-<preset>.toml` on instance `inst`
/// with `extra` arguments; panics with its stderr unless it succeeds, returns its report.
pub fn lockstep_report(preset: &str, inst: &str, extra: &[&str]) -> serde_json::Value {
    let mut cmd = binary("torqueloop");
    cmd.args(["run", "--mode", "lockstep", "--json", "--quiet", "--config"])
        .arg(config(&format!("paper-{preset}.toml")))
        .args(["--set", &format!("ipc.instance={inst}")])
        .args(extra);
    let out = run(&mut cmd);
    assert!(
        out.status.success(),
        "{preset}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    json(&out)
}

/// The interpreter of the tests' Python environment: a virtual environment under the target
/// directory with the pinned independent readers of `tests/requirements.txt`, made by
/// `tests/python-env.sh`. Under `cargo nextest run` its setup script made it before any test
/// started and passed it as `TORQUELOOP_PYTHON`; under plain `cargo test` the first test to ask
/// makes it (the script locks, so parallel tests wait for one maker). Never the system Python's
/// packages.
pub fn python_interpreter() -> PathBuf {
    static PYTHON: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PYTHON
        .get_or_init(|| {
            if let Some(p) = std::env::var_os("TORQUELOOP_PYTHON").filter(|p| !p.is_empty()) {
                return PathBuf::from(p);
            }
            let script = workspace_root().join("tests/python-env.sh");
            let out = Command::new(&script)
                .env(
                    "CARGO_TARGET_DIR",
                    bin_dir().parent().expect("target directory"),
                )
                .stdin(Stdio::null())
                .output()
                .unwrap_or_else(|e| panic!("{} cannot be started: {e}", script.display()));
            assert!(
                out.status.success(),
                "making the tests' Python environment failed ({}):\n{}",
                script.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            let path = String::from_utf8_lossy(&out.stdout);
            PathBuf::from(
                path.lines()
                    .last()
                    .expect("python-env.sh prints the interpreter"),
            )
        })
        .clone()
}

/// A command for the tests' Python (see [`python_interpreter`]).
pub fn python() -> Command {
    let mut c = Command::new(python_interpreter());
    c.env("PYTHONDONTWRITEBYTECODE", "1");
    c
}

/// Waits until the plant writing into `dir` has put at least `cycles` cycles on disk
/// (plant.json, rewritten after each flush of the rows, about once a second), so that a fault a
/// test injects comes mid-run however slowly the machine starts the processes. Panics after
/// 20 s.
pub fn wait_for_cycles_on_disk(dir: &Path, cycles: u64) {
    let plant_json = dir.join("plant.json");
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        let seen = std::fs::read_to_string(&plant_json)
            .ok()
            .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
            .and_then(|plant| plant["cycles"].as_u64())
            .unwrap_or(0);
        if seen >= cycles {
            return;
        }
        assert!(
            Instant::now() < until,
            "the plant put {seen} cycles in {} within 20 s",
            plant_json.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The URDF at `path` inside PyPI `example-robot-data`'s robots folder, in the tests' Python
/// environment.
pub fn example_robot_data(path: &str) -> PathBuf {
    let out = python()
        .args([
            "-c",
            "import sysconfig, os; print(os.path.join(sysconfig.get_paths()['purelib'], 'cmeel.prefix/share/example-robot-data/robots'))",
        ])
        .output()
        .expect("the tests' Python runs");
    let root = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    assert!(
        out.status.success() && root.is_dir(),
        "example-robot-data is not in the tests' Python environment ({}): run tests/python-env.sh\n{}",
        root.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    root.join(path)
}

/// Runs the Python program `script` with `args` in the tests' Python environment and returns
/// its stdout as JSON; panics with its stderr unless it succeeds. An interop test fails, never
/// skips, without its independent reader.
pub fn python_json(script: &str, args: &[&str]) -> serde_json::Value {
    let out = python()
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("the tests' Python starts");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python failed:\n{stderr}");
    json(&out)
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}
