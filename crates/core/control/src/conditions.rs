//! The paper's conditions checker: every inequality a law's parameters must satisfy against the
//! plant's bounds, each with both sides and its margin.
//!
//! Bounded adaptive laws (Sections 4–6): (16a) |θj| < Maj, (16b) BΘa_gi < Ti, (16c)
//! BΘa_Di < Ti, the form's own (25), (27) or (29), Assumptions 1 and 2, and ε < εM of (11) — a
//! warning only, since (11) is sufficient, not necessary (Remark 3). BΘa_gi = Σj BG_ij Maj and
//! BΘa_Di = Σj BY_ij Maj, as Section 6 takes them.
//!
//! Exact-parameter laws (Proposition 1, Appendix A): (32), (34) or (36) with
//! B_Di = Σj BY_ij |θj| (Property 6b with z = θ), which is what (8) needs.
//!
//! De99: a non-empty projection box holding θ̂(0) (and θ when known), and its torque bound
//! KPi + KDi + Σj BY_ij max(|θjm|, |θjM|) < Ti.

use crate::law::{Form, LawSpec, Variant};
use crate::saturation::{SaturationKind, SaturationVector};
use nalgebra::{SMatrix, SVector};
use std::fmt;
use torqueloop_model::{ModelBounds, MotionBounds, Robot};

type Vector<const N: usize> = SVector<f64, N>;

/// What the plant and the trajectory impose, as the checker needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantLimits<const N: usize, const P: usize> {
    /// T_i, the input bounds.
    pub torque_limit: Vector<N>,
    /// Properties 1–4.
    pub model: ModelBounds<N>,
    /// Assumption 2's Bdv and Bda of the desired trajectory.
    pub motion: MotionBounds,
    /// θ where known (needed for (16a) and the exact forms).
    pub theta: Option<Vector<P>>,
    /// BY_ij (Property 6b) for this motion.
    pub regressor_bounds: SMatrix<f64, N, P>,
    /// BG_ij (Property 6a).
    pub gravity_regressor_bounds: SMatrix<f64, N, P>,
}

impl<const N: usize, const P: usize> PlantLimits<N, P> {
    /// The limits of `robot` driven within `torque_limit` along a motion bounded by `motion`.
    pub fn of<R: Robot<N, P>>(robot: &R, torque_limit: Vector<N>, motion: MotionBounds) -> Self {
        Self {
            torque_limit,
            model: robot.bounds(),
            motion,
            theta: Some(robot.parameters()),
            regressor_bounds: robot.regressor_bounds(&motion),
            gravity_regressor_bounds: robot.gravity_regressor_bounds(),
        }
    }
}

/// What a failed check does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// The law is refused.
    Refuse,
    /// Reported; the law still runs.
    Warn,
}

/// `<` or `≤`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Relation {
    /// Strict.
    Less,
    /// Non-strict.
    LessEq,
}

impl Relation {
    fn holds(self, lhs: f64, rhs: f64) -> bool {
        match self {
            Relation::Less => lhs < rhs,
            Relation::LessEq => lhs <= rhs,
        }
    }

    fn symbol(self) -> &'static str {
        match self {
            Relation::Less => "<",
            Relation::LessEq => "≤",
        }
    }
}

/// One inequality (or requirement) and its outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    /// The paper's label: "16a", "16b", "16c", "25", "27", "29", "32", "34", "36", "11",
    /// "A1", "A2", "De99", or a requirement's name ("gains", "sa", "sP", "s0", "box").
    pub id: &'static str,
    /// The inequality in symbols, with its joint or parameter index.
    pub text: String,
    /// Left side, where the check is an inequality.
    pub lhs: Option<f64>,
    /// Right side, where the check is an inequality.
    pub rhs: Option<f64>,
    /// `<` or `≤`.
    pub relation: Relation,
    /// Whether it holds.
    pub holds: bool,
    /// What failing does.
    pub severity: Severity,
}

impl Check {
    /// rhs − lhs: how much room is left (negative when it fails).
    pub fn margin(&self) -> Option<f64> {
        Some(self.rhs? - self.lhs?)
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let label = if self.id.chars().next().is_some_and(|c| c.is_ascii_digit()) {
            format!("({})", self.id)
        } else {
            self.id.to_owned()
        };
        match (self.lhs, self.rhs) {
            (Some(l), Some(r)) => write!(
                f,
                "{label} {}: {l:.6} {} {r:.6} {} (margin {:+.6})",
                self.text,
                self.relation.symbol(),
                if self.holds { "holds" } else { "fails" },
                r - l
            ),
            _ => write!(
                f,
                "{label} {}: {}",
                self.text,
                if self.holds { "holds" } else { "fails" }
            ),
        }
    }
}

