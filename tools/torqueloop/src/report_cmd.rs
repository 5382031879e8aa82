//! `torqueloop report DIR`: the text and JSON reports of a finished run, rebuilt from the files
//! it left, without rerunning anything and without writing into DIR.

use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

/// `torqueloop report` arguments.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run directory (`torqueloop run --out DIR`).
    pub dir: PathBuf,
    /// Print one JSON object on stdout instead of the text report.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &ReportArgs) -> anyhow::Result<ExitCode> {
    let report = torqueloop_report::rebuild_report(&args.dir)?;
    if args.json {
        println!("{}", serde_json::to_string(&report.to_json())?);
    } else {
        crate::run_cmd::print_report(&report);
    }
    Ok(ExitCode::SUCCESS)
}
