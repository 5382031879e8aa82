//! An arm from its URDF: torqueloop's one way in for a robot.
//!
//! [`load`] reads a URDF (with `urdf-rs`) and makes the serial chain from the base link to a tip
//! link — the one given, or the end of the URDF's single chain — into a
//! [`SerialChain`]:
//!
//! - revolute and continuous joints turn, prismatic joints slide; each is one joint of the arm;
//! - fixed joints are merged: a link fixed to a moving one is part of its body;
//! - links off the chain, and every link beyond the tip, ride rigidly on the chain link they hang
//!   from, with their joints at zero position (a gripper's fingers, a tool, a camera): payload;
//! - links before the first moving joint are the fixed base and do not enter the dynamics;
//! - a `<mimic>` joint on the chain is an independent joint of the arm, and `<dynamics
//!   friction>` (Coulomb) is not part of the model: the plant's Coulomb friction is configured
//!   apart, as a disturbance the laws do not model.
//!
//! What it refuses, each with one line naming what was wrong and what to do: a file it cannot
//! read, XML that is not a URDF, a tree that branches when no tip is given, a tip that is not a
//! link, more than [`MAX_DOF`] joints, floating or planar joints on the chain, a link whose
//! inertia is not physical (not positive semi-definite, or against the triangle inequality), and an arm whose mass matrix is singular.
#![forbid(unsafe_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, SymmetricEigen};
use torqueloop_model::chain::spatial::{Inertia, Pose, Vec3};
use torqueloop_model::chain::{
    BoundsError, ChainBounds, ChainError, ChainJoint, ChainRobot, ChainRobotError, JointKind,
    JointVector, SerialChain, MAX_DOF, STANDARD_GRAVITY,
};

/// A joint of the arm as the URDF names and limits it.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSpec {
    /// The URDF joint name.
    pub name: String,
    /// The link it moves.
    pub link: String,
    /// Revolute (rad) or prismatic (m).
    pub kind: JointKind,
    /// A revolute joint without position limits.
    pub continuous: bool,
    /// The lower position limit (−∞ when there is none).
    pub lower: f64,
    /// The upper position limit (+∞ when there is none).
    pub upper: f64,
    /// The effort limit (N·m or N), `None` when the URDF gives none (missing, zero or infinite).
    pub effort: Option<f64>,
    /// The velocity limit, `None` when the URDF gives none.
    pub velocity: Option<f64>,
}

/// An arm made from a URDF.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfArm {
    /// The URDF's robot name.
    pub name: String,
    /// The base link (the tree's root).
    pub base: String,
    /// The tip link: the end of the chain.
    pub tip: String,
    /// The arm's joints, base to tip.
    pub joints: Vec<JointSpec>,
    /// The links that ride on the chain as payload (off the chain or beyond the tip).
    pub payload: Vec<String>,
    /// The dynamics.
    pub chain: SerialChain,
}

/// Why a URDF cannot be an arm.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", path.display())]
pub struct RobotError {
    /// The URDF file (or `<text>` for a string).
    pub path: PathBuf,
    /// What is wrong with it.
    pub problem: Problem,
}