/// Every check of one law against one plant.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionReport<const N: usize> {
    /// The law checked.
    pub variant: Variant,
    /// The checks, in the paper's order.
    pub checks: Vec<Check>,
    /// BΘa_gi (bounded adaptive laws).
    pub b_g: Option<Vector<N>>,
    /// BΘa_Di (adaptive), B_Di (exact) or De99's compensation bound.
    pub b_d: Option<Vector<N>>,
    /// εM of (11) (bounded adaptive laws).
    pub epsilon_max: Option<f64>,
}

impl<const N: usize> ConditionReport<N> {
    /// The checks that refuse the law.
    pub fn refusals(&self) -> impl Iterator<Item = &Check> {
        self.checks
            .iter()
            .filter(|c| !c.holds && c.severity == Severity::Refuse)
    }

    /// The failed checks that only warn.
    pub fn warnings(&self) -> impl Iterator<Item = &Check> {
        self.checks
            .iter()
            .filter(|c| !c.holds && c.severity == Severity::Warn)
    }

    /// Whether the law may run.
    pub fn accepted(&self) -> bool {
        self.refusals().next().is_none()
    }

    /// `Ok(self)` if accepted, else the refusal naming every failed inequality.
    pub fn into_result(self) -> Result<Self, ConditionsRefused> {
        if self.accepted() {
            Ok(self)
        } else {
            Err(ConditionsRefused {
                variant: self.variant,
                failed: self.refusals().cloned().collect(),
            })
        }
    }
}

/// A law refused by the checker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ConditionsRefused {
    /// The law refused.
    pub variant: Variant,
    /// The failed checks.
    pub failed: Vec<Check>,
}

impl fmt::Display for ConditionsRefused {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} refused: the paper's conditions do not hold for these parameters",
            self.variant.title()
        )?;
        for c in &self.failed {
            write!(f, "\n  {c}")?;
        }
        write!(
            f,
            "\n  change the gains or saturation bounds so that every listed inequality holds"
        )
    }
}

struct Checks {
    list: Vec<Check>,
}

impl Checks {
    fn ineq(
        &mut self,
        id: &'static str,
        text: String,
        lhs: f64,
        relation: Relation,
        rhs: f64,
        severity: Severity,
    ) {
        let holds = relation.holds(lhs, rhs);
        self.list.push(Check {
            id,
            text,
            lhs: Some(lhs),
            rhs: Some(rhs),
            relation,
            holds,
            severity,
        });
    }

    fn require(&mut self, id: &'static str, text: String, holds: bool) {
        self.list.push(Check {
            id,
            text,
            lhs: None,
            rhs: None,
            relation: Relation::Less,
            holds,
            severity: Severity::Refuse,
        });
    }

    fn positive<const K: usize>(&mut self, name: &str, v: &Vector<K>) {
        for (i, &x) in v.iter().enumerate() {
            if !(x.is_finite() && x > 0.0) {
                self.require(
                    "gains",
                    format!("{name}{} = {x} must be positive", i + 1),
                    false,
                );
            }
        }
    }
}

fn assumptions<const N: usize, const P: usize>(c: &mut Checks, plant: &PlantLimits<N, P>) {
    for i in 0..N {
        c.ineq(
            "A1",
            format!("Assumption 1, Bg{0} < T{0}", i + 1),
            plant.model.gravity[i],
            Relation::Less,
            plant.torque_limit[i],
            Severity::Refuse,
        );
    }
    c.ineq(
        "A2",
        "Assumption 2, Bdv < fm / kC".to_owned(),
        plant.motion.velocity,
        Relation::Less,
        plant.model.f_min / plant.model.k_c,
        Severity::Refuse,
    );
}

fn saturation_structure<const N: usize, const P: usize>(
    c: &mut Checks,
    spec: &LawSpec<N, P>,
    form: Form,
) {
    let p = spec.sat_p.kind;
    c.require(
        "sP",
        format!("sP must be continuously differentiable (is {p})"),
        p != SaturationKind::Hard,
    );
    if spec.variant.is_exact() {
        return;
    }
    let a = spec.sat_a.kind;
    c.require(
        "sa",
        format!("sa must be strictly increasing, so that sa⁻¹ exists (is {a})"),
        a != SaturationKind::Hard,
    );
    if form == Form::Spd {
        c.require(
            "sP",
            format!("SPD+ needs a strictly increasing sP (is {p})"),
            p != SaturationKind::Hard,
        );
    }
}

