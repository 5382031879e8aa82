use super::*;
use torqueloop_model::{Robot, TwoLinkArm, Vector};

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../robots")
        .join(name)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

#[test]
fn the_shipped_paper_urdf_is_the_papers_arm_to_1e_12() {
    let arm = load(&shipped("paper-2dof.urdf"), None).unwrap();
    assert_eq!(arm.joint_names(), ["shoulder", "elbow"]);
    assert_eq!((arm.base.as_str(), arm.tip.as_str()), ("base", "forearm"));
    assert_eq!(arm.torque_limits(None).unwrap(), [150.0, 15.0]);
    let paper = TwoLinkArm::paper();
    let chain = &arm.chain;
    let theta = chain.parameter_vector();
    let mut k = 0.0_f64;
    for _ in 0..500 {
        k += 1.0;
        let q = JointVector::from_fn(|i, _| {
            if i < 2 {
                3.1 * (0.37 * k + i as f64).sin()
            } else {
                0.0
            }
        });
        let dq = JointVector::from_fn(|i, _| {
            if i < 2 {
                4.0 * (0.11 * k - i as f64).cos()
            } else {
                0.0
            }
        });
        let ddq = JointVector::from_fn(|i, _| {
            if i < 2 {
                25.0 * (0.07 * k + 2.0 * i as f64).sin()
            } else {
                0.0
            }
        });
        let v = |x: &JointVector| Vector::<2>::new(x[0], x[1]);
        let (h, h2) = (chain.mass_matrix(&q), paper.inertia(&v(&q)));
        let (c, c2) = (
            chain.coriolis_matrix(&q, &dq),
            paper.coriolis(&v(&q), &v(&dq)),
        );
        let (g, g2) = (chain.gravity(&q), paper.gravity(&v(&q)));
        let yt = chain.regressor(&q, &dq, &ddq) * theta;
        let yt2 = paper.regressor(&v(&q), &v(&dq), &v(&ddq)) * paper.parameters();
        for i in 0..2 {
            assert!(close(g[i], g2[i], 1e-12), "g: {g:?} vs {g2:?}");
            assert!(close(yt[i], yt2[i], 1e-12), "Yθ: {yt:?} vs {yt2:?}");
            for j in 0..2 {
                assert!(close(h[(i, j)], h2[(i, j)], 1e-12), "H: {h:?} vs {h2:?}");
                assert!(close(c[(i, j)], c2[(i, j)], 1e-12), "C: {c:?} vs {c2:?}");
            }
        }
    }
}

/// A three-joint arm: base → (fixed) plate → j1 → l1 → j2 → l2 → j3 → l3 → (fixed) tool, and a
/// camera fixed on l1. `kind3` is the third joint's type.
fn three_joints(kind3: &str) -> String {
    arm_text(kind3, &[])
}

