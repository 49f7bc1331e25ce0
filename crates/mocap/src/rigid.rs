//! Rigid poses and the least-squares fit of a marker triangle to its layout.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{MocapError, RigidBody};

/// A rigid transform `p_parent = R · p_child + t` (mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation matrix, row-major.
    pub rotation: [[f64; 3]; 3],
    /// Translation, mm.
    pub translation_mm: [f64; 3],
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Self::from_parts(&Matrix3::identity(), &Vector3::zeros())
    }

    pub(crate) fn from_parts(r: &Matrix3<f64>, t: &Vector3<f64>) -> Self {
        let mut rotation = [[0.0; 3]; 3];
        for (i, row) in rotation.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = r[(i, j)];
            }
        }
        Self {
            rotation,
            translation_mm: [t.x, t.y, t.z],
        }
    }

    pub(crate) fn r(&self) -> Matrix3<f64> {
        let m = &self.rotation;
        Matrix3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        )
    }

    pub(crate) fn t(&self) -> Vector3<f64> {
        Vector3::from(self.translation_mm)
    }

    /// Map a point from the child frame into the parent frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.r() * Vector3::from(p) + self.t();
        [q.x, q.y, q.z]
    }

    /// The inverse transform (parent → child).
    pub fn inverse(&self) -> Self {
        let rt = self.r().transpose();
        Self::from_parts(&rt, &(-(rt * self.t())))
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Self {
        let r = self.r() * other.r();
        let t = self.r() * other.t() + self.t();
        Self::from_parts(&r, &t)
    }
}

/// Area of a triangle, mm².
pub(crate) fn triangle_area(p: &[[f64; 3]; 3]) -> f64 {
    let a = Vector3::from(p[1]) - Vector3::from(p[0]);
    let b = Vector3::from(p[2]) - Vector3::from(p[0]);
    0.5 * a.cross(&b).norm()
}

/// Smallest triangle area accepted for a layout or a measurement, mm².
pub(crate) const MIN_TRIANGLE_AREA_MM2: f64 = 25.0;

/// Refuse a nearly collinear triangle.
pub(crate) fn check_triangle(body: RigidBody, tri: &[[f64; 3]; 3]) -> Result<(), MocapError> {
    let area = triangle_area(tri);
    if crate::at_most(MIN_TRIANGLE_AREA_MM2, area) {
        Ok(())
    } else {
        Err(MocapError::DegenerateTriangle {
            body,
            area_mm2: area,
            min_mm2: MIN_TRIANGLE_AREA_MM2,
        })
    }
}

/// Check that measured inter-marker distances match the layout within `tolerance_mm`.
pub(crate) fn check_rigid(
    body: RigidBody,
    names: &[&str; 3],
    layout: &[[f64; 3]; 3],
    measured: &[[f64; 3]; 3],
    tolerance_mm: f64,
) -> Result<(), MocapError> {
    check_triangle(body, layout)?;
    for (i, j) in [(0usize, 1usize), (0, 2), (1, 2)] {
        let expected = (Vector3::from(layout[i]) - Vector3::from(layout[j])).norm();
        let got = (Vector3::from(measured[i]) - Vector3::from(measured[j])).norm();
        if (expected - got).abs() > tolerance_mm {
            return Err(MocapError::NonRigid {
                body,
                first: names[i].to_owned(),
                second: names[j].to_owned(),
                expected_mm: expected,
                measured_mm: got,
                tolerance_mm,
            });
        }
    }
    Ok(())
}

/// Least-squares rigid fit (Kabsch): the pose mapping `layout` (child frame) onto `measured`
/// (parent frame). Both triangles must be non-degenerate.
pub(crate) fn fit_pose(
    body: RigidBody,
    layout: &[[f64; 3]; 3],
    measured: &[[f64; 3]; 3],
) -> Result<Pose, MocapError> {
    check_triangle(body, layout)?;
    check_triangle(body, measured)?;
    let a: Vec<Vector3<f64>> = layout.iter().map(|p| Vector3::from(*p)).collect();
    let b: Vec<Vector3<f64>> = measured.iter().map(|p| Vector3::from(*p)).collect();
    let ca = a.iter().sum::<Vector3<f64>>() / 3.0;
    let cb = b.iter().sum::<Vector3<f64>>() / 3.0;
    let mut h = Matrix3::zeros();
    for (pa, pb) in a.iter().zip(&b) {
        h += (pa - ca) * (pb - cb).transpose();
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(MocapError::DegenerateTriangle {
            body,
            area_mm2: 0.0,
            min_mm2: MIN_TRIANGLE_AREA_MM2,
        });
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    let r = v * fix * u.transpose();
    let t = cb - r * ca;
    Ok(Pose::from_parts(&r, &t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn kabsch_recovers_a_pose() {
        let layout = [[0.0, -30.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 40.0]];
        let rot = Rotation3::from_euler_angles(0.3, -1.1, 2.0);
        let truth = Pose::from_parts(rot.matrix(), &Vector3::new(100.0, -50.0, 20.0));
        let measured = [
            truth.apply(layout[0]),
            truth.apply(layout[1]),
            truth.apply(layout[2]),
        ];
        let fit = fit_pose(RigidBody::Mount, &layout, &measured).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                assert!((fit.rotation[i][j] - truth.rotation[i][j]).abs() < 1e-12);
            }
            assert!((fit.translation_mm[i] - truth.translation_mm[i]).abs() < 1e-9);
        }
        let back = fit.inverse().compose(&fit);
        let p = back.apply([1.0, 2.0, 3.0]);
        assert!((p[0] - 1.0).abs() < 1e-12 && (p[2] - 3.0).abs() < 1e-12);
    }

    #[test]
    fn collinear_triangle_is_refused() {
        let layout = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]];
        assert!(matches!(
            fit_pose(RigidBody::Base, &layout, &layout),
            Err(MocapError::DegenerateTriangle { .. })
        ));
    }

    #[test]
    fn stretched_triangle_is_not_rigid() {
        let layout = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]];
        let measured = [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0], [0.0, 10.0, 0.0]];
        let err = check_rigid(
            RigidBody::Mount,
            &["mount_1", "mount_2", "mount_3"],
            &layout,
            &measured,
            1.0,
        )
        .unwrap_err();
        assert!(
            matches!(err, MocapError::NonRigid { ref first, ref second, .. } if first == "mount_1" && second == "mount_2")
        );
    }
}