/// What is wrong with a URDF.
#[derive(Debug, thiserror::Error)]
pub enum Problem {
    /// The file cannot be read.
    #[error("cannot read the URDF ({0}); give the path of a URDF file")]
    Read(std::io::Error),
    /// The XML is not a URDF.
    #[error("not a URDF this build can read ({0})")]
    Malformed(String),
    /// Not one tree.
    #[error("{0}")]
    Tree(String),
    /// The tree branches and no tip was given.
    #[error(
        "the tree branches at link '{link}' (towards moving joints through {}); choose the chain with --tip LINK: one of {}",
        quoted(branches),
        quoted(tips)
    )]
    Branching {
        /// Where it branches.
        link: String,
        /// The joints that lead to moving parts from there.
        branches: Vec<String>,
        /// The end links one could choose.
        tips: Vec<String>,
    },
    /// The tip is not a link of the URDF.
    #[error("has no link named '{tip}'; its links are {}", quoted(links))]
    UnknownTip {
        /// The tip asked for.
        tip: String,
        /// The links it has.
        links: Vec<String>,
    },
    /// More moving joints than the wire carries.
    #[error(
        "the chain from '{base}' to '{tip}' has {} moving joints ({}); torqueloop carries at most {MAX_DOF}: choose a nearer tip with --tip LINK",
        joints.len(),
        quoted(joints)
    )]
    TooManyJoints {
        /// The base link.
        base: String,
        /// The tip link.
        tip: String,
        /// The moving joints on the chain.
        joints: Vec<String>,
    },
    /// The chain has no moving joint.
    #[error("the chain from '{base}' to '{tip}' has no moving joint; choose another tip with --tip LINK")]
    NoJoints {
        /// The base link.
        base: String,
        /// The tip link.
        tip: String,
    },
    /// A joint type the model does not have, on the chain.
    #[error("joint '{joint}' on the chain is {kind}; torqueloop models revolute, continuous, prismatic and fixed joints")]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// Its URDF type.
        kind: String,
    },
    /// A link's inertial is not physical.
    #[error("link '{link}' has an inertia that is not physical: {why}; fix its <inertial> (mass > 0 and a physical inertia tensor, or both zero for a massless link)")]
    Inertia {
        /// The link.
        link: String,
        /// What is wrong.
        why: String,
    },
    /// A joint's axis is not a direction.
    #[error("joint '{0}' has an axis that is not a direction (zero length or not finite); give <axis xyz> a direction")]
    Axis(String),
    /// A value that is not finite.
    #[error("joint '{0}' has a value that is not finite in its origin, its dynamics or its child's inertial")]
    NotFinite(String),
    /// The mass matrix is singular.
    #[error("the mass matrix is singular at q = 0: joint '{0}' moves no mass (nothing beyond it has inertia about its axis); give the links it moves an <inertial>")]
    Singular(String),
    /// A joint has no effort limit and none is configured.
    #[error("joint '{0}' has no effort limit (its <limit effort> is missing, zero or infinite); give it one in the URDF")]
    MissingEffort(String),
    /// A negative viscous friction coefficient.
    #[error(
        "joint '{joint}' has <dynamics damping=\"{value}\">; viscous friction is zero or positive"
    )]
    Damping {
        /// The joint.
        joint: String,
        /// Its damping.
        value: f64,
    },
    /// A prismatic joint without finite limits: no bound of gravity (Property 4).
    #[error("joint '{0}' is prismatic without finite position limits: the lever arm of the joints before it, and so the gravity torque (Property 4), has no bound; give it <limit lower upper>")]
    UnboundedStroke(String),
    /// Configured torque limits that do not fit the arm.
    #[error("{0}")]
    TorqueLimits(String),
    /// Configured damping that does not fit the arm.
    #[error("{0}")]
    DampingSet(String),
    /// The arm asked for as a robot of another joint count (a caller's mistake).
    #[error("{0}")]
    Size(String),
}

fn quoted(names: &[String]) -> String {
    const SHOWN: usize = 12;
    let mut text: Vec<String> = names.iter().take(SHOWN).map(|n| format!("'{n}'")).collect();
    if names.len() > SHOWN {
        text.push(format!("and {} more", names.len() - SHOWN));
    }
    text.join(", ")
}

/// Reads the URDF at `path` and makes the arm from its base to `tip` (or its single chain).
pub fn load(path: &Path, tip: Option<&str>) -> Result<UrdfArm, RobotError> {
    let at = |problem| RobotError {
        path: path.to_path_buf(),
        problem,
    };
    let text = std::fs::read_to_string(path).map_err(|e| at(Problem::Read(e)))?;
    from_text(&text, tip).map_err(at)
}

