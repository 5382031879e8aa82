//! Both transports in one process: round trips between two threads, new-value detection,
//! single-writer authority, late sources, the event. Each test has its own iceoryx2 instance.

use std::time::{Duration, Instant};

use torqueloop_proto::{ipc, SensorSample, TorqueCommand, LAYOUT_VERSION};
use torqueloop_transport::{
    blackboard, CommandReader, CommandRx, CommandTx, CommandWriter, PortId, SensorOptions,
    SensorReader, SensorRx, SensorTx, SensorWriter, Transport, TransportError,
};

const BOTH: [Transport; 2] = [Transport::Blackboard, Transport::PubSub];

fn instance(test: &str, t: Transport) -> String {
    torqueloop_system_tests::clean_up_at_exit();
    format!("tt{}{}{}", test, t.as_str(), std::process::id())
}

fn node(instance: &str, name: &str) -> iceoryx2::node::Node<ipc::Service> {
    ipc::node(instance, name).expect("node")
}

fn sample(seq: u64) -> SensorSample {
    SensorSample {
        layout_version: LAYOUT_VERSION,
        seq,
        publish_ns: 1_000 + seq,
        q: [seq as f64, -(seq as f64)],
        ..Default::default()
    }
}

fn command(source: u32, seq: u64) -> TorqueCommand {
    TorqueCommand {
        layout_version: LAYOUT_VERSION,
        source_id: source,
        seq,
        u: [seq as f64 * 0.5, 1.0],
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
fn round_trip(t: Transport) {
    const CYCLES: u64 = 200;
    const SOURCE: u32 = 3;
    let inst = instance("rt", t);
    let controller = std::thread::spawn({
        let inst = inst.clone();
        move || {
            let n = node(&inst, "ctl");
            let mut rx = SensorReader::open(t, &n, &inst, SensorOptions::default()).unwrap();
            let mut tx = CommandWriter::open(t, &n, &inst, SOURCE).unwrap();
            let until = Instant::now() + Duration::from_secs(5);
            while !rx.plant_present() {
                assert!(Instant::now() < until, "no plant");
                std::thread::sleep(Duration::from_millis(1));
            }
            rx.connect();
            tx.connect();
            let mut seen = 0;
            while seen < CYCLES {
                tx.prepare();
                let s = poll(|| rx.receive());
                assert_eq!(s.q[0], s.seq as f64);
                assert!(tx.publish(&command(SOURCE, s.seq)));
                seen += 1;
            }
        }
    });
    let n = node(&inst, "plant");
    let mut tx = SensorWriter::open(t, &n, &inst, SensorOptions::default()).unwrap();
    let mut rx = CommandReader::open(t, &n, &inst).unwrap();
    rx.watch(SOURCE).unwrap();
    let until = Instant::now() + Duration::from_secs(5);
    while rx.writers() < 1 || tx.readers() < 1 {
        assert!(Instant::now() < until, "no controller");
        std::thread::sleep(Duration::from_millis(1));
    }
    tx.connect();
    rx.connect();
    for seq in 0..CYCLES {
        tx.prepare();
        assert!(tx.publish(&sample(seq)));
        let (cmd, port) = poll(|| {
            let mut got = None;
            rx.drain(|c, p| got = Some((*c, p)));
            got
        });
        assert_eq!(cmd, command(SOURCE, seq), "{t}");
        match t {
            Transport::Blackboard => assert_eq!(port, PortId::board(SOURCE)),
            Transport::PubSub => assert_eq!(port.board_source(), None),
        }
    }
    controller.join().unwrap();
}

#[test]
fn samples_and_commands_round_trip_over_blackboard() {
    round_trip(Transport::Blackboard);
}

#[test]
fn samples_and_commands_round_trip_over_pubsub() {
    round_trip(Transport::PubSub);
}

#[test]
fn a_value_is_handed_out_once_and_a_new_seq_is_new() {
    for t in BOTH {
        let inst = instance("seq", t);
        let n = node(&inst, "both");
        let mut rx = SensorReader::open(t, &n, &inst, SensorOptions::default()).unwrap();
        let mut tx = SensorWriter::open(t, &n, &inst, SensorOptions::default()).unwrap();
        rx.connect();
        tx.connect();
        assert_eq!(rx.receive(), None, "{t}: nothing published yet");
        tx.publish(&sample(0));
        assert_eq!(rx.receive(), Some(sample(0)), "{t}");
        assert_eq!(rx.receive(), None, "{t}: seq 0 again");
        // The lockstep plant resends a sample: a reader that has it does not get it twice.
        tx.publish(&sample(0));
        assert_eq!(rx.receive(), None, "{t}: resent seq 0");
        tx.publish(&sample(1));
        tx.publish(&sample(2));
        assert_eq!(rx.receive(), Some(sample(2)), "{t}: the newest wins");
        assert_eq!(rx.receive(), None, "{t}");
        // A restarted plant starts at seq 0 again, with another publish stamp: new.
        let restarted = SensorSample {
            publish_ns: 99_999,
            ..sample(2)
        };
        tx.publish(&restarted);
        assert_eq!(rx.receive(), Some(restarted), "{t}");
    }
}

#[test]
fn a_second_writer_of_a_command_board_is_refused_while_the_first_lives() {
    let inst = instance("auth", Transport::Blackboard);
    let first_node = node(&inst, "ctl-a");
    let second_node = node(&inst, "ctl-b");
    let first = blackboard::CommandTx::open(&first_node, &inst, 5).unwrap();
    match blackboard::CommandTx::open(&second_node, &inst, 5) {
        Err(TransportError::WriterTaken { service, holders }) => {
            assert_eq!(service, format!("torqueloop/{inst}/command/5"));
            assert!(holders.contains("ctl-a"), "{holders}");
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a second writer was admitted"),
    }
    // Another source has its own board.
    let other = blackboard::CommandTx::open(&second_node, &inst, 6).unwrap();
    drop(first);
    let again = blackboard::CommandTx::open(&second_node, &inst, 5);
    assert!(again.is_ok(), "the slot is free once its writer left");
    drop(other);
}

#[test]
fn a_second_plant_is_refused_on_both_transports() {
    for t in BOTH {
        let inst = instance("plant2", t);
        let a = node(&inst, "plant-a");
        let b = node(&inst, "plant-b");
        let _first = SensorWriter::open(t, &a, &inst, SensorOptions::default()).unwrap();
        match SensorWriter::open(t, &b, &inst, SensorOptions::default()) {
            Err(TransportError::WriterTaken { holders, .. }) => {
                assert!(holders.contains("plant-a"), "{t}: {holders}")
            }
            Err(e) => panic!("{t}: wrong error: {e}"),
            Ok(_) => panic!("{t}: a second plant was admitted"),
        }
    }
}

#[test]
fn a_watched_source_that_appears_later_is_heard_and_its_old_value_is_not() {
    let inst = instance("late", Transport::Blackboard);
    let plant = node(&inst, "plant");
    let _ = plant;
    // A controller of source 9 wrote once and left before the plant came: its value stays.
    {
        let n = node(&inst, "old-ctl");
        let mut tx = blackboard::CommandTx::open(&n, &inst, 9).unwrap();
        tx.publish(&command(9, 41));
        // The board must outlive the writer for the test to mean anything: a reader holds it.
        let mut rx = CommandReader::open(Transport::Blackboard, &n, &inst).unwrap();
        rx.watch(9).unwrap();
        let mut plant_rx = blackboard::CommandRx::new(&inst).unwrap();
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
        let mut tx = blackboard::CommandTx::open(&n2, &inst, 9).unwrap();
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
        let mut tx11 = blackboard::CommandTx::open(&n2, &inst, 11).unwrap();
        // An impostor: the holder of board 11 claims source 9. The port says board 11.
        tx11.publish(&command(9, 43));
        tx.publish(&command(9, 43));
        let mut got = Vec::new();
        plant_rx.drain(|c, p| got.push((c.source_id, p.board_source())));
        got.sort();
        assert_eq!(got, vec![(9, Some(9)), (9, Some(11))]);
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
    let inst = instance("slots", Transport::Blackboard);
    let mut rx = blackboard::CommandRx::new(&inst).unwrap();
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
fn the_event_wakes_a_waiting_reader_on_both_transports() {
    for t in BOTH {
        let inst = instance("event", t);
        let ev = SensorOptions { event: true };
        let n = node(&inst, "both");
        let mut rx = SensorReader::open(t, &n, &inst, ev).unwrap();
        let mut tx = SensorWriter::open(t, &n, &inst, ev).unwrap();
        rx.connect();
        tx.connect();
        assert!(!rx.wait_event(Duration::from_millis(1)), "{t}: nothing yet");
        tx.publish(&sample(0));
        assert!(rx.wait_event(Duration::from_millis(100)), "{t}");
        assert_eq!(rx.receive(), Some(sample(0)));
        // Without the event, waiting returns at once.
        let plain = SensorReader::open(t, &n, &inst, SensorOptions::default()).unwrap();
        assert!(!plain.wait_event(Duration::from_secs(5)));
    }
}

#[test]
fn transport_spellings() {
    assert_eq!("blackboard".parse::<Transport>(), Ok(Transport::Blackboard));
    assert_eq!("pubsub".parse::<Transport>(), Ok(Transport::PubSub));
    assert_eq!(Transport::default(), Transport::Blackboard);
    let e = "zenoh".parse::<Transport>().unwrap_err();
    assert!(e.to_string().contains("\"blackboard\" or \"pubsub\""));
}
