//! The hard path's ports in one process: round trips between two threads, new-value detection,
//! single-writer authority, late sources, the event. Each test has its own iceoryx2 instance.

use std::time::{Duration, Instant};

use torqueloop_proto::{ipc, SensorSample, TorqueCommand, LAYOUT_VERSION};
use torqueloop_transport::{
    blackboard, CommandReader, CommandRx, CommandTx, CommandWriter, PortId, SensorOptions,
    SensorReader, SensorRx, SensorTx, SensorWriter, TransportError,
};

fn instance(test: &str) -> String {
    torqueloop_system_tests::clean_up_at_exit();
    // The pid last, after a letter: the clean-up at exit finds the instance by it.
    format!("tt{}x{}", test, std::process::id())
}

fn node(instance: &str, name: &str) -> iceoryx2::node::Node<ipc::Service> {
    ipc::node(instance, name).expect("node")
}

fn sample(seq: u64) -> SensorSample {
    SensorSample {
        layout_version: LAYOUT_VERSION,
        seq,
        publish_ns: 1_000 + seq,
        dof: 2,
        q: torqueloop_proto::padded(&[seq as f64, -(seq as f64)]),
        ..Default::default()
    }
}

fn command(source: u32, seq: u64) -> TorqueCommand {
    TorqueCommand {
        layout_version: LAYOUT_VERSION,
        source_id: source,
        seq,
        dof: 2,
        u: torqueloop_proto::padded(&[seq as f64 * 0.5, 1.0]),
        send_ns: 5_000 + seq,
        ..Default::default()
    }
}

/// Polls `f` until it yields or 5 s pass.
fn poll<T>(mut f: impl FnMut() -> Option<T>) -> T {
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < until, "nothing arrived within 5 s");
        std::thread::yield_now();
    }
}

/// The plant publishes 200 samples, each answered by the controller thread with the command
/// for its seq; the plant checks every answer (seq, u, source, port).
#[test]
fn samples_and_commands_round_trip() {
    const CYCLES: u64 = 200;
    const SOURCE: u32 = 3;
    let inst = instance("rt");
    let controller = std::thread::spawn({
        let inst = inst.clone();
        move || {
            let n = node(&inst, "ctl");
            let mut rx = SensorReader::open(&n, &inst, SensorOptions::default()).unwrap();
            let mut tx = CommandWriter::open(&n, &inst, SOURCE).unwrap();
            let until = Instant::now() + Duration::from_secs(5);
            while !rx.plant_present() {
                assert!(Instant::now() < until, "no plant");
                std::thread::sleep(Duration::from_millis(1));
            }
            let mut seen = 0;
            while seen < CYCLES {
                let s = poll(|| rx.receive());
                assert_eq!(s.q[0], s.seq as f64);
                assert!(tx.publish(&command(SOURCE, s.seq)));
                seen += 1;
            }
        }
    });
    let n = node(&inst, "plant");
    let mut tx = SensorWriter::open(&n, &inst, SensorOptions::default()).unwrap();
    let mut rx = CommandReader::new(&inst).unwrap();
    rx.watch(SOURCE).unwrap();
    let until = Instant::now() + Duration::from_secs(5);
    while rx.writers() < 1 || tx.readers() < 1 {
        assert!(Instant::now() < until, "no controller");
        std::thread::sleep(Duration::from_millis(1));
    }
    for seq in 0..CYCLES {
        assert!(tx.publish(&sample(seq)));
        let (cmd, port) = poll(|| {
            let mut got = None;
            rx.drain(|c, p| got = Some((*c, p)));
            got
        });
        assert_eq!(cmd, command(SOURCE, seq));
        assert_eq!(port, PortId::board(SOURCE));
    }
    controller.join().unwrap();
}

#[test]
fn a_value_is_handed_out_once_and_a_new_seq_is_new() {
    let inst = instance("seq");
    let n = node(&inst, "both");
    let mut rx = SensorReader::open(&n, &inst, SensorOptions::default()).unwrap();
    let mut tx = SensorWriter::open(&n, &inst, SensorOptions::default()).unwrap();
    assert_eq!(rx.receive(), None, "nothing published yet");
    tx.publish(&sample(0));
    assert_eq!(rx.receive(), Some(sample(0)));
    assert_eq!(rx.receive(), None, "seq 0 again");
    // The lockstep plant resends a sample: a reader that has it does not get it twice.
    tx.publish(&sample(0));
    assert_eq!(rx.receive(), None, "resent seq 0");
    tx.publish(&sample(1));
    tx.publish(&sample(2));
    assert_eq!(rx.receive(), Some(sample(2)), "the newest wins");
    assert_eq!(rx.receive(), None);
    // A restarted plant starts at seq 0 again, with another publish stamp: new.
    let restarted = SensorSample {
        publish_ns: 99_999,
        ..sample(2)
    };
    tx.publish(&restarted);
    assert_eq!(rx.receive(), Some(restarted));
}

