//! `torqueloop run --rt`: the real-time settings picked from the host you have, and the
//! warnings about settings the kernel will not honour as written.

use torqueloop_config::{Config, WaitStrategy};
use torqueloop_rt::host;

/// SCHED_FIFO priority of the plant under `--rt` (the clock master, above the controller).
pub const PLANT_PRIORITY: i32 = 80;
/// SCHED_FIFO priority of the controller under `--rt`.
pub const CONTROLLER_PRIORITY: i32 = 70;

/// The `--set` overrides of `--rt` for this host, and one line saying what they pick.
pub fn overrides() -> anyhow::Result<(Vec<String>, String)> {
    let online = host::online_cores();
    let isolated = host::isolated_cores();
    let cores = host::pick_loop_cores(&online, &isolated).ok_or_else(|| {
        anyhow::anyhow!(
            "--rt needs two cores for the plant's and the controller's loops; this host has {} ({})",
            online.len(),
            host::format_cpu_list(&online)
        )
    })?;
    let supervisor = cores.supervisor.map_or(-1, |c| c as i64);
    let sets = vec![
        format!("rt.plant_core={}", cores.plant),
        format!("rt.controller_core={}", cores.controller),
        format!("rt.supervisor_core={supervisor}"),
        format!("rt.plant_priority={PLANT_PRIORITY}"),
        format!("rt.controller_priority={CONTROLLER_PRIORITY}"),
        "rt.lock_memory=true".into(),
    ];
    let line = format!(
        "--rt: plant on core {} (SCHED_FIFO {PLANT_PRIORITY}), controller on core {} (SCHED_FIFO {CONTROLLER_PRIORITY}), {}, memory locked; {} cores online ({}), {}",
        cores.plant,
        cores.controller,
        cores
            .supervisor
            .map_or("supervisor on the other cores".to_string(), |c| format!("supervisor on core {c}")),
        online.len(),
        host::format_cpu_list(&online),
        if cores.isolated {
            "the loop cores are isolated".to_string()
        } else if isolated.is_empty() {
            "none isolated (isolcpus=)".to_string()
        } else {
            format!("isolated {} (fewer than two)", host::format_cpu_list(&isolated))
        }
    );
    Ok((sets, line))
}

/// Refuses a configuration whose cores do not exist on this host.
pub fn check_cores(cfg: &Config) -> anyhow::Result<()> {
    host::check_cores(&[
        ("rt.plant_core", cfg.rt.plant_core),
        ("rt.controller_core", cfg.rt.controller_core),
        ("rt.supervisor_core", cfg.rt.supervisor_core),
    ])
    .map_err(anyhow::Error::msg)
}

/// What the kernel will do to these settings that the configuration does not say: a SCHED_FIFO
/// controller that spins (`ipc.wait = "spin"`) on a core that is not isolated is stopped for
/// the rest of each period once it used the kernel's real-time runtime
/// (`kernel.sched_rt_runtime_us`), which shows as deadline misses every second.
pub fn warnings(cfg: &Config) -> Vec<String> {
    warnings_on(cfg, &host::isolated_cores(), host::rt_throttle())
}

fn warnings_on(cfg: &Config, isolated: &[usize], throttle: Option<(i64, i64)>) -> Vec<String> {
    let mut out = Vec::new();
    let rt = &cfg.rt;
    if cfg.plant.mode != torqueloop_config::RunMode::Realtime {
        return out;
    }
    if let (WaitStrategy::Spin, true, Some((runtime, period))) =
        (cfg.ipc.wait, rt.controller_priority > 0, throttle)
    {
        let core = usize::try_from(rt.controller_core).ok();
        if !core.is_some_and(|c| isolated.contains(&c)) {
            out.push(format!(
                "the controller spins (ipc.wait = \"spin\") at SCHED_FIFO {} on {}, and the kernel throttles real-time tasks (kernel.sched_rt_runtime_us = {runtime} of {period}): once it used {:.0} ms of a {:.0} ms period it is stopped for the rest, every period. Isolate its core (isolcpus=), or set ipc.wait = \"hybrid\", or lift the limit: sysctl -w kernel.sched_rt_runtime_us=-1",
                rt.controller_priority,
                core.map_or("an unpinned thread".to_string(), |c| format!("core {c}, which is not isolated")),
                runtime as f64 / 1e3,
                period as f64 / 1e3,
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spin_fifo(core: i64) -> Config {
        let mut cfg = Config::default();
        cfg.ipc.wait = WaitStrategy::Spin;
        cfg.rt.controller_core = core;
        cfg.rt.controller_priority = 70;
        cfg
    }

    #[test]
    fn a_spinning_fifo_controller_off_an_isolated_core_is_warned_about_with_the_kernel_setting() {
        let w = warnings_on(&spin_fifo(1), &[], Some((950_000, 1_000_000)));
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("kernel.sched_rt_runtime_us = 950000 of 1000000"),
            "{}",
            w[0]
        );
        assert!(w[0].contains("core 1, which is not isolated"), "{}", w[0]);
        // Isolated, or no limit, or not spinning, or not FIFO: nothing to say.
        assert!(warnings_on(&spin_fifo(1), &[1], Some((950_000, 1_000_000))).is_empty());
        assert!(warnings_on(&spin_fifo(1), &[], None).is_empty());
        let mut hybrid = spin_fifo(1);
        hybrid.ipc.wait = WaitStrategy::Hybrid;
        assert!(warnings_on(&hybrid, &[], Some((950_000, 1_000_000))).is_empty());
        let mut other = spin_fifo(1);
        other.rt.controller_priority = 0;
        assert!(warnings_on(&other, &[], Some((950_000, 1_000_000))).is_empty());
    }
}