/// Makes the arm from URDF text.
pub fn from_text(text: &str, tip: Option<&str>) -> Result<UrdfArm, Problem> {
    let urdf = urdf_rs::read_from_string(text)
        .map_err(|e| Problem::Malformed(one_line(&e.to_string())))?;
    Tree::new(&urdf)?.arm(&urdf, tip)
}

fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

impl UrdfArm {
    /// The number of joints.
    pub fn dof(&self) -> usize {
        self.chain.dof()
    }

    /// The joint names, base to tip.
    pub fn joint_names(&self) -> Vec<String> {
        self.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// The torque limits T_i: `configured` when given (one per joint, each finite and positive),
    /// else the URDF's effort limits, which must then all be there.
    pub fn torque_limits(&self, configured: Option<&[f64]>) -> Result<Vec<f64>, Problem> {
        if let Some(limits) = configured {
            if limits.len() != self.dof() {
                return Err(Problem::TorqueLimits(format!(
                    "{} torque limits are configured for an arm of {} joints ({}); give one per joint",
                    limits.len(),
                    self.dof(),
                    quoted(&self.joint_names())
                )));
            }
            if let Some((i, t)) = limits
                .iter()
                .enumerate()
                .find(|(_, t)| !(t.is_finite() && **t > 0.0))
            {
                return Err(Problem::TorqueLimits(format!(
                    "the torque limit of joint '{}' is {t}; a torque limit is a positive number (N·m)",
                    self.joints[i].name
                )));
            }
            return Ok(limits.to_vec());
        }
        self.joints
            .iter()
            .map(|j| {
                j.effort
                    .ok_or_else(|| Problem::MissingEffort(j.name.clone()))
            })
            .collect()
    }
}

impl UrdfArm {
    /// Sets every joint's viscous friction F_ii (what the URDF's `<dynamics damping>` said, or
    /// did not): `damping` holds one value per joint, or one for all, each from 0 to 1e4.
    pub fn set_damping(&mut self, damping: &[f64]) -> Result<(), Problem> {
        let dof = self.dof();
        let all: Vec<f64> = match damping.len() {
            1 => vec![damping[0]; dof],
            n if n == dof => damping.to_vec(),
            n => {
                return Err(Problem::DampingSet(format!(
                    "{n} damping values for an arm of {dof} joints ({}); give one per joint, or one for all",
                    quoted(&self.joint_names())
                )))
            }
        };
        if let Some((j, f)) = self
            .joints
            .iter()
            .zip(&all)
            .find(|(_, f)| !(0.0..=1e4).contains(*f))
        {
            return Err(Problem::DampingSet(format!(
                "joint '{}' would have {f}; viscous friction is from 0 to 1e4 N·m·s/rad",
                j.name
            )));
        }
        let joints: Vec<ChainJoint> = self
            .chain
            .joints()
            .iter()
            .zip(&all)
            .map(|(joint, &f)| ChainJoint {
                damping: f,
                ..*joint
            })
            .collect();
        self.chain = SerialChain::new(&joints, self.chain.gravity_vector())
            .map_err(|e| Problem::DampingSet(e.to_string()))?;
        Ok(())
    }

    /// The largest |q| of each joint within its limits: a prismatic joint's stroke, which the
    /// bounds need.
    fn strokes(&self) -> [f64; MAX_DOF] {
        let mut stroke = [0.0; MAX_DOF];
        for (s, j) in stroke.iter_mut().zip(&self.joints) {
            *s = j.lower.abs().max(j.upper.abs());
        }
        stroke
    }

    fn named(&self, e: BoundsError) -> Problem {
        match e {
            BoundsError::UnboundedStroke(i) => {
                Problem::UnboundedStroke(self.joints[i].name.clone())
            }
        }
    }