/// (11): εM = min(ε1, ε2), ε1 = √(µm / (µM² βP)), ε2 = (fm − kC Bdv) / (βM + ((fM + κ)/2 + kC Bdv)²),
/// βP = maxi σ'PiM kPi, βM = kC BP + µM βP, BP = ‖MP‖, κ = maxi σ'iM kDi (37).
pub fn epsilon_max<const N: usize, const P: usize>(
    spec: &LawSpec<N, P>,
    plant: &PlantLimits<N, P>,
    sat_p: &SaturationVector<N>,
    kappa_slopes: &Vector<N>,
) -> f64 {
    let m = &plant.model;
    let beta_p = (0..N)
        .map(|i| sat_p.get(i).derivative_bound() * spec.kp[i])
        .fold(0.0, f64::max);
    let b_p = sat_p.bounds().norm();
    let beta_m = m.k_c * b_p + m.mu_max * beta_p;
    let kappa = (0..N)
        .map(|i| kappa_slopes[i] * spec.kd[i])
        .fold(0.0, f64::max);
    let bdv = plant.motion.velocity;
    let eps1 = (m.mu_min / (m.mu_max * m.mu_max * beta_p)).sqrt();
    let cross = 0.5 * (m.f_max + kappa) + m.k_c * bdv;
    let eps2 = (m.f_min - m.k_c * bdv) / (beta_m + cross * cross);
    eps1.min(eps2)
}

/// Checks `spec` against `plant`. Never panics; a parameter set that cannot even be built
/// (a saturation with a non-positive bound, say) comes back as failed requirements.
pub fn check<const N: usize, const P: usize>(
    spec: &LawSpec<N, P>,
    plant: &PlantLimits<N, P>,
) -> ConditionReport<N> {
    let mut c = Checks { list: Vec::new() };
    assumptions(&mut c, plant);
    let t = &plant.torque_limit;
    let by = &plant.regressor_bounds;
    let mut report = ConditionReport {
        variant: spec.variant,
        checks: Vec::new(),
        b_g: None,
        b_d: None,
        epsilon_max: None,
    };

    let Some(form) = spec.variant.form() else {
        check_de99(&mut c, spec, plant, &mut report);
        report.checks = c.list;
        return report;
    };

    c.positive("kP", &spec.kp);
    c.positive("kD", &spec.kd);
    saturation_structure(&mut c, spec, form);
    let sat_p = match spec.sat_p.build() {
        Ok(s) => Some(s),
        Err(e) => {
            c.require("sP", format!("sP: {e}"), false);
            None
        }
    };
    let mp = spec.sat_p.bound;

    // The compensation bound: Θa from Ma for the adaptive laws, θ itself for the exact ones.
    let b_d = if spec.variant.is_exact() {
        match plant.theta {
            Some(theta) => Some(by * theta.abs()),
            None => {
                c.require(
                    "theta",
                    "an exact-parameter law needs the plant's θ".to_owned(),
                    false,
                );
                None
            }
        }
    } else {
        c.positive("γ", &spec.gamma);
        if !(spec.epsilon.is_finite() && spec.epsilon > 0.0) {
            c.require(
                "gains",
                format!("ε = {} must be positive", spec.epsilon),
                false,
            );
        }
        let ma = spec.sat_a.bound;
        if let Err(e) = spec.sat_a.build() {
            c.require("sa", format!("sa: {e}"), false);
        }
        if let Some(theta) = plant.theta {
            for j in 0..P {
                c.ineq(
                    "16a",
                    format!("|θ{0}| < Ma{0}", j + 1),
                    theta[j].abs(),
                    Relation::Less,
                    ma[j],
                    Severity::Refuse,
                );
            }
        }
        let b_g = plant.gravity_regressor_bounds * ma;
        for i in 0..N {
            c.ineq(
                "16b",
                format!("BΘa_g{0} < T{0}", i + 1),
                b_g[i],
                Relation::Less,
                t[i],
                Severity::Refuse,
            );
        }
        let b_d = by * ma;
        for i in 0..N {
            c.ineq(
                "16c",
                format!("BΘa_D{0} < T{0}", i + 1),
                b_d[i],
                Relation::Less,
                t[i],
                Severity::Refuse,
            );
        }
        report.b_g = Some(b_g);
        Some(b_d)
    };

    if let Some(b_d) = b_d {
        let exact = spec.variant.is_exact();
        let bd = if exact { "B_D" } else { "BΘa_D" };
        match form {
            Form::SpSd => {
                let md = spec.sat_d.bound;
                if let Err(e) = spec.sat_d.build() {
                    c.require("sD", format!("sD: {e}"), false);
                }
                for i in 0..N {
                    c.ineq(
                        if exact { "32" } else { "25" },
                        format!("MP{0} + MD{0} < T{0} − {bd}{0}", i + 1),
                        mp[i] + md[i],
                        Relation::Less,
                        t[i] - b_d[i],
                        Severity::Refuse,
                    );
                }
            }
            Form::Spd => {
                for i in 0..N {
                    c.ineq(
                        if exact { "34" } else { "27" },
                        format!("MP{0} ≤ T{0} − {bd}{0}", i + 1),
                        mp[i],
                        if exact {
                            Relation::Less
                        } else {
                            Relation::LessEq
                        },
                        t[i] - b_d[i],
                        Severity::Refuse,
                    );
                }
            }
            Form::Spdhc => {
                let id = if exact { "36" } else { "29" };
                match spec.sat_0.build() {
                    Ok(s0) => {
                        for i in 0..N {
                            let m0 = s0.get(i).bound();
                            match s0.get(i).linear_limit() {
                                Some(l0) => {
                                    c.ineq(
                                        id,
                                        format!("{bd}{0} + MP{0} < L0{0}", i + 1),
                                        b_d[i] + mp[i],
                                        Relation::Less,
                                        l0,
                                        Severity::Refuse,
                                    );
                                    c.ineq(
                                        id,
                                        format!("L0{0} ≤ M0{0}", i + 1),
                                        l0,
                                        Relation::LessEq,
                                        m0,
                                        Severity::Refuse,
                                    );
                                }
                                None => c.require(
                                    "s0",
                                    format!(
                                        "s0{} must be a linear saturation (hard or linear-tanh), is {}",
                                        i + 1,
                                        s0.get(i).kind()
                                    ),
                                    false,
                                ),
                            }
                            c.ineq(
                                id,
                                format!("M0{0} < T{0}", i + 1),
                                m0,
                                Relation::Less,
                                t[i],
                                Severity::Refuse,
                            );
                        }
                    }
                    Err(e) => c.require("s0", format!("s0: {e}"), false),
                }
            }
        }
        report.b_d = Some(b_d);
    }

    if !spec.variant.is_exact() {
        if let Some(sat_p) = sat_p {
            let slopes = match form {
                Form::SpSd => match spec.sat_d.build() {
                    Ok(s) => Vector::<N>::from_fn(|i, _| s.get(i).derivative_bound()),
                    Err(_) => Vector::<N>::repeat(1.0),
                },
                Form::Spd => Vector::<N>::from_fn(|i, _| sat_p.get(i).derivative_bound()),
                Form::Spdhc => match spec.sat_0.build() {
                    Ok(s) => Vector::<N>::from_fn(|i, _| s.get(i).derivative_bound()),
                    Err(_) => Vector::<N>::repeat(1.0),
                },
            };
            let eps_m = epsilon_max(spec, plant, &sat_p, &slopes);
            c.ineq(
                "11",
                "ε < εM = min(ε1, ε2) (sufficient, not necessary)".to_owned(),
                spec.epsilon,
                Relation::Less,
                eps_m,
                Severity::Warn,
            );
            report.epsilon_max = Some(eps_m);
        }
    }
    report.checks = c.list;
    report
}

