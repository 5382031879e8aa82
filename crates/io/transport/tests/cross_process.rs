//! The hard path's boards between two processes: this test binary re-runs itself as the
//! controller (`TL_TRANSPORT_CHILD=<instance>`), the parent is the plant. While the child
//! lives, the parent cannot take the child's command board (one writer per board).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use torqueloop_proto::{ipc, SensorSample, TorqueCommand, LAYOUT_VERSION};
use torqueloop_transport::{
    CommandReader, CommandRx, CommandTx, CommandWriter, PortId, SensorOptions, SensorReader,
    SensorRx, SensorTx, SensorWriter, TransportError,
};

const CYCLES: u64 = 100;
const SOURCE: u32 = 4;
const CHILD: &str = "TL_TRANSPORT_CHILD";

/// The controller: answers CYCLES samples, then exits.
fn child(instance: &str) {
    let n = ipc::node(instance, "child-controller").unwrap();
    let mut rx = SensorReader::open(&n, instance, SensorOptions::default()).unwrap();
    let mut tx = CommandWriter::open(&n, instance, SOURCE).unwrap();
    let until = Instant::now() + Duration::from_secs(10);
    let mut answered = 0;
    while answered < CYCLES {
        assert!(Instant::now() < until, "child: timed out");
        if let Some(s) = rx.receive() {
            tx.publish(&TorqueCommand {
                layout_version: LAYOUT_VERSION,
                source_id: SOURCE,
                seq: s.seq,
                dof: s.dof,
                u: torqueloop_proto::padded(&[s.q[0] * 2.0, 0.0]),
                send_ns: torqueloop_rt::monotonic_ns(),
                ..Default::default()
            });
            answered += 1;
        }
        std::thread::yield_now();
    }
    // Let the plant read the last command before the board's writer leaves.
    std::thread::sleep(Duration::from_millis(200));
}

#[test]
fn blackboard_round_trip_between_processes() {
    if let Ok(instance) = std::env::var(CHILD) {
        child(&instance);
        return;
    }
    torqueloop_system_tests::clean_up_at_exit();
    let instance = format!("ttxp{}", std::process::id());
    let n = ipc::node(&instance, "plant").unwrap();
    let mut tx = SensorWriter::open(&n, &instance, SensorOptions::default()).unwrap();
    let mut rx = CommandReader::new(&instance).unwrap();
    rx.watch(SOURCE).unwrap();
    let mut kid = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "blackboard_round_trip_between_processes",
            "--nocapture",
        ])
        .env(CHILD, &instance)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let until = Instant::now() + Duration::from_secs(10);
    while rx.writers() < 1 || tx.readers() < 1 {
        assert!(
            Instant::now() < until,
            "the child controller did not connect"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    match CommandWriter::open(&n, &instance, SOURCE) {
        Err(TransportError::WriterTaken { holders, .. }) => {
            assert!(
                holders.contains(&format!("child-controller (pid {})", kid.id())),
                "{holders}"
            )
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("took the board of a live controller"),
    }
    for seq in 0..CYCLES {
        tx.publish(&SensorSample {
            layout_version: LAYOUT_VERSION,
            seq,
            publish_ns: torqueloop_rt::monotonic_ns(),
            dof: 2,
            q: torqueloop_proto::padded(&[seq as f64, 0.0]),
            ..Default::default()
        });
        let mut got = None;
        while got.is_none() {
            assert!(Instant::now() < until, "no answer to seq {seq}");
            rx.drain(|c, p| got = Some((*c, p)));
        }
        let (c, p) = got.unwrap();
        assert_eq!(
            (c.seq, c.u[0], p),
            (seq, seq as f64 * 2.0, PortId::board(SOURCE))
        );
    }
    assert!(kid.wait().unwrap().success(), "the child failed");
    // Its writer is gone: the board may be written by a new controller of that source.
    assert_eq!(rx.writers(), 0);
    assert!(CommandWriter::open(&n, &instance, SOURCE).is_ok());
}
