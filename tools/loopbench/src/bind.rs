//! `loopbench bind`: what binding the plant to its controllers costs its hard thread, side by
//! side in one process.
//!
//! The plant's collection step is a poll of its command boards (`CommandRx::drain`) and, per
//! command, its verdict (`collect::port_verdict`). Unbound (a hand-started plant) it reads the
//! plain boards of `ipc.sources` (4 sources × 8 writer generations); bound (`torqueloop run`)
//! it reads their keyed boards (4 sources × `--max-restarts` + 1 boards, one entry each) and
//! looks up each command's board in the trust table (one atomic load), reading only the boards
//! that had a writer and are not retired (here: one per source written, the first). Both are
//! measured on
//! the same boards' machinery, alternating, with a writer in the same process: the empty poll
//! (what a spinning plant does until the command comes) and the poll that finds the command,
//! verdict included. Hot caches: this is the instructions' cost, not the loop's cold-cache
//! round trip (`loopbench roundtrip`, `ladder`).

use hdrhistogram::Histogram;
use iceoryx2::prelude::ipc;
use torqueloop_plant::collect::{port_verdict, Verdict, WriterTrust as _};
use torqueloop_plant::trust::{Binding, BoardState, TrustTable};
use torqueloop_proto::bind::RunKey;
use torqueloop_proto::{TorqueCommand, LAYOUT_VERSION};
use torqueloop_rt::monotonic_ns;
use torqueloop_transport::{CommandReader, CommandRx as _, CommandTx as _, CommandWriter};

struct Layout {
    name: &'static str,
    rx: CommandReader,
    tx: CommandWriter,
    trust: Option<TrustTable>,
    _node: iceoryx2::node::Node<ipc::Service>,
}

fn layout(name: &'static str, instance: &str, binding: Option<&Binding>) -> anyhow::Result<Layout> {
    let node = torqueloop_proto::ipc::node(instance, "loopbench-bind-writer")?;
    let mut rx = CommandReader::new(instance)?;
    let sources = [1, 2, 3, 4];
    let (tx, trust) = match binding {
        Some(b) => {
            for s in sources {
                rx.watch_keyed(s, &b.boards(instance, s))?;
            }
            let table = TrustTable::new(b, instance, &sources);
            table.set_for_test(0, BoardState::Trusted);
            let tx = CommandWriter::open_keyed(&node, instance, 1, &b.boards(instance, 1)[0])?;
            (tx, Some(table))
        }
        None => {
            for s in sources {
                torqueloop_transport::CommandRx::watch(&mut rx, s)?;
            }
            (CommandWriter::open(&node, instance, 1)?, None)
        }
    };
    Ok(Layout {
        name,
        rx,
        tx,
        trust,
        _node: node,
    })
}

/// One round: `n` commands, each found by a poll after an empty poll; ns per poll.
fn round(
    l: &mut Layout,
    n: u64,
    seq0: u64,
    empty: &mut Histogram<u64>,
    found: &mut Histogram<u64>,
) {
    let trust = l.trust.as_ref();
    // What the plant reads: every board unbound; bound, those that had a writer and are not
    // retired.
    let read = |source| trust.readable(source);
    for k in seq0..seq0 + n {
        let t0 = monotonic_ns();
        let got = l.rx.drain_where(read, |_, _| {});
        let t1 = monotonic_ns();
        debug_assert_eq!(got, 0);
        let _ = empty.record(t1 - t0);
        l.tx.publish(&TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id: 1,
            seq: k,
            send_ns: k + 1,
            ..Default::default()
        });
        let mut admitted = 0;
        let t0 = monotonic_ns();
        l.rx.drain_where(read, |cmd, port| {
            if port_verdict(cmd, port, &trust) == Verdict::Admit {
                admitted += 1;
            }
        });
        let t1 = monotonic_ns();
        assert_eq!(admitted, 1, "{}: the command was admitted", l.name);
        let _ = found.record(t1 - t0);
    }
}

/// `loopbench bind`.
pub fn bind(commands: u64, boards_per_source: u32) -> anyhow::Result<()> {
    let pid = std::process::id();
    let binding = Binding {
        key: Some(RunKey::generate()?),
        boards_per_source,
        children_of: Some(pid),
        ..Default::default()
    };
    let mut layouts = [
        layout(
            "unbound: 4 plain boards x 8 generations",
            &format!("lbbind{pid}u"),
            None,
        )?,
        layout(
            "bound: 4 sources x keyed boards, trust lookup",
            &format!("lbbind{pid}b"),
            Some(&binding),
        )?,
    ];
    let new = || Histogram::<u64>::new_with_bounds(1, 10_000_000, 3).expect("histogram");
    let mut hists: Vec<(Histogram<u64>, Histogram<u64>)> = (0..2).map(|_| (new(), new())).collect();
    // Alternate in rounds so both see the same machine.
    let rounds = 20;
    for r in 0..rounds {
        for (l, (e, f)) in layouts.iter_mut().zip(hists.iter_mut()) {
            round(l, commands / rounds, 1 + r * commands, e, f);
        }
    }
    println!(
        "bind: the plant's command poll, unbound vs bound ({boards_per_source} keyed boards per source), {commands} commands each, alternating, hot caches"
    );
    println!("  layout                                           empty poll p50 / p99 (ns)   poll with the command + verdict p50 / p99 (ns)");
    for (l, (e, f)) in layouts.iter().zip(&hists) {
        println!(
            "  {:<48} {:>8} / {:<8}              {:>8} / {:<8}",
            l.name,
            e.value_at_quantile(0.5),
            e.value_at_quantile(0.99),
            f.value_at_quantile(0.5),
            f.value_at_quantile(0.99)
        );
    }
    let p50 = |bound: &Histogram<u64>, unbound: &Histogram<u64>| {
        bound.value_at_quantile(0.5) as f64 / unbound.value_at_quantile(0.5).max(1) as f64
    };
    println!(
        "  bound / unbound at p50: empty poll {:.2}x, poll with the command {:.2}x",
        p50(&hists[1].0, &hists[0].0),
        p50(&hists[1].1, &hists[0].1)
    );
    Ok(())
}