#[test]
fn a_second_writer_of_a_command_board_is_refused_while_the_first_lives() {
    let inst = instance("auth");
    let first_node = node(&inst, "ctl-a");
    let second_node = node(&inst, "ctl-b");
    let first = CommandWriter::open(&first_node, &inst, 5).unwrap();
    match CommandWriter::open(&second_node, &inst, 5) {
        Err(TransportError::WriterTaken { service, holders }) => {
            assert_eq!(service, format!("torqueloop/{inst}/command/5"));
            assert!(holders.contains("ctl-a"), "{holders}");
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a second writer was admitted"),
    }
    // Another source has its own board.
    let other = CommandWriter::open(&second_node, &inst, 6).unwrap();
    drop(first);
    let again = CommandWriter::open(&second_node, &inst, 5);
    assert!(again.is_ok(), "the slot is free once its writer left");
    drop(other);
}

#[test]
fn a_second_plant_is_refused() {
    let inst = instance("plant2");
    let a = node(&inst, "plant-a");
    let b = node(&inst, "plant-b");
    let _first = SensorWriter::open(&a, &inst, SensorOptions::default()).unwrap();
    match SensorWriter::open(&b, &inst, SensorOptions::default()) {
        Err(TransportError::WriterTaken { holders, .. }) => {
            assert!(holders.contains("plant-a"), "{holders}")
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a second plant was admitted"),
    }
}

#[test]
fn a_watched_source_that_appears_later_is_heard_and_its_old_value_is_not() {
    let inst = instance("late");
    let plant = node(&inst, "plant");
    let _ = plant;
    // A controller of source 9 wrote once and left before the plant came: its value stays.
    {
        let n = node(&inst, "old-ctl");
        let mut tx = CommandWriter::open(&n, &inst, 9).unwrap();
        tx.publish(&command(9, 41));
        // The board must outlive the writer for the test to mean anything: a reader holds it.
        let mut rx = CommandReader::new(&inst).unwrap();
        rx.watch(9).unwrap();
        let mut plant_rx = CommandReader::new(&inst).unwrap();
        plant_rx.watch(9).unwrap();
        drop(tx);
        drop(rx);
        assert_eq!(plant_rx.writers(), 0);
        assert_eq!(
            plant_rx.drain(|_, _| {}),
            0,
            "the value before watching is seen"
        );
        // A new controller of source 9 appears.
        let n2 = node(&inst, "new-ctl");
        let mut tx = CommandWriter::open(&n2, &inst, 9).unwrap();
        assert_eq!(plant_rx.writers(), 1);
        assert!(plant_rx.writer_present(9));
        tx.publish(&command(9, 42));
        let mut got = Vec::new();
        plant_rx.drain(|c, p| got.push((*c, p)));
        assert_eq!(got, vec![(command(9, 42), PortId::board(9))]);
        assert_eq!(plant_rx.drain(|_, _| {}), 0);
        // A source watched before any controller created its board.
        plant_rx.watch(11).unwrap();
        assert!(plant_rx.watches(11) && !plant_rx.writer_present(11));
        assert_eq!(blackboard::command_sources(&inst), vec![9, 11]);
        let mut tx11 = CommandWriter::open(&n2, &inst, 11).unwrap();
        // An impostor: the holder of board 11 claims source 9. The port says board 11.
        tx11.publish(&command(9, 43));
        tx.publish(&command(9, 43));
        let mut got = Vec::new();
        plant_rx.drain(|c, p| got.push((c.source_id, p.source())));
        got.sort();
        assert_eq!(got, vec![(9, 9), (9, 11)]);
        plant_rx.unwatch(11);
        assert!(!plant_rx.watches(11));
        tx11.publish(&command(11, 44));
        assert_eq!(
            plant_rx.drain(|_, _| {}),
            0,
            "an unwatched source is not heard"
        );
    }
}

#[test]
fn watching_more_sources_than_slots_is_refused() {
    let inst = instance("slots");
    let mut rx = CommandReader::new(&inst).unwrap();
    for s in 0..torqueloop_transport::MAX_WATCHED as u32 {
        rx.watch(s).unwrap();
    }
    rx.watch(0).unwrap();
    assert!(matches!(
        rx.watch(100),
        Err(TransportError::TooManySources { source_id: 100, .. })
    ));
    rx.unwatch(2);
    rx.watch(100).unwrap();
}

#[test]
fn the_event_wakes_a_waiting_reader() {
    let inst = instance("event");
    let ev = SensorOptions { event: true };
    let n = node(&inst, "both");
    let mut rx = SensorReader::open(&n, &inst, ev).unwrap();
    let mut tx = SensorWriter::open(&n, &inst, ev).unwrap();
    assert!(!rx.wait_event(Duration::from_millis(1)), "nothing yet");
    tx.publish(&sample(0));
    assert!(rx.wait_event(Duration::from_millis(100)));
    assert_eq!(rx.receive(), Some(sample(0)));
    // Without the event, waiting returns at once.
    let plain = SensorReader::open(&n, &inst, SensorOptions::default()).unwrap();
    assert!(!plain.wait_event(Duration::from_secs(5)));
}
