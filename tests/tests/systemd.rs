//! systemd, as RT hosts run services: `torqueloop run` under `Type=notify` says READY=1 once the
//! loop ticks, pets the watchdog only while it does, and says STOPPING=1 at the end — checked
//! on a notify socket of the test's own — and the shipped unit's command line runs.

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use torqueloop_system_tests::{binary, config, instance, temp_dir, wait_for_child, workspace_root};

/// A notify socket like systemd's: every datagram received, with when it came.
struct NotifySocket {
    path: PathBuf,
    got: mpsc::Receiver<(Instant, String)>,
}

impl NotifySocket {
    fn bind(tag: &str) -> Self {
        let path = temp_dir(tag).join("notify.sock");
        let socket = UnixDatagram::bind(&path).unwrap();
        let (tx, got) = mpsc::channel();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = socket.recv(&mut buf) {
                let text = String::from_utf8_lossy(&buf[..n]).into_owned();
                if tx.send((Instant::now(), text)).is_err() {
                    return;
                }
            }
        });
        Self { path, got }
    }

    /// Waits up to `limit` for a datagram holding `what`; returns every datagram until then.
    fn until(&self, what: &str, limit: Duration) -> Vec<(Instant, String)> {
        let end = Instant::now() + limit;
        let mut seen = Vec::new();
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.got.recv_timeout(left) {
                Ok(m) => {
                    let done = m.1.lines().any(|l| l == what);
                    seen.push(m);
                    if done {
                        return seen;
                    }
                }
                Err(_) => break,
            }
        }
        panic!("no {what} within {limit:?}; got {seen:?}");
    }
}

fn has(m: &(Instant, String), line: &str) -> bool {
    m.1.lines().any(|l| l == line)
}

#[test]
fn the_launcher_says_ready_when_the_loop_ticks_and_pets_the_watchdog_only_while_it_does() {
    let socket = NotifySocket::bind("sd-notify");
    let inst = instance("sd");
    let mut launcher = binary("torqueloop")
        .args(["run", "--duration", "7", "--quiet", "--config"])
        .arg(config("paper-spd.toml"))
        .args(["--set", &format!("ipc.instance={inst}")])
        .env("NOTIFY_SOCKET", &socket.path)
        .env("WATCHDOG_USEC", "400000")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let plant = wait_for_child(launcher.id(), "torqueloop-plant", Duration::from_secs(20));
    let before_ready = socket.until("READY=1", Duration::from_secs(30));
    let ready = before_ready.last().unwrap();
    assert!(
        ready.1.contains("STATUS=loop running") && ready.1.contains("seq"),
        "{ready:?}"
    );
    assert!(
        !before_ready.iter().any(|m| has(m, "WATCHDOG=1")),
        "pets before the loop ticked: {before_ready:?}"
    );
    // The loop ticks: pets come, twice per half WatchdogSec.
    std::thread::sleep(Duration::from_millis(1500));
    // The loop stalls (the plant is stopped): the pets stop, so systemd would restart it.
    let signal = |sig: &str| {
        let ok = Command::new("kill")
            .args([sig, &plant.to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
    };
    signal("-STOP");
    let stalled = Instant::now();
    std::thread::sleep(Duration::from_millis(1500));
    let resumed = Instant::now();
    signal("-CONT");
    let rest = socket.until("STOPPING=1", Duration::from_secs(30));
    let _ = launcher.wait();
    let pets: Vec<Instant> = rest
        .iter()
        .filter(|m| has(m, "WATCHDOG=1"))
        .map(|m| m.0)
        .collect();
    let ticking = pets.iter().filter(|&&t| t < stalled).count();
    assert!(ticking >= 5, "{ticking} pets in 1.5 s of a ticking loop");
    // The launcher stops petting within half of WatchdogSec (200 ms) after the last record.
    let while_stalled: Vec<Duration> = pets
        .iter()
        .filter(|&&t| t > stalled + Duration::from_millis(300) && t < resumed)
        .map(|&t| t - stalled)
        .collect();
    assert!(
        while_stalled.is_empty(),
        "pets while the loop was stalled, at {while_stalled:?} after it stopped"
    );
    let after = pets.iter().filter(|&&t| t > resumed).count();
    assert!(
        after >= 3,
        "the pets did not come back once the loop ticked again"
    );
    assert!(has(rest.last().unwrap(), "STOPPING=1"));
}

#[test]
fn the_shipped_unit_is_a_notify_service_with_a_watchdog_and_its_command_line_runs() {
    let unit = std::fs::read_to_string(workspace_root().join("deploy/systemd/torqueloop.service"))
        .unwrap();
    let value = |key: &str| {
        unit.lines()
            .find_map(|l| l.strip_prefix(&format!("{key}=")))
            .unwrap_or_else(|| panic!("the unit has no {key}="))
            .to_owned()
    };
    assert_eq!(value("Type"), "notify");
    assert_eq!(value("NotifyAccess"), "main");
    assert_eq!(value("RemoveIPC"), "no");
    assert_eq!(value("LimitMEMLOCK"), "infinity");
    assert_eq!(value("LimitRTPRIO"), "99");
    assert!(value("WatchdogSec").ends_with('s'));
    assert!(!value("CPUAffinity").is_empty());
    // Its ExecStart, on this machine: the test's binary, config and directory, a short run
    // (without --rt, which would pin two spinning FIFO threads on a 2-core test machine).
    let exec = value("ExecStart");
    let mut words = exec.split_whitespace();
    assert_eq!(words.next(), Some("/usr/local/bin/torqueloop"));
    let out = temp_dir("sd-unit").join("run");
    let mut args: Vec<String> = Vec::new();
    let mut words = words.peekable();
    while let Some(w) = words.next() {
        match w {
            "--rt" => {}
            "--duration" => {
                words.next();
                args.extend(["--duration".into(), "1".into()]);
            }
            "/etc/torqueloop/config.toml" => {
                args.push(config("paper-spd.toml").display().to_string())
            }
            "/var/lib/torqueloop/run" => args.push(out.display().to_string()),
            w => args.push(w.to_owned()),
        }
    }
    let socket = NotifySocket::bind("sd-unit-socket");
    let inst = instance("sdunit");
    let status = binary("torqueloop")
        .args(&args)
        .args(["--set", &format!("ipc.instance={inst}")])
        .env("NOTIFY_SOCKET", &socket.path)
        .env("WATCHDOG_USEC", "2000000")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success(), "{args:?}");
    let said = socket.until("STOPPING=1", Duration::from_secs(5));
    assert!(said.iter().any(|m| has(m, "READY=1")), "{said:?}");
    assert!(out.join("report.json").is_file());

    // Its ExecStartPre keeps the run a restart replaces as run.previous, dropping the older.
    let pre = value("ExecStartPre");
    let state = out.parent().unwrap();
    let script = pre
        .strip_prefix("/bin/sh -c '")
        .and_then(|s| s.strip_suffix('\''))
        .expect("ExecStartPre=/bin/sh -c '…'")
        .replace("/var/lib/torqueloop", &state.display().to_string());
    std::fs::create_dir_all(state.join("run.previous")).unwrap();
    std::fs::write(state.join("run.previous/old"), "older run").unwrap();
    let ran = Command::new("/bin/sh")
        .args(["-c", &script])
        .status()
        .unwrap();
    assert!(ran.success(), "{script}");
    assert!(!out.exists(), "the run was not moved aside");
    assert!(state.join("run.previous/report.json").is_file());
    assert!(!state.join("run.previous/old").exists());
}
