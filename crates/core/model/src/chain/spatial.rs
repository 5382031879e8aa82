//! The few pieces of spatial (6-D) algebra the chain algorithms need, in Featherstone's
//! conventions: motions are (angular, linear), forces are (moment, force), and every quantity is
//! expressed in a body's own frame, at its origin.

use nalgebra::{Matrix3, Vector3};

/// A 3-vector of reals.
pub type Vec3 = Vector3<f64>;
/// A 3×3 real matrix.
pub type Mat3 = Matrix3<f64>;

/// A spatial motion vector: angular velocity (or acceleration) and the linear velocity of the
/// point at the frame's origin.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Motion {
    /// ω, rad/s.
    pub angular: Vec3,
    /// v of the frame's origin, m/s.
    pub linear: Vec3,
}

/// A spatial force vector: moment about the frame's origin and force.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Force {
    /// n, N·m.
    pub moment: Vec3,
    /// f, N.
    pub force: Vec3,
}

impl Motion {
    /// The zero motion.
    pub fn zero() -> Self {
        Self::default()
    }

    /// `self × m`: the motion cross product (how `m` changes as seen from a frame moving with
    /// `self`).
    #[inline]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion {
            angular: self.angular.cross(&m.angular),
            linear: self.angular.cross(&m.linear) + self.linear.cross(&m.angular),
        }
    }

    /// `self ×* f`: the force cross product.
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            moment: self.angular.cross(&f.moment) + self.linear.cross(&f.force),
            force: self.angular.cross(&f.force),
        }
    }

    /// `self · f`: the power of a force along this motion.
    #[inline]
    pub fn dot(&self, f: &Force) -> f64 {
        self.angular.dot(&f.moment) + self.linear.dot(&f.force)
    }

    /// `self · k`.
    #[inline]
    pub fn scaled(&self, k: f64) -> Motion {
        Motion {
            angular: self.angular * k,
            linear: self.linear * k,
        }
    }
}

impl std::ops::Add for Motion {
    type Output = Motion;
    #[inline]
    fn add(self, o: Motion) -> Motion {
        Motion {
            angular: self.angular + o.angular,
            linear: self.linear + o.linear,
        }
    }
}

impl std::ops::Add for Force {
    type Output = Force;
    #[inline]
    fn add(self, o: Force) -> Force {
        Force {
            moment: self.moment + o.moment,
            force: self.force + o.force,
        }
    }
}

impl std::ops::AddAssign for Force {
    #[inline]
    fn add_assign(&mut self, o: Force) {
        self.moment += o.moment;
        self.force += o.force;
    }
}

/// Where a child frame sits in its parent: the child's axes in parent coordinates (`rotation`)
/// and the child's origin in parent coordinates (`translation`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// E: a vector in child coordinates is `rotation · v` in parent coordinates.
    pub rotation: Mat3,
    /// p: the child's origin, in parent coordinates.
    pub translation: Vec3,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    /// The child frame coincides with its parent.
    pub fn identity() -> Self {
        Self {
            rotation: Mat3::identity(),
            translation: Vec3::zeros(),
        }
    }

    /// URDF's `<origin xyz rpy>`: the rotation is Rz(yaw) · Ry(pitch) · Rx(roll), fixed axes.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        let (sr, cr) = rpy[0].sin_cos();
        let (sp, cp) = rpy[1].sin_cos();
        let (sy, cy) = rpy[2].sin_cos();
        let rotation = Mat3::new(
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            -sp,
            cp * sr,
            cp * cr,
        );
        Self {
            rotation,
            translation: Vec3::from(xyz),
        }
    }

    /// A rotation by `angle` about the unit `axis` (Rodrigues' formula).
    #[inline]
    pub fn rotation_about(axis: &Vec3, angle: f64) -> Mat3 {
        let (s, c) = angle.sin_cos();
        let k = axis.cross_matrix();
        Mat3::identity() + k * s + k * k * (1.0 - c)
    }

    /// `self ∘ child`: the pose of `child`'s frame (given in this pose's child frame) in this
    /// pose's parent frame.
    #[inline]
    pub fn compose(&self, child: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * child.rotation,
            translation: self.translation + self.rotation * child.translation,
        }
    }

    /// A motion given in parent coordinates, at the parent's origin, expressed in the child frame.
    #[inline]
    pub fn motion_to_child(&self, m: &Motion) -> Motion {
        let back = self.rotation.transpose();
        Motion {
            angular: back * m.angular,
            linear: back * (m.linear - self.translation.cross(&m.angular)),
        }
    }

    /// A force given in the child frame, expressed in parent coordinates about the parent's
    /// origin.
    #[inline]
    pub fn force_to_parent(&self, f: &Force) -> Force {
        let force = self.rotation * f.force;
        Force {
            moment: self.rotation * f.moment + self.translation.cross(&force),
            force,
        }
    }

    /// A body's inertia given in the child frame, expressed in parent coordinates about the
    /// parent's origin. No division by the mass: massless bodies transform too.
    pub fn inertia_to_parent(&self, i: &Inertia) -> Inertia {
        let e = &self.rotation;
        let h = e * i.first_moment;
        let p = self.translation.cross_matrix();
        let hx = h.cross_matrix();
        // I_O' = E I_O Eᵀ − [h']×[p]× − [p]×[h']× − m [p]×², with h' = E h (see the crate docs).
        let rotational = e * i.rotational * e.transpose() - hx * p - p * hx - p * p * i.mass;
        Inertia {
            mass: i.mass,
            first_moment: h + self.translation * i.mass,
            rotational,
        }
    }
}

