//! The Foxglove layout of a recording, for the arm it records: a panel per joint (its position
//! error q̄_i, and its command u_i beside the applied torque τ_i: the paper's Figures 3 and 4,
//! one joint at a time), the estimate θ̂ of one controller, the loop's stages per cycle and
//! their p99 per second, and the events. Every path names a field of this crate's messages on
//! its channel ([`CYCLE_TOPIC`], [`status_topic`], [`LATENCY_TOPIC`], [`EVENTS_TOPIC`]); a
//! joint's index is below the arm's joints and θ̂'s below its parameters.
//!
//! `docs/foxglove-layout.json` is this layout for the paper's arm (`torqueloop layout`; a test
//! keeps the two equal), and a run's recording directory gets its own arm's beside `run.mcap`.

use serde_json::{json, Value};

use crate::{status_topic, CYCLE_TOPIC, EVENTS_TOPIC, LATENCY_TOPIC};
use torqueloop_proto::{MAX_JOINTS, MAX_PARAMS};
use torqueloop_report::Stage;

/// The name of a run directory's layout file, beside `run.mcap`.
pub const LAYOUT_FILE: &str = "foxglove-layout.json";

/// What a layout is drawn for.
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutArm {
    /// The arm's joint names, base to tip (their count is the arm's dof, 1 to 8).
    pub joints: Vec<String>,
    /// The laws' parameter count P (at most 88; 0 plots no estimate).
    pub params: usize,
    /// The controller whose θ̂ is plotted (its source id).
    pub source_id: u32,
}

/// Why a layout cannot be drawn.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LayoutError {
    /// No joints, or more than the wire carries.
    #[error("an arm of {0} joints has no layout: the wire carries 1 to {MAX_JOINTS} joints")]
    Joints(usize),
    /// More parameters than the wire carries.
    #[error("a law of {0} parameters has no layout: the wire carries at most {MAX_PARAMS}")]
    Params(usize),
}

impl LayoutArm {
    /// The paper's arm: joints `q1`, `q2`, seven parameters, source 1.
    pub fn paper() -> Self {
        Self {
            joints: vec!["q1".into(), "q2".into()],
            params: 7,
            source_id: 1,
        }
    }
}

/// A plot panel's settings, the same for every plot of the layout.
fn plot(title: String, paths: Vec<(String, String)>) -> Value {
    let paths: Vec<Value> = paths
        .into_iter()
        .map(|(value, label)| {
            json!({"value": value, "enabled": true, "timestampMethod": "receiveTime", "label": label})
        })
        .collect();
    json!({
        "title": title,
        "paths": paths,
        "showXAxisLabels": true,
        "showYAxisLabels": true,
        "showLegend": true,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": false,
        "isSynced": true,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240
    })
}

/// `panels` stacked in `direction`, each given an equal share.
fn split(direction: &str, panels: &[Value]) -> Value {
    match panels {
        [] => Value::Null,
        [one] => one.clone(),
        [first, rest @ ..] => json!({
            "direction": direction,
            "first": first,
            "second": split(direction, rest),
            "splitPercentage": 100.0 / panels.len() as f64
        }),
    }
}

/// The layout for `arm`, as Foxglove's *Import from file* reads it.
pub fn foxglove_layout(arm: &LayoutArm) -> Result<Value, LayoutError> {
    let n = arm.joints.len();
    if n == 0 || n > MAX_JOINTS {
        return Err(LayoutError::Joints(n));
    }
    if arm.params > MAX_PARAMS {
        return Err(LayoutError::Params(arm.params));
    }
    let mut config = serde_json::Map::new();
    let mut joint_columns = Vec::new();
    for (i, name) in arm.joints.iter().enumerate() {
        let j = i + 1;
        let (errors, torques) = (format!("Plot!error{j}"), format!("Plot!torque{j}"));
        config.insert(
            errors.clone(),
            plot(
                format!("Joint {j} ({name}): position error q̄{j} (Figure 3)"),
                vec![(format!("{CYCLE_TOPIC}.error[{i}]"), format!("q̄{j} (rad)"))],
            ),
        );
        config.insert(
            torques.clone(),
            plot(
                format!("Joint {j} ({name}): control u{j} and applied torque τ{j} (Figure 4)"),
                vec![
                    (format!("{CYCLE_TOPIC}.u[{i}]"), format!("u{j} (N·m)")),
                    (format!("{CYCLE_TOPIC}.tau[{i}]"), format!("τ{j} (N·m)")),
                ],
            ),
        );
        joint_columns.push(json!({
            "direction": "column",
            "first": errors,
            "second": torques,
            "splitPercentage": 50
        }));
    }
    let status = status_topic(arm.source_id);
    let theta: Vec<(String, String)> = (0..arm.params)
        .map(|k| (format!("{status}.theta_hat[{k}]"), format!("θ̂{}", k + 1)))
        .collect();
    config.insert(
        "Plot!theta".into(),
        plot(
            format!(
                "Parameter estimate θ̂ (controller of source {})",
                arm.source_id
            ),
            theta,
        ),
    );
    let stages = |path: &dyn Fn(&str) -> String| -> Vec<(String, String)> {
        Stage::ALL
            .iter()
            .map(|s| (path(s.name()), s.name().to_owned()))
            .collect()
    };
    config.insert(
        "Plot!latency".into(),
        plot(
            "Loop stages per cycle (ns)".into(),
            stages(&|s| format!("{CYCLE_TOPIC}.latency_ns.{s}")),
        ),
    );
    config.insert(
        "Plot!p99".into(),
        plot(
            "Latency p99 per second (ns)".into(),
            stages(&|s| format!("{LATENCY_TOPIC}{{stage==\"{s}\"}}.p99")),
        ),
    );
    config.insert(
        "RawMessages!events".into(),
        json!({
            "topicPath": EVENTS_TOPIC,
            "diffEnabled": false,
            "diffMethod": "custom",
            "diffTopicPath": "",
            "showFullMessageForDiff": false
        }),
    );
    // Joints side by side on the left; θ̂, the stages and the events stacked on the right.
    let right = split(
        "column",
        &[
            json!("Plot!theta"),
            json!("Plot!latency"),
            json!("Plot!p99"),
            json!("RawMessages!events"),
        ],
    );
    let layout = json!({
        "direction": "row",
        "first": split("row", &joint_columns),
        "second": right,
        "splitPercentage": 65
    });
    Ok(json!({
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1, "messageOrder": "receiveTime"},
        "layout": layout
    }))
}