fn check_de99<const N: usize, const P: usize>(
    c: &mut Checks,
    spec: &LawSpec<N, P>,
    plant: &PlantLimits<N, P>,
    report: &mut ConditionReport<N>,
) {
    c.positive("kP", &spec.kp);
    c.positive("kD", &spec.kd);
    c.positive("λP", &spec.lambda_p);
    c.positive("λD", &spec.lambda_d);
    c.positive("γ", &spec.gamma);
    if !(spec.epsilon.is_finite() && spec.epsilon > 0.0) {
        c.require(
            "gains",
            format!("ε = {} must be positive", spec.epsilon),
            false,
        );
    }
    let (lo, hi) = (&spec.theta_min, &spec.theta_max);
    for j in 0..P {
        c.ineq(
            "box",
            format!("θ{0}m < θ{0}M", j + 1),
            lo[j],
            Relation::Less,
            hi[j],
            Severity::Refuse,
        );
        let t0 = spec.theta_hat0[j];
        c.require(
            "box",
            format!(
                "θ̂{0}(0) = {t0} inside [θ{0}m, θ{0}M] = [{1}, {2}]",
                j + 1,
                lo[j],
                hi[j]
            ),
            lo[j] <= t0 && t0 <= hi[j],
        );
        if let Some(theta) = plant.theta {
            c.require(
                "box",
                format!(
                    "θ{0} = {1} inside [θ{0}m, θ{0}M] = [{2}, {3}]",
                    j + 1,
                    theta[j],
                    lo[j],
                    hi[j]
                ),
                lo[j] <= theta[j] && theta[j] <= hi[j],
            );
        }
    }
    let extent = Vector::<P>::from_fn(|j, _| lo[j].abs().max(hi[j].abs()));
    let b_d = plant.regressor_bounds * extent;
    for i in 0..N {
        c.ineq(
            "De99",
            format!(
                "kP{0} + kD{0} + BΘ_D{0} < T{0} (De99's torque bound)",
                i + 1
            ),
            spec.kp[i] + spec.kd[i] + b_d[i],
            Relation::Less,
            plant.torque_limit[i],
            Severity::Refuse,
        );
    }
    report.b_d = Some(b_d);
}