    /// The bounds of Properties 1–4 ([`SerialChain::bounds`], with the joints' limits).
    pub fn bounds(&self) -> Result<ChainBounds, Problem> {
        self.chain
            .bounds(&self.strokes())
            .map_err(|e| self.named(e))
    }
}

impl UrdfArm {
    /// The arm as a [`Robot`](torqueloop_model::Robot) of `N` joints and `P = 11 N` parameters,
    /// its bounds computed once; `N` must be [`UrdfArm::dof`] (see [`with_dof!`]).
    pub fn robot<const N: usize, const P: usize>(&self) -> Result<ChainRobot<N, P>, Problem> {
        ChainRobot::new(self.chain, &self.strokes()).map_err(|e| match e {
            ChainRobotError::Bounds(e) => self.named(e),
            size @ ChainRobotError::Size { .. } => Problem::Size(size.to_string()),
        })
    }
}

/// Calls `f::<N, P>(args…)` for the arm's joint count `dof` (1 to [`MAX_DOF`]), `P = 11 N`: the
/// one place a run-time joint count becomes the compile-time sizes the laws and the checker are
/// written in. Evaluates to `None` for a count outside 1–8.
#[macro_export]
macro_rules! with_dof {
    ($dof:expr, $f:ident ( $($arg:expr),* $(,)? )) => {
        match $dof {
            1 => Some($f::<1, 11>($($arg),*)),
            2 => Some($f::<2, 22>($($arg),*)),
            3 => Some($f::<3, 33>($($arg),*)),
            4 => Some($f::<4, 44>($($arg),*)),
            5 => Some($f::<5, 55>($($arg),*)),
            6 => Some($f::<6, 66>($($arg),*)),
            7 => Some($f::<7, 77>($($arg),*)),
            8 => Some($f::<8, 88>($($arg),*)),
            _ => None,
        }
    };
}

/// Deterministic random states of an arm, for sampling and benchmarks: a xorshift generator
/// (varied, reproducible, not for anything statistical).
#[derive(Debug, Clone)]
pub struct StateSampler(u64);

impl StateSampler {
    /// A sampler from a non-zero seed.
    pub fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }

    /// A number in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }

    /// Joint positions within each joint's limits ([−π, π] where it has none).
    pub fn positions(&mut self, arm: &UrdfArm) -> JointVector {
        let mut q = JointVector::zeros();
        for (x, j) in q.iter_mut().zip(&arm.joints) {
            let (lo, hi) = if j.lower.is_finite() && j.upper.is_finite() {
                (j.lower, j.upper)
            } else {
                (-std::f64::consts::PI, std::f64::consts::PI)
            };
            *x = self.uniform(lo, hi);
        }
        q
    }

    /// `dof` entries in [−scale, scale], the rest zero.
    pub fn vector(&mut self, dof: usize, scale: f64) -> JointVector {
        let mut v = JointVector::zeros();
        for x in v.iter_mut().take(dof) {
            *x = self.uniform(-scale, scale);
        }
        v
    }
}

/// The URDF as a tree: who is whose parent.
struct Tree<'a> {
    root: &'a str,
    links: HashMap<&'a str, &'a urdf_rs::Link>,
    /// The joint whose child a link is.
    parent_joint: HashMap<&'a str, &'a urdf_rs::Joint>,
    /// A link's child joints, in the file's order.
    child_joints: HashMap<&'a str, Vec<&'a urdf_rs::Joint>>,
    link_names: Vec<String>,
}

fn moves(joint: &urdf_rs::Joint) -> bool {
    !matches!(joint.joint_type, urdf_rs::JointType::Fixed)
}

fn origin(pose: &urdf_rs::Pose) -> Pose {
    Pose::from_xyz_rpy(pose.xyz.0, pose.rpy.0)
}