/// [`foxglove_layout`] as the file's text: pretty JSON with a final newline.
pub fn foxglove_layout_text(arm: &LayoutArm) -> Result<String, LayoutError> {
    let value = foxglove_layout(arm)?;
    Ok(serde_json::to_string_pretty(&value).expect("a JSON value prints") + "\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every path of `layout`: (topic, field, index).
    fn paths(layout: &Value) -> Vec<String> {
        layout["configById"]
            .as_object()
            .unwrap()
            .values()
            .flat_map(|panel| {
                panel["paths"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(|p| p["value"].as_str().unwrap().to_owned())
            })
            .collect()
    }

    /// The largest index `[k]` after `field` among `paths`.
    fn largest_index(paths: &[String], field: &str) -> Option<usize> {
        paths
            .iter()
            .filter_map(|p| p.split_once(&format!(".{field}[")))
            .map(|(_, rest)| rest.trim_end_matches(']').parse::<usize>().unwrap())
            .max()
    }

    /// The panel ids the layout tree places.
    fn placed(node: &Value, out: &mut Vec<String>) {
        match node {
            Value::String(id) => out.push(id.clone()),
            Value::Object(o) => {
                placed(&o["first"], out);
                placed(&o["second"], out);
            }
            other => panic!("not a layout node: {other}"),
        }
    }

    #[test]
    fn each_joint_has_its_panels_and_no_index_reaches_past_the_arm() {
        for n in 1..=MAX_JOINTS {
            let arm = LayoutArm {
                joints: (1..=n).map(|j| format!("joint_{j}")).collect(),
                params: 11 * n,
                source_id: 3,
            };
            let layout = foxglove_layout(&arm).unwrap();
            let p = paths(&layout);
            for field in ["error", "u", "tau"] {
                assert_eq!(largest_index(&p, field), Some(n - 1), "{field} at N = {n}");
            }
            assert_eq!(largest_index(&p, "theta_hat"), Some(11 * n - 1));
            assert!(p.iter().any(|x| x.starts_with("/controller/3/status.")));
            let mut ids = Vec::new();
            placed(&layout["layout"], &mut ids);
            ids.sort();
            let mut configured: Vec<String> = layout["configById"]
                .as_object()
                .unwrap()
                .keys()
                .cloned()
                .collect();
            configured.sort();
            assert_eq!(ids, configured, "every panel placed once, N = {n}");
            assert_eq!(ids.len(), 2 * n + 4);
            let title = layout["configById"][format!("Plot!torque{n}")]["title"]
                .as_str()
                .unwrap();
            assert!(title.contains(&format!("joint_{n}")), "{title}");
        }
    }

    #[test]
    fn arms_the_wire_cannot_carry_have_no_layout() {
        let arm = |n: usize, params| LayoutArm {
            joints: vec!["j".into(); n],
            params,
            source_id: 1,
        };
        assert_eq!(foxglove_layout(&arm(0, 0)), Err(LayoutError::Joints(0)));
        assert_eq!(foxglove_layout(&arm(9, 0)), Err(LayoutError::Joints(9)));
        assert_eq!(foxglove_layout(&arm(2, 89)), Err(LayoutError::Params(89)));
        assert!(LayoutError::Joints(9).to_string().contains("1 to 8"));
    }

    #[test]
    fn the_documented_layout_is_the_papers_arms() {
        let doc = include_str!("../../../../docs/foxglove-layout.json");
        assert_eq!(
            doc,
            foxglove_layout_text(&LayoutArm::paper()).unwrap(),
            "docs/foxglove-layout.json is `torqueloop layout`'s output for the paper's arm: \
             regenerate it with `torqueloop layout --out docs/foxglove-layout.json`"
        );
    }
}
