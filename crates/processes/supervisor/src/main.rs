//! `torqueloop-supervisor`: loop jitter and latency histograms, logs, peer health.

use clap::Parser;
use torqueloop_supervisor::cli::SupervisorArgs as Args;

torqueloop_rt::process_main!("torqueloop-supervisor", run);

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = args.config.load()?;
    let shutdown = torqueloop_rt::Shutdown::install()?;
    // The helpers (docs/architecture.md, "Helpers"): swap requests typed on stdin (`switch
    // spdhc at=4000`); a closed stdin ends the thread, and so does the end of the supervisor.
    let mut helpers = torqueloop_rt::helpers::Helpers::new("supervisor", &cfg.loop_cores());
    let instance = cfg.ipc.instance.clone();
    helpers.spawn("commands", move |stop| {
        torqueloop_supervisor::commands::serve_stdin(&instance, &stop)
    })?;
    torqueloop_supervisor::run(
        &cfg,
        &shutdown,
        args.quiet,
        args.out.as_deref(),
        args.resume,
        args.live,
    )?;
    Ok(())
}