impl<'a> Tree<'a> {
    fn new(urdf: &'a urdf_rs::Robot) -> Result<Self, Problem> {
        let mut links = HashMap::new();
        for link in &urdf.links {
            if links.insert(link.name.as_str(), link).is_some() {
                return Err(Problem::Tree(format!(
                    "two links are named '{}'; link names must be unique",
                    link.name
                )));
            }
        }
        if links.is_empty() {
            return Err(Problem::Tree("has no link".into()));
        }
        let mut joint_names = std::collections::HashSet::new();
        for joint in &urdf.joints {
            if !joint_names.insert(joint.name.as_str()) {
                return Err(Problem::Tree(format!(
                    "two joints are named '{}'; joint names must be unique",
                    joint.name
                )));
            }
        }
        let mut parent_joint = HashMap::new();
        let mut child_joints: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        for joint in &urdf.joints {
            for end in [&joint.parent.link, &joint.child.link] {
                if !links.contains_key(end.as_str()) {
                    return Err(Problem::Tree(format!(
                        "joint '{}' names link '{end}', which the URDF does not have",
                        joint.name
                    )));
                }
            }
            if let Some(other) = parent_joint.insert(joint.child.link.as_str(), joint) {
                return Err(Problem::Tree(format!(
                    "link '{}' is the child of two joints ('{}' and '{}'); a URDF is a tree",
                    joint.child.link, other.name, joint.name
                )));
            }
            child_joints
                .entry(joint.parent.link.as_str())
                .or_default()
                .push(joint);
        }
        let roots: Vec<&str> = urdf
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|l| !parent_joint.contains_key(l))
            .collect();
        let root = match roots.as_slice() {
            [root] => *root,
            [] => {
                return Err(Problem::Tree(
                    "has no root link (its joints form a loop)".into(),
                ))
            }
            many => {
                return Err(Problem::Tree(format!(
                    "has {} root links ({}); a URDF is one tree: join them with fixed joints",
                    many.len(),
                    quoted(&many.iter().map(|s| s.to_string()).collect::<Vec<_>>())
                )))
            }
        };
        Ok(Self {
            root,
            links,
            parent_joint,
            child_joints,
            link_names: urdf.links.iter().map(|l| l.name.clone()).collect(),
        })
    }

    fn children(&self, link: &str) -> &[&'a urdf_rs::Joint] {
        self.child_joints.get(link).map_or(&[], Vec::as_slice)
    }

    /// Whether a moving joint is at or below `joint`.
    fn leads_to_motion(&self, joint: &urdf_rs::Joint) -> bool {
        moves(joint)
            || self
                .children(&joint.child.link)
                .iter()
                .any(|j| self.leads_to_motion(j))
    }

    /// The links with no child: where a chain may end.
    fn leaves(&self, below: &str) -> Vec<String> {
        let mut out = Vec::new();
        let mut stack = vec![below];
        while let Some(link) = stack.pop() {
            let children = self.children(link);
            if children.is_empty() {
                out.push(link.to_string());
            }
            stack.extend(children.iter().rev().map(|j| j.child.link.as_str()));
        }
        out
    }

    /// The joints from the root to `tip`, or down the single chain.
    fn path(&self, tip: Option<&str>) -> Result<Vec<&'a urdf_rs::Joint>, Problem> {
        let mut path = Vec::new();
        match tip {
            Some(tip) => {
                if !self.links.contains_key(tip) {
                    return Err(Problem::UnknownTip {
                        tip: tip.to_string(),
                        links: self.link_names.clone(),
                    });
                }
                let mut link = tip;
                while let Some(joint) = self.parent_joint.get(link) {
                    path.push(*joint);
                    link = joint.parent.link.as_str();
                    if path.len() > self.parent_joint.len() {
                        return Err(Problem::Tree("its joints form a loop".into()));
                    }
                }
                path.reverse();
            }
            None => {
                let mut link = self.root;
                loop {
                    let onward: Vec<&urdf_rs::Joint> = self
                        .children(link)
                        .iter()
                        .copied()
                        .filter(|j| self.leads_to_motion(j))
                        .collect();
                    match onward.as_slice() {
                        [] => break,
                        [joint] => {
                            path.push(*joint);
                            link = joint.child.link.as_str();
                        }
                        many => {
                            return Err(Problem::Branching {
                                link: link.to_string(),
                                branches: many.iter().map(|j| j.name.clone()).collect(),
                                tips: self.leaves(self.root),
                            })
                        }
                    }
                }
            }
        }
        Ok(path)
    }

    /// A link's inertia in its own frame, checked.
    fn link_inertia(&self, link: &str) -> Result<Inertia, Problem> {
        let inertial = &self.links[link].inertial;
        let (m, i) = (inertial.mass.value, &inertial.inertia);
        let tensor = Matrix3::new(
            i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
        );
        let bad = |why: String| Problem::Inertia {
            link: link.to_string(),
            why,
        };
        if !m.is_finite() || tensor.iter().any(|x| !x.is_finite()) {
            return Err(bad("a value is not finite".into()));
        }
        if m < 0.0 {
            return Err(bad(format!("its mass is {m}")));
        }
        if m == 0.0 {
            if tensor.iter().any(|&x| x != 0.0) {
                return Err(bad("it has rotational inertia but no mass".into()));
            }
            return Ok(Inertia::zero());
        }
        // Principal moments ≥ 0, each at most the sum of the other two: what a body of real
        // matter has. A point mass (all zero) or a thin rod (one zero) is allowed, as many
        // published URDFs have them; a joint that moves nothing at all is caught later, as a
        // singular mass matrix.
        let mut eigen: Vec<f64> = SymmetricEigen::new(tensor)
            .eigenvalues
            .iter()
            .copied()
            .collect();
        eigen.sort_by(f64::total_cmp);
        let slack = 1e-9 * eigen[2].abs().max(f64::MIN_POSITIVE);
        if eigen[0] < -slack {
            return Err(bad(format!(
                "its inertia tensor is not positive semi-definite (principal moments {:.3e}, {:.3e}, {:.3e})",
                eigen[0], eigen[1], eigen[2]
            )));
        }
        if eigen[2] > eigen[0] + eigen[1] + slack {
            return Err(bad(format!(
                "its principal moments {:.3e}, {:.3e}, {:.3e} break the triangle inequality (the largest exceeds the sum of the other two)",
                eigen[0], eigen[1], eigen[2]
            )));
        }
        let com = origin(&inertial.origin);
        Ok(Inertia::from_centre_of_mass(
            m,
            com.translation,
            com.rotation,
            tensor,
        ))
    }

    /// The inertia of `link` and everything hanging below it (joints at zero) except
    /// `except`, in `link`'s frame; the links added go into `payload`.
    fn rigid_subtree(
        &self,
        link: &str,
        except: Option<&str>,
        payload: &mut Vec<String>,
    ) -> Result<Inertia, Problem> {
        let mut total = self.link_inertia(link)?;
        for joint in self.children(link) {
            if Some(joint.name.as_str()) == except {
                continue;
            }
            payload.push(joint.child.link.clone());
            let below = self.rigid_subtree(&joint.child.link, None, payload)?;
            total = total.plus(&origin(&joint.origin).inertia_to_parent(&below));
        }
        Ok(total)
    }

    fn arm(&self, urdf: &urdf_rs::Robot, tip: Option<&str>) -> Result<UrdfArm, Problem> {
        let path = self.path(tip)?;
        let tip_link = path
            .last()
            .map_or(self.root, |j| j.child.link.as_str())
            .to_string();
        if path.iter().filter(|j| moves(j)).count() == 0 {
            return Err(Problem::NoJoints {
                base: self.root.to_string(),
                tip: tip_link,
            });
        }
        let moving: Vec<String> = path
            .iter()
            .filter(|j| moves(j))
            .map(|j| j.name.clone())
            .collect();
        if moving.len() > MAX_DOF {
            return Err(Problem::TooManyJoints {
                base: self.root.to_string(),
                tip: tip_link,
                joints: moving,
            });
        }
        let mut joints: Vec<ChainJoint> = Vec::new();
        let mut specs = Vec::new();
        let mut payload = Vec::new();
        // The fixed transform from the current body's frame to the link being walked.
        let mut since_body = Pose::identity();
        for (k, joint) in path.iter().enumerate() {
            let next_on_path = path.get(k + 1).map(|j| j.name.as_str());
            let kind = match joint.joint_type {
                urdf_rs::JointType::Fixed => None,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    Some(JointKind::Revolute)
                }
                urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
                ref other => {
                    return Err(Problem::UnsupportedJoint {
                        joint: joint.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                    })
                }
            };
            // The link this joint leads to, with whatever hangs off it besides the chain.
            let mut hanging = Vec::new();
            let link = self.rigid_subtree(&joint.child.link, next_on_path, &mut hanging)?;
            match kind {
                None => {
                    since_body = since_body.compose(&origin(&joint.origin));
                    // Before the first moving joint it is the fixed base, which does not move.
                    if let Some(body) = joints.last_mut() {
                        body.body = body.body.plus(&since_body.inertia_to_parent(&link));
                        payload.extend(hanging);
                    }
                }
                Some(kind) => {
                    let axis = Vec3::from(joint.axis.xyz.0);
                    if !axis.norm().is_finite() || axis.norm() <= 1e-12 {
                        return Err(Problem::Axis(joint.name.clone()));
                    }
                    let damping = joint.dynamics.as_ref().map_or(0.0, |d| d.damping);
                    if damping < 0.0 {
                        return Err(Problem::Damping {
                            joint: joint.name.clone(),
                            value: damping,
                        });
                    }
                    joints.push(ChainJoint {
                        kind,
                        axis,
                        origin: since_body.compose(&origin(&joint.origin)),
                        body: link,
                        damping,
                    });
                    since_body = Pose::identity();
                    payload.extend(hanging);
                    specs.push(spec(joint, kind));
                }
            }
        }
        let chain = SerialChain::new(&joints, Vec3::new(0.0, 0.0, -STANDARD_GRAVITY)).map_err(
            |e| match e {
                ChainError::BadAxis(i) => Problem::Axis(specs[i].name.clone()),
                ChainError::NotFinite(i) => Problem::NotFinite(specs[i].name.clone()),
                other => Problem::Tree(other.to_string()),
            },
        )?;
        check_mass_matrix(&chain, &specs)?;
        Ok(UrdfArm {
            name: urdf.name.clone(),
            base: self.root.to_string(),
            tip: tip_link,
            joints: specs,
            payload,
            chain,
        })
    }
}

