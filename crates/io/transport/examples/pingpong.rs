//! Hot and paced ping-pong over the hard path's boards, in one process, two threads: the
//! "plant" thread publishes sample k (at an absolute tick when paced) and spins for command k;
//! the "controller" thread spins for the sample and answers at once. Prints round-trip
//! quantiles per rate, in one run (loopbench's ladder puts them beside raw shared memory and
//! bare iceoryx2 publish-subscribe).
//!
//! `cargo run --release -p torqueloop-transport --example pingpong -- [cycles] [rate_hz ...]`
//! (defaults: 2000 cycles, rates 0 (hot) and 400). Threads are not pinned: on a loaded 2-core
//! machine the numbers are noisy; loopbench's ladder is the reference harness.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use torqueloop_proto::{ipc, SensorSample, TorqueCommand, LAYOUT_VERSION};
use torqueloop_rt::{monotonic_ns, sleep_until_ns};
use torqueloop_transport::{
    CommandReader, CommandRx, CommandTx, CommandWriter, SensorOptions, SensorReader, SensorRx,
    SensorTx, SensorWriter,
};

fn run(cycles: u64, rate_hz: u64) -> Vec<u64> {
    let inst = format!("pp{}x{}", rate_hz, std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let responder = std::thread::spawn({
        let (inst, stop) = (inst.clone(), stop.clone());
        move || {
            let n = ipc::node(&inst, "ctl").unwrap();
            let mut rx = SensorReader::open(&n, &inst, SensorOptions::default()).unwrap();
            let mut tx = CommandWriter::open(&n, &inst, 1).unwrap();
            while !rx.plant_present() {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            while !stop.load(Ordering::Relaxed) {
                if let Some(s) = rx.receive() {
                    let c = TorqueCommand {
                        layout_version: LAYOUT_VERSION,
                        source_id: 1,
                        seq: s.seq,
                        send_ns: monotonic_ns(),
                        ..Default::default()
                    };
                    tx.publish(&c);
                }
                std::hint::spin_loop();
            }
        }
    });
    let n = ipc::node(&inst, "plant").unwrap();
    let mut tx = SensorWriter::open(&n, &inst, SensorOptions::default()).unwrap();
    let mut rx = CommandReader::new(&inst).unwrap();
    rx.watch(1).unwrap();
    while rx.writers() < 1 || tx.readers() < 1 {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    std::thread::sleep(std::time::Duration::from_millis(20));
    // 0 Hz: hot, no pacing.
    let period = 1_000_000_000u64.checked_div(rate_hz).unwrap_or(0);
    let mut tick = monotonic_ns() + period.max(1_000_000);
    let mut rtt = Vec::with_capacity(cycles as usize);
    for seq in 0..cycles + 100 {
        if period > 0 {
            sleep_until_ns(tick);
            tick += period;
        }
        let t0 = monotonic_ns();
        let s = SensorSample {
            layout_version: LAYOUT_VERSION,
            seq,
            publish_ns: t0,
            ..Default::default()
        };
        tx.publish(&s);
        let mut answered = false;
        let give_up = t0 + 100_000_000;
        while !answered && monotonic_ns() < give_up {
            rx.drain(|c, _| answered |= c.seq == seq);
        }
        if seq >= 100 && answered {
            rtt.push(monotonic_ns() - t0);
        }
    }
    stop.store(true, Ordering::Relaxed);
    responder.join().unwrap();
    rtt.sort_unstable();
    rtt
}

fn q(v: &[u64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1000.0
}

fn main() {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("numbers: cycles then rates in Hz"))
        .collect();
    let cycles = args.first().copied().unwrap_or(2000);
    let rates = if args.len() > 1 {
        args[1..].to_vec()
    } else {
        vec![0, 400]
    };
    println!("round trip, µs (in-process, 2 threads, unpinned), {cycles} cycles each");
    println!(
        "{:>7} {:>8} {:>8} {:>8} {:>8} {:>9}",
        "rate", "p50", "p90", "p99", "max", "answered"
    );
    for rate in rates {
        let v = run(cycles, rate);
        let rate = if rate == 0 {
            "hot".to_owned()
        } else {
            format!("{rate} Hz")
        };
        println!(
            "{:>7} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9}",
            rate,
            q(&v, 0.5),
            q(&v, 0.9),
            q(&v, 0.99),
            q(&v, 1.0),
            v.len()
        );
    }
}
