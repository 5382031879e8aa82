//! Heap requests per hard-path call after warm-up, with the counting allocator (the system
//! allocator, every request counted): none at all. Underneath, iceoryx2 0.10's publish-subscribe
//! allocates per loan (its `Rc`, upstream issue #101), `send_copy` included, which is one
//! reason it is not a transport of the loop; the fan-out publishes on helper threads.
//! Run with `--nocapture` to see the table.

use iceoryx2::port::update_connections::UpdateConnections;
use torqueloop_proto::{ipc, CycleRecord, SensorSample, TorqueCommand, LAYOUT_VERSION};
use torqueloop_rt::{AllocationCounts, CountingAllocator};
use torqueloop_transport::{
    CommandReader, CommandRx, CommandTx, CommandWriter, SensorOptions, SensorReader, SensorRx,
    SensorTx, SensorWriter,
};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const WARM: u64 = 200;
const COUNTED: u64 = 1000;

/// Requests per call of (sensor publish, sensor receive, command publish, command drain).
fn per_call(event: bool) -> [f64; 4] {
    torqueloop_system_tests::clean_up_at_exit();
    // The pid last, after a letter: the clean-up at exit finds the instance by it.
    let inst = format!("tae{}x{}", event as u8, std::process::id());
    let n = ipc::node(&inst, "both").unwrap();
    let opts = SensorOptions { event };
    let mut srx = SensorReader::open(&n, &inst, opts).unwrap();
    let mut stx = SensorWriter::open(&n, &inst, opts).unwrap();
    let mut ctx = CommandWriter::open(&n, &inst, 1).unwrap();
    let mut crx = CommandReader::new(&inst).unwrap();
    crx.watch(1).unwrap();
    let mut totals = [0u64; 4];
    for seq in 0..WARM + COUNTED {
        let counted = seq >= WARM;
        let mut step = |i: usize, f: &mut dyn FnMut()| {
            let mark = AllocationCounts::now();
            f();
            if counted {
                totals[i] += mark.elapsed().requests;
            }
        };
        let s = SensorSample {
            layout_version: LAYOUT_VERSION,
            seq,
            publish_ns: seq + 1,
            ..Default::default()
        };
        step(0, &mut || assert!(stx.publish(&s)));
        let mut got = None;
        step(1, &mut || got = srx.receive());
        let got = got.expect("sample");
        let c = TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id: 1,
            seq: got.seq,
            send_ns: seq + 1,
            ..Default::default()
        };
        step(2, &mut || assert!(ctx.publish(&c)));
        let mut heard = 0;
        step(3, &mut || heard = crx.drain(|_, _| {}));
        assert_eq!(heard, 1);
    }
    totals.map(|x| x as f64 / COUNTED as f64)
}

#[test]
fn blackboard_calls_do_not_allocate() {
    for event in [false, true] {
        let a = per_call(event);
        println!("blackboard event={event}: per call (sensor publish, receive, command publish, drain) = {a:?}");
        // The sample-ready notify does not allocate either.
        assert_eq!(a, [0.0; 4], "event={event}");
    }
}

/// The raw iceoryx2 calls underneath: `send_copy` loans, so it allocates like `loan_uninit`;
/// the blackboard's `update_with_copy` and `get` do not; nor does a notify.
#[test]
fn raw_iceoryx2_calls() {
    torqueloop_system_tests::clean_up_at_exit();
    let inst = format!("taraw{}", std::process::id());
    let n = ipc::node(&inst, "raw").unwrap();
    // A publish-subscribe service as the fan-out's (the cycle records).
    let cmd = ipc::cycle(&n, &inst).unwrap();
    let publisher = cmd.publisher_builder().create().unwrap();
    let sub = cmd.subscriber_builder().create().unwrap();
    let _ = publisher.update_connections();
    let mut send_copy = 0;
    let mut loan = 0;
    for i in 0..WARM + COUNTED {
        let mark = AllocationCounts::now();
        publisher.send_copy(CycleRecord::default()).unwrap();
        let d1 = mark.elapsed().requests;
        let mark = AllocationCounts::now();
        let l = publisher.loan_uninit().unwrap();
        let d2 = mark.elapsed().requests;
        l.write_payload(CycleRecord::default()).send().unwrap();
        while let Ok(Some(_)) = sub.receive() {}
        if i >= WARM {
            send_copy += d1;
            loan += d2;
        }
    }
    println!(
        "pubsub: send_copy {} / loan_uninit {} requests per call",
        send_copy as f64 / COUNTED as f64,
        loan as f64 / COUNTED as f64
    );
    assert!(send_copy >= COUNTED, "send_copy allocates too (it loans)");
    assert!(loan >= COUNTED);

    let board = torqueloop_transport::blackboard::open_or_create::<TorqueCommand>(
        &n,
        &format!("torqueloop/{inst}/raw-board"),
        4,
    )
    .unwrap();
    let writer = board.writer_builder().create().unwrap();
    let reader = board.reader_builder().create().unwrap();
    let w = writer.entry::<TorqueCommand>(&0).unwrap();
    let r = reader.entry::<TorqueCommand>(&0).unwrap();
    let ev = ipc::sample_event(&n, &inst).unwrap();
    let notifier = ev.notifier_builder().create().unwrap();
    let listener = ev.listener_builder().create().unwrap();
    let (mut update, mut get, mut notify) = (0, 0, 0);
    for i in 0..WARM + COUNTED {
        let c = TorqueCommand {
            seq: i,
            ..Default::default()
        };
        let mark = AllocationCounts::now();
        w.update_with_copy(c);
        let d1 = mark.elapsed().requests;
        let mark = AllocationCounts::now();
        let v = r.get();
        let up = r.is_up_to_date(&v);
        let d2 = mark.elapsed().requests;
        assert!(up && v.seq == i);
        let mark = AllocationCounts::now();
        notifier.notify().unwrap();
        let d3 = mark.elapsed().requests;
        let _ = listener.try_wait(|_| {});
        if i >= WARM {
            (update, get, notify) = (update + d1, get + d2, notify + d3);
        }
    }
    println!("blackboard: update_with_copy {update}, get + is_up_to_date {get}; event notify {notify} requests in {COUNTED} calls");
    assert_eq!((update, get), (0, 0));
}
