//! `torqueloop replay RUN.mcap`: feed a recording's sensor samples to a law offline and compare
//! its commands with the recorded ones.

use anyhow::Context;
use clap::Args;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use torqueloop_config::VariantId;
use torqueloop_replay::{replay_file, ReplayOptions, ReplayReport};

/// `torqueloop replay` arguments.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording (run.mcap, or a run directory holding one); its rotated parts follow.
    pub recording: PathBuf,
    /// Replay another law (open loop: what it would have commanded on the same samples).
    #[arg(long, value_enum)]
    pub variant: Option<VariantId>,
    /// Change one of the other law's `[controller]` keys from its Table I value (repeatable).
    #[arg(long = "set", value_name = "controller.KEY=VALUE")]
    pub set: Vec<String>,
    /// Re-simulate the arm from the recorded initial state under the law instead of feeding it
    /// the recorded samples.
    #[arg(long)]
    pub closed_loop: bool,
    /// The source whose commands to reproduce (default: the run's first active source).
    #[arg(long)]
    pub source: Option<u32>,
    /// Write the replay as MCAP (/replay/command: u beside the recorded u) to FILE, or beside
    /// the recording as NAME.replay.mcap.
    #[arg(long, value_name = "FILE", num_args = 0..=1)]
    pub write: Option<Option<PathBuf>>,
    /// Print one JSON object instead of the text.
    #[arg(long)]
    pub json: bool,
    /// The recorded arm's URDF, when it is no longer where the recording's config names it.
    #[arg(long, value_name = "URDF")]
    pub robot: Option<PathBuf>,
    /// The link its chain ends at (with `--robot`).
    #[arg(long, value_name = "LINK", requires = "robot")]
    pub tip: Option<String>,
}

/// The recording a path names: the file itself, or run.mcap in a run directory.
fn recording_of(path: &Path) -> anyhow::Result<PathBuf> {
    if path.is_dir() {
        let file = path.join("run.mcap");
        if !file.is_file() && !torqueloop_report::parts::readable_parts(&file).is_empty() {
            // Retention deleted the start: the reader says so, naming the part kept.
            return Ok(file);
        }
        anyhow::ensure!(
            file.is_file(),
            "{} has no run.mcap (was it recorded with record.mcap = false?)",
            path.display()
        );
        return Ok(file);
    }
    anyhow::ensure!(
        path.is_file(),
        "{} does not exist; give a run.mcap or the run directory that holds it",
        path.display()
    );
    Ok(path.to_path_buf())
}

fn text(r: &ReplayReport) -> String {
    let d = &r.differences;
    let mode = match r.mode {
        "same-law" => format!("the recorded law ({})", r.variant),
        "open-loop" => format!("{} on the recorded samples (open loop)", r.variant),
        _ => format!(
            "{} re-simulated from the recorded start (closed loop)",
            r.variant
        ),
    };
    let mut out = format!(
        "replay of {} ({} file{}), source {}: {mode}\n",
        r.recording,
        r.files,
        if r.files == 1 { "" } else { "s" },
        r.source
    );
    let verdict = if r.bit_for_bit {
        "bit for bit".to_owned()
    } else if d.compared == 0 {
        "nothing to compare (no recorded command of this source)".to_owned()
    } else {
        format!(
            "differs, first at seq {}",
            d.first_divergent_seq.map_or("—".into(), |s| s.to_string())
        )
    };
    out += &format!(
        "  {} steps, {} compared with the recorded commands: {} identical — {verdict}\n",
        r.steps, d.compared, d.identical
    );
    if d.compared > 0 {
        let joints = |v: &[f64]| {
            let each: Vec<String> = v.iter().map(|x| format!("{x:.3e}")).collect();
            format!("({})", each.join(", "))
        };
        out += &format!(
            "  max |Δu| = {} N·m, rms |Δu| = {} N·m\n",
            joints(&d.max_abs_du),
            joints(&d.rms_du)
        );
    }
    out += &format!(
        "  samples {}, skipped (never stepped on) {}, unverified (status lost) {}, missing samples {}, restarts {}, swaps carried out again {}\n",
        r.samples, r.skipped, r.unverified, r.missing_samples, r.restarts, r.swaps
    );
    if let Some(seq) = r.no_valid_command_at {
        out += &format!(
            "  the re-simulated law sent no valid command for seq {seq} (non-finite or refused): the closed loop stopped there, as a lockstep run would\n"
        );
    }
    match (&r.damaged, r.truncated) {
        (Some(why), _) => {
            out += &format!("  the recording is DAMAGED, replayed up to the damage only: {why}\n")
        }
        (None, true) => {
            out += "  the recording ends in a torn chunk (a killed run): replayed up to there\n"
        }
        _ => {}
    }
    out += &format!("  {:.0} steps/s", r.steps_per_s);
    out
}

/// Runs `torqueloop replay`. Exit 0; with the recorded law, 1 when a command differs; 2 when
/// the recording is damaged (what came after the damage was not replayed).
pub fn run(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    let recording = recording_of(&args.recording)?;
    let variant = args.variant;
    let write = args.write.as_ref().map(|w| match w {
        None => recording.with_extension("replay.mcap"),
        Some(w) => w.clone(),
    });
    let options = ReplayOptions {
        source: args.source,
        variant,
        set: args.set.clone(),
        closed_loop: args.closed_loop,
        write: write.clone(),
        robot: args.robot.clone().map(|u| (u, args.tip.clone())),
    };
    let report = replay_file(&recording, &options)
        .with_context(|| format!("cannot replay {}", recording.display()))?;
    if args.json {
        let mut j = serde_json::to_value(&report)?;
        if let Some(w) = &write {
            j["written"] = serde_json::Value::from(w.display().to_string());
        }
        println!("{j}");
    } else {
        println!("{}", text(&report));
        if let Some(w) = &write {
            println!("  written to {}", w.display());
        }
    }
    // A re-simulated law that could not go on diverged too, whatever the mode.
    let diverged =
        (report.mode == "same-law" && !report.bit_for_bit) || report.no_valid_command_at.is_some();
    Ok(if report.damaged.is_some() {
        // What came after the damage was not replayed: not a success, whatever matched.
        ExitCode::from(2)
    } else if diverged {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
