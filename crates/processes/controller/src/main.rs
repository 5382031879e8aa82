//! `torqueloop-controller`: the hard loop running the configured bounded adaptive law.

use clap::Parser;
use torqueloop_controller::cli::ControllerArgs as Args;

torqueloop_rt::process_main!("torqueloop-controller", run);

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = args.config.load()?;
    let shutdown = torqueloop_rt::Shutdown::install()?;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir)?;
    }
    let role = torqueloop_controller::Role {
        source_id: args.source_id,
        standby: args.standby,
        core: args.core,
        out: args.out.clone(),
        key: args
            .key_file
            .as_deref()
            .map(torqueloop_proto::bind::RunKey::read)
            .transpose()?
            .map(|k| (k, args.board)),
    };
    let summary = torqueloop_controller::run(&cfg, &shutdown, role)?;
    if let Some(dir) = &args.out {
        // The last word: complete, with the hard thread's own counts.
        let mut file = serde_json::to_value(&summary)?;
        file["complete"] = true.into();
        file["heap_live_bytes"] = torqueloop_rt::live_heap_bytes().into();
        torqueloop_report::artifacts::write_json_atomic(&dir.join("controller.json"), &file)?;
    }
    Ok(())
}
