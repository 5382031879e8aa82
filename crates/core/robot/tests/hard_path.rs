//! The hard path on an arm from its URDF allocates nothing: a step of every law (gains from
//! `tune`) and a period of the plant's integration (RK4, four sub-steps), at 2, 6, 7 and 8
//! joints, counted by the processes' own allocator on this thread.

use torqueloop_control::tune::{tune, TuneOptions};
use torqueloop_control::{ControlLaw, Law, LawInput, SinusoidTrajectory, Variant};
use torqueloop_model::{Arm, Vector};
use torqueloop_robot::UrdfArm;
use torqueloop_rt::{AllocationCounts, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// A serial arm of `n` revolute joints, axes alternating z, y, y, z, …, links 0.3 m long and
/// lighter towards the tip, each joint with damping and an effort limit.
fn arm_urdf(n: usize) -> String {
    let mut text = String::from("<robot name=\"serial\"><link name=\"l0\"/>");
    for i in 1..=n {
        let axis = if i % 3 == 1 { "0 0 1" } else { "0 1 0" };
        let mass = 4.0 / i as f64;
        text.push_str(&format!(
            "<joint name=\"j{i}\" type=\"revolute\"><parent link=\"l{p}\"/><child link=\"l{i}\"/>\
             <origin xyz=\"0 0 0.3\" rpy=\"0 0 0\"/><axis xyz=\"{axis}\"/>\
             <limit lower=\"-3\" upper=\"3\" effort=\"{effort}\" velocity=\"3\"/>\
             <dynamics damping=\"2\"/></joint>\
             <link name=\"l{i}\"><inertial><origin xyz=\"0.02 0 0.15\" rpy=\"0 0 0\"/>\
             <mass value=\"{mass}\"/><inertia ixx=\"{ixx}\" ixy=\"0\" ixz=\"0\" iyy=\"{ixx}\" iyz=\"0\" izz=\"{izz}\"/>\
             </inertial></link>",
            p = i - 1,
            effort = 200.0 / i as f64,
            ixx = 0.03 * mass,
            izz = 0.01 * mass,
        ));
    }
    text.push_str("</robot>");
    text
}

/// Every law's step and the plant's period at N joints, 200 cycles each: no allocation.
fn allocates_nothing<const N: usize, const P: usize>(arm: &UrdfArm) {
    let robot = arm.robot::<N, P>().unwrap();
    let limits = Vector::<N>::from_fn(|i, _| arm.joints[i].effort.unwrap());
    let trajectory = SinusoidTrajectory::<N> {
        offset: Vector::<N>::zeros(),
        amplitude: Vector::<N>::repeat(0.2),
        phase: Vector::<N>::zeros(),
        omega: 1.0,
    };
    for variant in Variant::ALL {
        let tuned = tune(
            variant,
            &robot,
            limits,
            &trajectory,
            &TuneOptions::default(),
        );
        let mut law = Law::build(&tuned.spec, robot).unwrap();
        let mut plant = Arm::new(robot, Vector::<N>::zeros(), Vector::<N>::zeros(), 4);
        let before = AllocationCounts::now();
        for k in 0..200 {
            let u = law.step(&LawInput {
                q: plant.position(),
                dq: plant.velocity(),
                desired: trajectory.at(f64::from(k) * 0.0025),
                dt: 0.0025,
            });
            plant.advance(&u, 0.0025);
        }
        let counted = before.elapsed();
        assert_eq!(counted.requests, 0, "{variant} at N = {N}: {counted:?}");
        assert!(plant.position().iter().all(|x| x.is_finite()));
    }
}

#[test]
fn a_law_step_and_a_plant_period_allocate_nothing_at_2_6_7_and_8_joints() {
    for n in [2, 6, 7, 8] {
        let arm = torqueloop_robot::from_text(&arm_urdf(n), None).unwrap();
        assert_eq!(arm.dof(), n);
        torqueloop_robot::with_dof!(n, allocates_nothing(&arm)).unwrap();
    }
}