/// [`three_joints`] with the links of `massless` left without an `<inertial>`.
fn arm_text(kind3: &str, massless: &[&str]) -> String {
    let link = |name: &str, m: f64, z: f64| {
        if massless.contains(&name) {
            return format!(r#"<link name="{name}"/>"#);
        }
        format!(
            r#"<link name="{name}"><inertial><origin xyz="0.02 -0.01 {z}" rpy="0.1 0.2 0.3"/><mass value="{m}"/>
               <inertia ixx="0.03" ixy="0.001" ixz="-0.002" iyy="0.04" iyz="0.0005" izz="0.05"/></inertial></link>"#
        )
    };
    let joint = |name: &str, kind: &str, parent: &str, child: &str, xyz: &str, axis: &str| {
        format!(
            r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
               <origin xyz="{xyz}" rpy="0.3 -0.2 0.1"/><axis xyz="{axis}"/>
               <limit lower="-2" upper="2" effort="40" velocity="3"/><dynamics damping="0.5"/></joint>"#
        )
    };
    [
        "<robot name=\"three\">".to_string(),
        "<link name=\"base\"/>".into(),
        link("plate", 3.0, 0.05),
        link("l1", 2.0, 0.2),
        link("camera", 0.3, 0.0),
        link("l2", 1.5, 0.15),
        link("l3", 1.0, 0.1),
        link("tool", 0.4, 0.03),
        joint("plate_fix", "fixed", "base", "plate", "0 0 0.1", "1 0 0"),
        joint("j1", "revolute", "plate", "l1", "0 0 0.2", "0 0 1"),
        joint("camera_fix", "fixed", "l1", "camera", "0.1 0 0.1", "1 0 0"),
        joint("j2", "revolute", "l1", "l2", "0 0.1 0.4", "0 1 0"),
        joint("j3", kind3, "l2", "l3", "0.3 0 0", "0.6 0 0.8"),
        joint("tool_fix", "fixed", "l3", "tool", "0.1 0 0", "1 0 0"),
        "</robot>".into(),
    ]
    .join("\n")
}

fn same_dynamics(a: &SerialChain, b: &SerialChain) {
    assert_eq!(a.dof(), b.dof());
    let n = a.dof();
    for k in 0..20 {
        let s = k as f64;
        let q = JointVector::from_fn(|i, _| {
            if i < n {
                (0.7 * s + i as f64).sin()
            } else {
                0.0
            }
        });
        let dq = JointVector::from_fn(|i, _| {
            if i < n {
                (0.3 * s - i as f64).cos()
            } else {
                0.0
            }
        });
        let ddq = JointVector::from_fn(|i, _| if i < n { 2.0 * (0.2 * s).sin() } else { 0.0 });
        let (ta, tb) = (
            a.inverse_dynamics(&q, &dq, &ddq),
            b.inverse_dynamics(&q, &dq, &ddq),
        );
        assert!(
            (ta - tb).norm() < 1e-12 * (1.0 + tb.norm()),
            "{ta:?} vs {tb:?}"
        );
        assert!((a.mass_matrix(&q) - b.mass_matrix(&q)).norm() < 1e-12);
    }
}

#[test]
fn links_beyond_the_tip_ride_as_payload_at_their_joints_zero() {
    let with_tip = from_text(&three_joints("revolute"), Some("l2")).unwrap();
    let welded = from_text(&three_joints("fixed"), None).unwrap();
    assert_eq!(with_tip.joint_names(), ["j1", "j2"]);
    assert_eq!(with_tip.tip, "l2");
    // Without a tip the single chain ends at the last moving joint's link; what is fixed beyond
    // it is payload.
    assert_eq!(welded.tip, "l2");
    assert_eq!(with_tip.payload, ["camera", "l3", "tool"]);
    same_dynamics(&with_tip.chain, &welded.chain);
    // The whole chain: three joints, the tool and camera as payload, the plate in the base.
    let all = from_text(&three_joints("revolute"), None).unwrap();
    assert_eq!((all.dof(), all.tip.as_str()), (3, "l3"));
    assert_eq!(all.payload, ["camera", "tool"]);
    // Choosing the tool as tip gives the same arm.
    let to_tool = from_text(&three_joints("revolute"), Some("tool")).unwrap();
    same_dynamics(&all.chain, &to_tool.chain);
    assert_eq!(to_tool.payload, ["camera"]);
}

#[test]
fn a_prismatic_joint_is_modelled_and_continuous_joints_have_no_limits() {
    let arm = from_text(&three_joints("prismatic"), None).unwrap();
    assert_eq!(arm.joints[2].kind, JointKind::Prismatic);
    assert_eq!((arm.joints[2].lower, arm.joints[2].upper), (-2.0, 2.0));
    let arm = from_text(&three_joints("continuous"), None).unwrap();
    assert!(arm.joints[2].continuous && arm.joints[2].upper == f64::INFINITY);
    assert_eq!(arm.joints[0].effort, Some(40.0));
    assert_eq!(arm.joints[0].velocity, Some(3.0));
}

fn problem(text: &str, tip: Option<&str>) -> String {
    from_text(text, tip).unwrap_err().to_string()
}

#[test]
fn bad_robots_get_one_line_that_says_what_to_do() {
    let missing = load(Path::new("/nonexistent/arm.urdf"), None)
        .unwrap_err()
        .to_string();
    assert!(
        missing.starts_with("/nonexistent/arm.urdf: cannot read the URDF ("),
        "{missing}"
    );

    let malformed = problem("<robot name=\"x\"><link name=\"a\"></robot>", None);
    assert!(
        malformed.starts_with("not a URDF this build can read ("),
        "{malformed}"
    );

    // A tree that branches: two arms on one base.
    let branching = three_joints("revolute").replace(
        "</robot>",
        r#"<link name="other"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
           <joint name="other_joint" type="revolute"><parent link="plate"/><child link="other"/><axis xyz="0 0 1"/><limit effort="5" velocity="1"/></joint></robot>"#,
    );
    assert_eq!(
        problem(&branching, None),
        "the tree branches at link 'plate' (towards moving joints through 'j1', 'other_joint'); choose the chain \
         with --tip LINK: one of 'camera', 'tool', 'other'"
    );
    assert_eq!(
        from_text(&branching, Some("l3")).unwrap().payload,
        ["camera", "tool"]
    );

    let unknown = problem(&three_joints("revolute"), Some("gripper"));
    assert_eq!(
        unknown,
        "has no link named 'gripper'; its links are 'base', 'plate', 'l1', 'camera', 'l2', 'l3', 'tool'"
    );

    let no_joints = problem(&three_joints("revolute"), Some("plate"));
    assert_eq!(
        no_joints,
        "the chain from 'base' to 'plate' has no moving joint; choose another tip with --tip LINK"
    );

    // Nine joints in a row.
    let mut long = String::from("<robot name=\"long\"><link name=\"l0\"/>");
    for i in 1..=9 {
        long += &format!(
            r#"<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
               <joint name="j{i}" type="revolute"><parent link="l{}"/><child link="l{i}"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit effort="5" velocity="1"/></joint>"#,
            i - 1
        );
    }
    long += "</robot>";
    assert_eq!(
        problem(&long, None),
        "the chain from 'l0' to 'l9' has 9 moving joints ('j1', 'j2', 'j3', 'j4', 'j5', 'j6', 'j7', 'j8', 'j9'); \
         torqueloop carries at most 8: choose a nearer tip with --tip LINK"
    );
    assert_eq!(from_text(&long, Some("l8")).unwrap().dof(), 8);

    let not_pd = three_joints("revolute").replacen("ixx=\"0.03\"", "ixx=\"-0.03\"", 1);
    let text = problem(&not_pd, None);
    assert!(
        text.starts_with("link 'plate' has an inertia that is not physical: its inertia tensor is not positive semi-definite (principal moments -3.006e-2,"),
        "{text}"
    );
    let massless =
        three_joints("revolute").replacen("<mass value=\"3\"/>", "<mass value=\"0\"/>", 1);
    assert_eq!(
        problem(&massless, None),
        "link 'plate' has an inertia that is not physical: it has rotational inertia but no mass; fix its <inertial> \
         (mass > 0 and a physical inertia tensor, or both zero for a massless link)"
    );

    let floating = three_joints("floating");
    assert_eq!(
        problem(&floating, None),
        "joint 'j3' on the chain is floating; torqueloop models revolute, continuous, prismatic and fixed joints"
    );

    let no_effort = three_joints("revolute").replacen("effort=\"40\"", "effort=\"0\"", 2);
    let arm = from_text(&no_effort, None).unwrap();
    assert_eq!(
        arm.torque_limits(None).unwrap_err().to_string(),
        "joint 'j1' has no effort limit (its <limit effort> is missing, zero or infinite); give it one in the URDF"
    );
    assert_eq!(
        arm.torque_limits(Some(&[1.0, 2.0, 3.0])).unwrap(),
        [1.0, 2.0, 3.0]
    );
    assert_eq!(
        arm.torque_limits(Some(&[1.0, 2.0])).unwrap_err().to_string(),
        "2 torque limits are configured for an arm of 3 joints ('j1', 'j2', 'j3'); give one per joint"
    );

    let negative = three_joints("revolute").replacen("damping=\"0.5\"", "damping=\"-0.5\"", 2);
    assert_eq!(
        problem(&negative, None),
        "joint 'j1' has <dynamics damping=\"-0.5\">; viscous friction is zero or positive"
    );
    let twice = three_joints("revolute").replace("name=\"j3\"", "name=\"j2\"");
    assert_eq!(
        problem(&twice, None),
        "two joints are named 'j2'; joint names must be unique"
    );

    // A joint that moves nothing: the last link and the tool without mass.
    let singular = arm_text("revolute", &["l3", "tool"]);
    assert_eq!(
        problem(&singular, None),
        "the mass matrix is singular at q = 0: joint 'j3' moves no mass (nothing beyond it has inertia about its \
         axis); give the links it moves an <inertial>"
    );
}