/// A rigid body's spatial inertia about its frame's origin, by its ten inertial parameters:
/// mass m, first moment h = m·c (c the centre of mass) and the rotational inertia I_O about the
/// origin (symmetric).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertia {
    /// m, kg.
    pub mass: f64,
    /// h = m·c, kg·m.
    pub first_moment: Vec3,
    /// I_O, about the frame's origin, kg·m².
    pub rotational: Mat3,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::zero()
    }
}

/// How many inertial parameters a body has.
pub const BODY_PARAMETERS: usize = 10;

impl Inertia {
    /// No mass at all.
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            first_moment: Vec3::zeros(),
            rotational: Mat3::zeros(),
        }
    }

    /// A body of mass `mass` whose centre of mass sits at `com` with the principal-axes frame
    /// `com_rotation`, and whose inertia about the centre of mass, in that frame, is `at_com`.
    pub fn from_centre_of_mass(mass: f64, com: Vec3, com_rotation: Mat3, at_com: Mat3) -> Self {
        let at_com = com_rotation * at_com * com_rotation.transpose();
        let c = com.cross_matrix();
        Self {
            mass,
            first_moment: com * mass,
            // Parallel axes: I_O = I_c + m (|c|² 1 − c cᵀ) = I_c − m [c]×².
            rotational: at_com - c * c * mass,
        }
    }

    /// The inertia of two bodies rigidly joined, both expressed in the same frame.
    pub fn plus(&self, other: &Inertia) -> Inertia {
        Inertia {
            mass: self.mass + other.mass,
            first_moment: self.first_moment + other.first_moment,
            rotational: self.rotational + other.rotational,
        }
    }

    /// `I · v`: the body's momentum when it moves with `v`.
    #[inline]
    pub fn apply(&self, v: &Motion) -> Force {
        Force {
            moment: self.rotational * v.angular + self.first_moment.cross(&v.linear),
            force: v.linear * self.mass - self.first_moment.cross(&v.angular),
        }
    }

    /// The ten parameters in Pinocchio's order: m, h_x, h_y, h_z, I_xx, I_xy, I_yy, I_xz,
    /// I_yz, I_zz (I about the frame's origin).
    pub fn parameters(&self) -> [f64; BODY_PARAMETERS] {
        let (h, r) = (&self.first_moment, &self.rotational);
        [
            self.mass,
            h.x,
            h.y,
            h.z,
            r[(0, 0)],
            r[(0, 1)],
            r[(1, 1)],
            r[(0, 2)],
            r[(1, 2)],
            r[(2, 2)],
        ]
    }

    /// `f = I a + v ×* (I v)` written as `A(v, a) π` with π the parameters of
    /// [`Inertia::parameters`]: the ten columns of A, each a force.
    pub fn regressor_columns(v: &Motion, a: &Motion) -> [Force; BODY_PARAMETERS] {
        let (w, u) = (&v.angular, &v.linear);
        let (alpha, acc) = (&a.angular, &a.linear);
        let wx = w.cross_matrix();
        let ux = u.cross_matrix();
        // m: only the linear part, m (a + ω × u).
        let mass = Force {
            moment: Vec3::zeros(),
            force: acc + w.cross(u),
        };
        // h: moment (−[a]× − [ω]×[u]× + [u]×[ω]×) h, force ([α]× + [ω]×²) h.
        let h_moment = -acc.cross_matrix() - wx * ux + ux * wx;
        let h_force = alpha.cross_matrix() + wx * wx;
        let h = |k: usize| Force {
            moment: h_moment.column(k).into_owned(),
            force: h_force.column(k).into_owned(),
        };
        // I: moment I α + ω × (I ω), the symmetric I taken entry by entry.
        let sym = |r: usize, c: usize| {
            let mut e = Mat3::zeros();
            e[(r, c)] = 1.0;
            e[(c, r)] = 1.0;
            Force {
                moment: e * alpha + w.cross(&(e * w)),
                force: Vec3::zeros(),
            }
        };
        [
            mass,
            h(0),
            h(1),
            h(2),
            sym(0, 0),
            sym(0, 1),
            sym(1, 1),
            sym(0, 2),
            sym(1, 2),
            sym(2, 2),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body() -> Inertia {
        let rot = Pose::from_xyz_rpy([0.0; 3], [0.3, -0.2, 0.7]).rotation;
        Inertia::from_centre_of_mass(
            2.5,
            Vec3::new(0.1, -0.05, 0.3),
            rot,
            Mat3::from_diagonal(&Vec3::new(0.02, 0.03, 0.04)),
        )
    }

    fn motion(a: [f64; 6]) -> Motion {
        Motion {
            angular: Vec3::new(a[0], a[1], a[2]),
            linear: Vec3::new(a[3], a[4], a[5]),
        }
    }

    #[test]
    fn the_regressor_columns_times_the_parameters_are_the_body_force() {
        let i = body();
        let v = motion([0.3, -1.2, 0.8, 0.5, 0.1, -0.4]);
        let a = motion([-2.0, 0.7, 1.1, 3.0, -9.81, 0.2]);
        let direct = i.apply(&a) + v.cross_force(&i.apply(&v));
        let columns = Inertia::regressor_columns(&v, &a);
        let mut sum = Force::default();
        for (col, p) in columns.iter().zip(i.parameters()) {
            sum += Force {
                moment: col.moment * p,
                force: col.force * p,
            };
        }
        assert!(
            (sum.moment - direct.moment).norm() < 1e-12,
            "{sum:?} vs {direct:?}"
        );
        assert!(
            (sum.force - direct.force).norm() < 1e-12,
            "{sum:?} vs {direct:?}"
        );
    }

    #[test]
    fn an_inertia_moved_to_the_parent_keeps_the_kinetic_energy_and_the_momentum() {
        let i = body();
        let pose = Pose::from_xyz_rpy([0.4, -0.1, 0.25], [-0.5, 0.9, 0.2]);
        let moved = pose.inertia_to_parent(&i);
        // A motion of the parent, seen by the child, carries the same energy through either
        // inertia, and the momentum maps through the force transform.
        let v_parent = motion([0.2, 0.4, -0.6, 1.0, -0.3, 0.5]);
        let v_child = pose.motion_to_child(&v_parent);
        let energy_child = v_child.dot(&i.apply(&v_child));
        let energy_parent = v_parent.dot(&moved.apply(&v_parent));
        assert!((energy_child - energy_parent).abs() < 1e-12);
        let momentum = pose.force_to_parent(&i.apply(&v_child));
        let direct = moved.apply(&v_parent);
        assert!((momentum.moment - direct.moment).norm() < 1e-12);
        assert!((momentum.force - direct.force).norm() < 1e-12);
        // And the centre of mass lands where the pose puts it.
        let com_child = i.first_moment / i.mass;
        let com_parent = moved.first_moment / moved.mass;
        let expected = pose.rotation * com_child + pose.translation;
        assert!((com_parent - expected).norm() < 1e-14);
    }

    #[test]
    fn urdf_rpy_is_yaw_pitch_roll_about_fixed_axes() {
        let p = Pose::from_xyz_rpy([0.0; 3], [0.1, 0.2, 0.3]);
        let rx = Pose::rotation_about(&Vec3::x(), 0.1);
        let ry = Pose::rotation_about(&Vec3::y(), 0.2);
        let rz = Pose::rotation_about(&Vec3::z(), 0.3);
        assert!((p.rotation - rz * ry * rx).norm() < 1e-15);
        assert!((p.rotation * p.rotation.transpose() - Mat3::identity()).norm() < 1e-15);
    }
}