fn spec(joint: &urdf_rs::Joint, kind: JointKind) -> JointSpec {
    let continuous = matches!(joint.joint_type, urdf_rs::JointType::Continuous);
    let limit = &joint.limit;
    let bounded = |x: f64| (x.is_finite() && x > 0.0).then_some(x);
    let (lower, upper) = if continuous
        || !(limit.lower.is_finite() && limit.upper.is_finite())
        || limit.lower >= limit.upper
    {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        (limit.lower, limit.upper)
    };
    JointSpec {
        name: joint.name.clone(),
        link: joint.child.link.clone(),
        kind,
        continuous,
        lower,
        upper,
        effort: bounded(limit.effort),
        velocity: bounded(limit.velocity),
    }
}

/// Property 1 needs H(q) positive definite: a joint whose bodies have no inertia about its
/// axis makes it singular everywhere. Checked at q = 0, naming the first such joint.
fn check_mass_matrix(chain: &SerialChain, specs: &[JointSpec]) -> Result<(), Problem> {
    let zero = JointVector::zeros();
    let h = chain.mass_matrix(&zero);
    let scale = (0..chain.dof()).map(|i| h[(i, i)]).fold(0.0, f64::max);
    if let Some(i) =
        (0..chain.dof()).find(|&i| h[(i, i)].is_nan() || h[(i, i)] <= 1e-12 * scale.max(1e-300))
    {
        return Err(Problem::Singular(specs[i].name.clone()));
    }
    if chain.forward_dynamics(&zero, &zero, &zero).is_none() {
        return Err(Problem::Singular(specs[chain.dof() - 1].name.clone()));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
