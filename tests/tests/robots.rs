//! Arms from URDF, checked against someone else's dynamics: `torqueloop model` against
//! Pinocchio (PyPI `pin`) on the shipped arms and on arms of PyPI `example-robot-data`, and the
//! one-line refusals of robots that cannot be.

use torqueloop_system_tests::{
    bin_dir, binary, example_robot_data, output_text, python, temp_dir, workspace_root,
};

/// The arms checked: shipped ones by path, `erd:` ones from example-robot-data, `@TIP` where the
/// tree branches or a nearer tip is wanted; with the joint count and tip torqueloop must find.
const ARMS: &[(&str, usize, &str)] = &[
    ("robots/paper-2dof.urdf", 2, "forearm"),
    ("robots/ur5/ur5.urdf", 6, "wrist_3_link"),
    ("robots/so100/so100.urdf", 6, "jaw"),
    ("erd:ur_description/urdf/ur5_robot.urdf", 6, "wrist_3_link"),
    ("erd:ur_description/urdf/ur10_robot.urdf", 6, "wrist_3_link"),
    ("erd:so_arm_description/urdf/so100.urdf", 6, "jaw"),
    (
        "erd:so_arm_description/urdf/so101.urdf",
        6,
        "moving_jaw_so101_v1_link",
    ),
    (
        "erd:panda_description/urdf/panda.urdf@panda_link8",
        7,
        "panda_link8",
    ),
    // The hand and both fingers ride on link 8 as payload.
    (
        "erd:panda_description/urdf/panda.urdf@panda_hand",
        7,
        "panda_hand",
    ),
    (
        "erd:kinova_description/robots/kinova.urdf",
        6,
        "j2s6s200_link_6",
    ),
    ("erd:xarm_description/urdf/xarm7.urdf", 7, "link7"),
    ("erd:z1_description/urdf/z1.urdf", 7, "gripperMover"),
    (
        "erd:talos_data/robots/talos_left_arm.urdf",
        7,
        "gripper_left_motor_double_link",
    ),
    // Eight joints from a humanoid's torso: the most the wire carries.
    (
        "erd:talos_data/robots/talos_full_v2.urdf@arm_left_6_link",
        8,
        "arm_left_6_link",
    ),
    (
        "erd:double_pendulum_description/urdf/double_pendulum_continuous.urdf",
        2,
        "link2",
    ),
    (
        "erd:finger_edu_description/robots/finger_edu.urdf",
        3,
        "finger_lower_link",
    ),
    (
        "erd:hextilt_description/urdf/hextilt_flying_arm_5.urdf",
        5,
        "flying_arm_5__link_5",
    ),
];

const STATES: usize = 50;

#[test]
fn the_model_agrees_with_pinocchio_to_1e_9_on_every_arm() {
    let script = workspace_root().join("tests/python/pinocchio_model.py");
    let torqueloop = bin_dir().join("torqueloop");
    let arms: Vec<String> = ARMS
        .iter()
        .map(|(a, _, _)| {
            if a.starts_with("erd:") {
                a.to_string()
            } else {
                workspace_root().join(a).display().to_string()
            }
        })
        .collect();
    let out = python()
        .arg(&script)
        .arg(&torqueloop)
        .arg(STATES.to_string())
        .arg("20261225")
        .args(&arms)
        .output()
        .expect("the tests' Python starts");
    assert!(out.status.success(), "{}", output_text(&out));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["pinocchio"], "4.1.0");
    let checked = report["arms"].as_array().unwrap();
    assert_eq!(checked.len(), ARMS.len());
    for ((name, dof, tip), arm) in ARMS.iter().zip(checked) {
        assert_eq!(arm["dof"], *dof as u64, "{name}");
        assert_eq!(arm["tip"], *tip, "{name}");
        assert_eq!(arm["states"], STATES as u64, "{name}");
        let worst = arm["worst"].as_object().unwrap();
        for quantity in [
            "gravity",
            "mass_matrix",
            "coriolis",
            "inverse_dynamics",
            "regressor",
            "regressor_theta",
            "friction",
            "parameters",
            "damping",
        ] {
            let e = worst[quantity]
                .as_f64()
                .unwrap_or_else(|| panic!("{name}: no {quantity}"));
            assert!(
                e <= 1e-9,
                "{name}: {quantity} differs from Pinocchio by {e:e} (relative)"
            );
        }
    }
}

fn refusal(args: &[&str]) -> String {
    let out = binary("torqueloop").args(args).output().unwrap();
    let text = output_text(&out);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {text}");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    stderr
}

fn erd(path: &str) -> String {
    example_robot_data(path).display().to_string()
}

