//! The `[robot]` section: an arm described by its URDF, with what the URDF does not say — the
//! drives' torque limits, the joints' real viscous friction — and the desired trajectory per
//! joint. A shipped arm's preset (`robots/<arm>/preset.toml`) is a file with this section and
//! an optional `[tune]` one ([`TuneSection`]: what the tune command's rules should take for
//! this arm); `torqueloop tune --preset FILE` reads it (its flags override each key).
//!
//! ```toml
//! [robot]
//! urdf = "ur5.urdf"                       # relative to this file
//! tip = "wrist_3_link"                    # where the chain ends (a branching URDF needs it)
//! torque_limit = [150, 150, 150, 28, 28, 28]   # N·m; the URDF's effort limits when left out
//! damping = [8, 8, 8, 8, 8, 8]            # N·m·s/rad; the URDF's <dynamics damping> when left out
//!
//! [robot.trajectory]                      # qd_i(t) = offset_i + amplitude_i sin(ω t + phase_i)
//! amplitude = [0.3]                       # one per joint, or one for every joint
//! offset = [0, -1.2, 1.2, -1.57, 0, 0]    # the middle of each joint's limits when left out
//! phase = [0, 1.5708, 0, 1.5708, 0, 1.5708]
//! omega = 1.0
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::ConfigError;

/// The `[robot]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// The arm's URDF; a relative path is relative to the file that names it.
    pub urdf: PathBuf,
    /// The link the chain ends at; links beyond it ride on it as payload.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip: Option<String>,
    /// T_i, one per joint base to tip (N·m, or N for a prismatic joint).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<Vec<f64>>,
    /// Viscous friction F_ii (N·m·s/rad), one per joint or one for all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<Vec<f64>>,
    /// q(0), one per joint (rad or m); the arm starts at rest 0.2 short of qd(0) on every
    /// joint when left out (as the tune command's rehearsal does).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q0: Option<Vec<f64>>,
    /// The desired trajectory.
    #[serde(default)]
    pub trajectory: RobotTrajectory,
}

impl RobotSection {
    /// The arm of `urdf` (ending at `tip`), everything else from the URDF and the defaults.
    pub fn of(urdf: PathBuf, tip: Option<String>) -> Self {
        Self {
            urdf,
            tip,
            torque_limit: None,
            damping: None,
            q0: None,
            trajectory: RobotTrajectory::default(),
        }
    }
}

/// `[robot.trajectory]`: qd_i(t) = offset_i + amplitude_i sin(ω t + phase_i). Every key may be
/// left out for the tune command's default.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotTrajectory {
    /// a_i (rad or m), one per joint or one for every joint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude: Option<Vec<f64>>,
    /// o_i, one per joint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<Vec<f64>>,
    /// ψ_i (rad), one per joint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase: Option<Vec<f64>>,
    /// ω (rad/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub omega: Option<f64>,
}

/// A preset's `[tune]` section: the tune command's knobs for this arm, each optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneSection {
    /// γ: Γ_j = γ · Ma_j (1/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<f64>,
    /// ω_n of the linear region (rad/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bandwidth: Option<f64>,
    /// ζ of the linear region.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping_ratio: Option<f64>,
    /// ρ: how far above the URDF's |θ_j| the estimate may go.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<f64>,
}

impl TuneSection {
    /// No knob set: the rules' defaults.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// A preset file: a `[robot]` section and an optional `[tune]` one.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preset {
    /// The arm.
    pub robot: RobotSection,
    /// The tune command's knobs for it.
    #[serde(default)]
    pub tune: TuneSection,
}

impl Preset {
    /// The preset `path`, its URDF path made relative to the preset's directory. A missing
    /// file, malformed TOML, an unknown key or a missing `urdf` is an error naming the file
    /// (and the line).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|why| ConfigError::Read {
            path: path.display().to_string(),
            why,
        })?;
        let mut preset: Preset = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            origin: path.display().to_string(),
            message: e.to_string(),
        })?;
        if preset.robot.urdf.is_relative() {
            let dir = path.parent().unwrap_or(Path::new("."));
            preset.robot.urdf = dir.join(&preset.robot.urdf);
        }
        Ok(preset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn preset(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tl-robot-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("preset.toml");
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn a_preset_names_its_urdf_beside_it_and_may_leave_everything_else_out() {
        let path = preset(
            "ok",
            "[robot]\nurdf = \"arm.urdf\"\ndamping = [8.0]\n[robot.trajectory]\nomega = 0.5\n\
             [tune]\nadaptation = 0.005\n",
        );
        let p = Preset::load(&path).unwrap();
        assert_eq!(p.tune.adaptation, Some(0.005));
        let r = p.robot;
        assert_eq!(r.urdf, path.parent().unwrap().join("arm.urdf"));
        assert_eq!(r.damping, Some(vec![8.0]));
        assert_eq!(r.trajectory.omega, Some(0.5));
        assert_eq!(
            (r.tip, r.torque_limit, r.trajectory.amplitude),
            (None, None, None)
        );
        let absolute = preset("abs", "[robot]\nurdf = \"/opt/arm.urdf\"\n");
        assert_eq!(
            Preset::load(&absolute).unwrap().robot.urdf,
            Path::new("/opt/arm.urdf")
        );
    }

    #[test]
    fn a_bad_preset_is_refused_naming_the_file_and_what_is_wrong() {
        let typo = preset(
            "typo",
            "[robot]\nurdf = \"a.urdf\"\ntorque_limits = [1.0]\n",
        );
        let e = Preset::load(&typo).unwrap_err().to_string();
        assert!(
            e.contains("preset.toml") && e.contains("torque_limits"),
            "{e}"
        );
        let no_urdf = preset("nourdf", "[robot]\ntip = \"x\"\n");
        let e = Preset::load(&no_urdf).unwrap_err().to_string();
        assert!(e.contains("urdf"), "{e}");
        let e = Preset::load(Path::new("/nonexistent/preset.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cannot read config file /nonexistent/preset.toml"),
            "{e}"
        );
    }
}
