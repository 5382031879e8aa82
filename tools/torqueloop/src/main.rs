//! `torqueloop`: the command line of the torqueloop control service.
//!
//! `sim` runs the paper's experiment offline (law, board and arm in one process). Later
//! subcommands launch the three processes, rebuild reports, draw plots and check the RT host.
#![deny(missing_docs)]

mod check_rt;
mod clean_cmd;
mod client;
mod docs_cmd;
mod handover_cmd;
mod layout_cmd;
mod model_cmd;
mod plot;
mod plot_cmd;
mod remote;
mod replay_cmd;
mod report_cmd;
mod rt_preset;
mod run_cmd;
mod sim_cmd;
mod switch_cmd;
mod systemd;
mod tune_cmd;

use clap::{CommandFactory, Parser, Subcommand};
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
    /// An arm's model from its URDF: joints, parameters, and at given states its gravity, mass
    /// matrix, Coriolis torque, inverse dynamics and regressor (text or --json).
    Model(model_cmd::ModelArgs),
    /// Gains for an arm from its URDF for which every condition of a variant holds (each with
    /// its margin), or the conditions that cannot be met and what would meet them.
    Tune(tune_cmd::TuneArgs),
    /// The Foxglove layout for an arm's recordings: a panel per joint (q̄; u beside τ), θ̂ and
    /// the loop's stages, named by the URDF's joints (default: the paper's arm).
    Layout(layout_cmd::LayoutArgs),
    /// Feed a recording's samples to a law offline: reproduce its commands bit for bit, or
    /// show what another law would have commanded.
    Replay(replay_cmd::ReplayArgs),
    /// Remove what an instance left in /dev/shm and iceoryx2's directories after a crash (a
    /// clean stop leaves nothing); refuses while a process of it runs.
    Clean(clean_cmd::CleanArgs),
    /// Print the shell completion script of this or a process binary.
    Completions(docs_cmd::CompletionsArgs),
    /// Print the man page, or write every binary's and subcommand's pages into a directory.
    Man(docs_cmd::ManArgs),
    /// List the instances that answer through a Zenoh bridge (--connect ENDPOINT), with their
    /// live line (runs torqueloop-bridge, built apart).
    Fleet(remote::PassThrough),
    /// Follow one instance through a Zenoh bridge: a line per second (runs torqueloop-bridge).
    Watch(remote::PassThrough),
}

fn main() -> ExitCode {
    // A run's files (and a replay's, a plot's) are the owner's only, whatever the umask.
    torqueloop_rt::process::owner_only_files();
    // `torqueloop … | head` ends quietly when head has read enough.
    torqueloop_rt::process::quiet_on_closed_pipe();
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
        Command::Model(args) => model_cmd::run(&args),
        Command::Tune(args) => tune_cmd::run(&args),
        Command::Layout(args) => layout_cmd::run(&args),
        Command::Clean(args) => clean_cmd::run(&args),
        Command::Completions(args) => docs_cmd::completions(&args, Cli::command()),
        Command::Man(args) => docs_cmd::man(&args, Cli::command()),
        Command::Fleet(args) => args.run("fleet"),
        Command::Watch(args) => args.run("watch"),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("torqueloop: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