#[test]
fn bad_robots_get_one_line_and_a_non_zero_exit() {
    let dir = temp_dir("robots");
    let model = |robot: &str, extra: &[&str]| {
        let mut args = vec!["model", "--robot", robot];
        args.extend(extra);
        refusal(&args)
    };
    let missing = model("/nonexistent/arm.urdf", &[]);
    assert!(
        missing.contains("/nonexistent/arm.urdf: cannot read the URDF"),
        "{missing}"
    );

    let malformed = dir.join("malformed.urdf");
    std::fs::write(&malformed, "<robot name=\"x\"><link name=\"a\"></robot>").unwrap();
    let text = model(malformed.to_str().unwrap(), &[]);
    assert!(
        text.contains("malformed.urdf: not a URDF this build can read"),
        "{text}"
    );

    let panda = erd("panda_description/urdf/panda.urdf");
    let text = model(&panda, &[]);
    assert!(
        text.contains("the tree branches at link 'panda_hand'") && text.contains("--tip LINK"),
        "{text}"
    );
    let text = model(&panda, &["--tip", "panda_gripper"]);
    assert!(
        text.contains("has no link named 'panda_gripper'; its links are 'panda_link0'"),
        "{text}"
    );

    let talos = erd("talos_data/robots/talos_full_v2.urdf");
    let text = model(&talos, &["--tip", "gripper_left_base_link"]);
    assert!(
        text.contains("has 9 moving joints") && text.contains("torqueloop carries at most 8"),
        "{text}"
    );

    let paper = std::fs::read_to_string(workspace_root().join("robots/paper-2dof.urdf")).unwrap();
    let not_pd = dir.join("not-pd.urdf");
    std::fs::write(
        &not_pd,
        paper.replacen("ixx=\"0.31038666570576345\"", "ixx=\"-0.3\"", 1),
    )
    .unwrap();
    let text = model(not_pd.to_str().unwrap(), &[]);
    assert!(
        text.contains("link 'upper_arm' has an inertia that is not physical: its inertia tensor is not positive semi-definite"),
        "{text}"
    );

    // A prismatic joint without limits: the model is there, its bounds are not, and it says why.
    let sliding = dir.join("sliding.urdf");
    std::fs::write(
        &sliding,
        paper.replace(
            "<joint name=\"elbow\" type=\"continuous\">",
            "<joint name=\"elbow\" type=\"prismatic\">",
        ),
    )
    .unwrap();
    let out = binary("torqueloop")
        .args(["model", "--json", "--robot"])
        .arg(&sliding)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", output_text(&out));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["joint_details"][1]["kind"], "prismatic");
    assert!(j["bounds"].is_null());
    assert!(
        j["bounds_unavailable"]
            .as_str()
            .unwrap()
            .starts_with("joint 'elbow' is prismatic without finite position limits"),
        "{}",
        j["bounds_unavailable"]
    );

    // States that do not fit the arm.
    let states = dir.join("states.json");
    std::fs::write(&states, r#"[{"q": [0.1, 0.2, 0.3]}]"#).unwrap();
    let paper_path = workspace_root().join("robots/paper-2dof.urdf");
    let text = model(
        paper_path.to_str().unwrap(),
        &["--states", states.to_str().unwrap()],
    );
    assert!(
        text.contains(
            "state 0: q has 3 values; 'paper-2dof' has 2 joints (shoulder, elbow), base to tip"
        ),
        "{text}"
    );
    std::fs::write(&states, r#"{"q": [0.1, 0.2]}"#).unwrap();
    let text = model(
        paper_path.to_str().unwrap(),
        &["--states", states.to_str().unwrap()],
    );
    assert!(text.contains("not a JSON list of states"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_model_of_the_papers_arm_has_its_parameters_and_a_regressor_that_sums_to_its_torque() {
    let dir = temp_dir("robots-model");
    let states = dir.join("states.json");
    std::fs::write(
        &states,
        r#"[{"q": [0.4, -1.1], "dq": [0.7, -0.2], "ddq": [1.5, 3.0]}, {"q": [0, 0]}]"#,
    )
    .unwrap();
    let out = binary("torqueloop")
        .args(["model", "--json", "--robot"])
        .arg(workspace_root().join("robots/paper-2dof.urdf"))
        .arg("--states")
        .arg(&states)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", output_text(&out));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["dof"], 2);
    assert_eq!(j["joints"], serde_json::json!(["shoulder", "elbow"]));
    let theta: Vec<f64> = serde_json::from_value(j["parameters"].clone()).unwrap();
    assert_eq!(theta.len(), 22);
    assert_eq!(j["parameter_names"][0], "upper_arm.m");
    assert_eq!(j["parameter_names"][21], "elbow.damping");
    assert_eq!(&theta[20..], &[2.288, 0.175]);
    for s in j["states"].as_array().unwrap() {
        let y: Vec<Vec<f64>> = serde_json::from_value(s["regressor"].clone()).unwrap();
        let id: Vec<f64> = serde_json::from_value(s["inverse_dynamics"].clone()).unwrap();
        let friction: Vec<f64> = serde_json::from_value(s["friction"].clone()).unwrap();
        for i in 0..2 {
            let y_theta: f64 = y[i].iter().zip(&theta).map(|(a, b)| a * b).sum();
            let want = id[i] + friction[i];
            assert!(
                (y_theta - want).abs() <= 1e-12 * (1.0 + want.abs()),
                "{y_theta} vs {want}"
            );
        }
    }
    // At q = 0 the arm hangs straight down: no gravity torque.
    let g: Vec<f64> = serde_json::from_value(j["states"][1]["gravity"].clone()).unwrap();
    assert!(g.iter().all(|x| x.abs() < 1e-12), "{g:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_bounds_of_properties_1_to_4_are_never_undercut_by_sampling_any_arm() {
    for (arm, _, _) in ARMS {
        let (path, tip) = match arm.split_once('@') {
            Some((p, t)) => (p, Some(t)),
            None => (*arm, None),
        };
        let path = match path.strip_prefix("erd:") {
            Some(rest) => erd(rest),
            None => workspace_root().join(path).display().to_string(),
        };
        let mut cmd = binary("torqueloop");
        cmd.args(["model", "--json", "--samples", "3000", "--robot", &path]);
        if let Some(tip) = tip {
            cmd.args(["--tip", tip]);
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{arm}: {}", output_text(&out));
        let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let (b, s) = (&j["bounds"], &j["bounds"]["sampled"]);
        assert!(b.is_object(), "{arm}: {}", j["bounds_unavailable"]);
        let f = |v: &serde_json::Value| v.as_f64().unwrap();
        assert!(
            f(&b["mu_min"]) <= f(&s["mu_min"]),
            "{arm}: µm {} > sampled {}",
            b["mu_min"],
            s["mu_min"]
        );
        assert!(f(&b["mu_min"]) > 0.0, "{arm}: µm {}", b["mu_min"]);
        assert!(
            f(&b["mu_max"]) >= f(&s["mu_max"]),
            "{arm}: µM {} < sampled {}",
            b["mu_max"],
            s["mu_max"]
        );
        assert!(
            f(&b["k_c"]) >= f(&s["k_c"]),
            "{arm}: kC {} < sampled {}",
            b["k_c"],
            s["k_c"]
        );
        let (bg, sg) = (
            b["gravity"].as_array().unwrap(),
            s["gravity"].as_array().unwrap(),
        );
        // To rounding: a vertical first axis has g_1 ≡ 0 and a bound of 0, which the RNEA
        // evaluates to a few 1e-15.
        let rounding = 1e-12 * (1.0 + bg.iter().map(f).fold(0.0, f64::max));
        for (i, (bound, seen)) in bg.iter().zip(sg).enumerate() {
            assert!(
                f(bound) + rounding >= f(seen),
                "{arm}: Bg{} {bound} < sampled {seen}",
                i + 1
            );
        }
    }
}

/// `torqueloop layout` draws a recording's Foxglove layout for any arm: a pair of panels per
/// joint, titled by the URDF's joint names, θ̂ for its 11 N parameters; without a robot it is
/// the shipped layout of the paper's arm; a robot it cannot read is one line and exit 2.
#[test]
fn the_foxglove_layout_has_a_panel_pair_per_joint_named_by_the_urdf() {
    let ur5 = erd("ur_description/urdf/ur5_robot.urdf");
    let out = torqueloop_system_tests::run(binary("torqueloop").args(["layout", "--robot", &ur5]));
    let layout: serde_json::Value = torqueloop_system_tests::json(&out);
    let config = layout["configById"].as_object().unwrap();
    for (j, name) in (1..=6).zip([
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ]) {
        let title = config[&format!("Plot!torque{j}")]["title"]
            .as_str()
            .unwrap();
        assert!(title.contains(name), "{title}");
        let path = config[&format!("Plot!error{j}")]["paths"][0]["value"]
            .as_str()
            .unwrap();
        assert_eq!(path, format!("/cycle.error[{}]", j - 1));
    }
    assert!(!config.contains_key("Plot!error7"));
    assert_eq!(config["Plot!theta"]["paths"].as_array().unwrap().len(), 66);
    let paper = torqueloop_system_tests::run(binary("torqueloop").arg("layout"));
    let shipped = std::fs::read_to_string(
        torqueloop_system_tests::workspace_root().join("docs/foxglove-layout.json"),
    )
    .unwrap();
    assert_eq!(String::from_utf8_lossy(&paper.stdout), shipped);
    let missing = refusal(&["layout", "--robot", "/nonexistent/arm.urdf"]);
    assert!(missing.contains("/nonexistent/arm.urdf"), "{missing}");
}
