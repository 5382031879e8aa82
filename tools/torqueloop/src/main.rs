//! `torqueloop`: the command line of the torqueloop control service.
//!
//! `sim` runs the paper's experiment offline (law, board and arm in one process). Later
//! subcommands launch the three processes, rebuild reports, draw plots and check the RT host.
#![deny(missing_docs)]

mod check_rt;
mod client;
mod handover_cmd;
mod plot;
mod plot_cmd;
mod replay_cmd;
mod report_cmd;
mod run_cmd;
mod sim_cmd;
mod switch_cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Bounded adaptive tracking control of a 2-DOF direct-drive arm, measured.
#[derive(Debug, Parser)]
#[command(name = "torqueloop", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the experiment offline: the control law, the board and the arm in one process.
    Sim(sim_cmd::SimArgs),
    /// Launch the plant, the controller and the supervisor over iceoryx2 and print the report.
    Run(run_cmd::RunArgs),
    /// Rebuild the text and JSON reports of a finished run from its files.
    Report(report_cmd::ReportArgs),
    /// Draw a finished run's figures (percentiles, latency over time, Figures 3–4) into DIR.
    Plot(plot_cmd::PlotArgs),
    /// Check this host for the loop the configuration describes (OK / WARN / FAIL per item).
    CheckRt(check_rt::CheckRtArgs),
    /// Ask a running controller to swap its law (checked against the paper's conditions).
    Switch(switch_cmd::SwitchArgs),
    /// Ask the plant to apply a standby controller's commands from a named seq.
    Handover(handover_cmd::HandoverArgs),
    /// Feed a recording's samples to a law offline: reproduce its commands bit for bit, or
    /// show what another law would have commanded.
    Replay(replay_cmd::ReplayArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(args) => sim_cmd::run(&args),
        Command::Run(args) => run_cmd::run(&args),
        Command::Report(args) => report_cmd::run(&args),
        Command::Plot(args) => plot_cmd::run(&args),
        Command::CheckRt(args) => check_rt::run(&args),
        Command::Switch(args) => switch_cmd::run(&args),
        Command::Handover(args) => handover_cmd::run(&args),
        Command::Replay(args) => replay_cmd::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("torqueloop: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
