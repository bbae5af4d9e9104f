//! Target 2 as a rigid template (exact method): two flat faces of known width meeting at the apex at the known
//! opening, in the levelled lidar frame. Three parameters — apex `(x, y)` and heading `θ` (the direction the V
//! opens towards, the object's +x axis) — fitted to every layer's returns by Levenberg–Marquardt with
//! point-to-segment residuals and a Huber loss, started from the two-line intersection. A face whose line fit
//! is pulled by stray or mixed-edge returns cannot tilt on its own: the faces share the apex and the
//! opening, so the apex (eq. 16's p_c*) is fixed by both faces at once.

use glam::DVec2;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::lines::Line2;
use super::lm::{self, Model};
use crate::rig::VCornerTarget;

/// Returns farther than this many inlier bands from the started template are left out of the first fit.
pub(crate) const TEMPLATE_GATE_BANDS: f64 = 2.0;
/// After each fit, returns farther than this many inlier bands from the fitted template are left out.
pub(crate) const TEMPLATE_REFIT_GATE_BANDS: f64 = 1.0;
/// Rounds of fit-then-reselect.
pub(crate) const TEMPLATE_ROUNDS: usize = 3;
/// The Huber threshold is at least this (noise-free data has σ = 0), metres.
pub(crate) const TEMPLATE_MIN_HUBER_M: f64 = 0.002;
/// The template needs this many returns.
pub(crate) const TEMPLATE_MIN_POINTS: usize = 8;

/// The template fit of one placement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VTemplateFit {
    pub apex_levelled: [f64; 2],
    /// Direction the V opens towards (from the apex to the sensor side), levelled frame, degrees.
    pub heading_deg: f64,
    /// RMS point-to-segment distance of the inliers, metres.
    pub rms_m: f64,
    pub inliers: usize,
    pub converged: bool,
}

/// Point-to-template residuals: per return the signed distance to the nearer face's line and the overshoot
/// beyond that face's ends (together the point-to-segment distance), each through a Huber loss.
pub(crate) struct VTemplateModel {
    pub points: Vec<DVec2>,
    pub half_opening: f64,
    pub face_width: f64,
    /// Huber threshold, metres.
    pub huber: f64,
}

/// One face's unit direction (from the apex along the face) and unit normal at heading `theta`.
fn face_axes(theta: f64, half: f64, side: f64) -> (DVec2, DVec2) {
    let phi = theta + std::f64::consts::PI - side * half;
    let u = DVec2::new(phi.cos(), phi.sin());
    (u, u.perp())
}

/// Raw residuals `[perp, over]` of `p` against the nearer face and their gradients w.r.t. `(x, y, θ)`.
fn raw(m: &VTemplateModel, x: &DVector<f64>, p: DVec2) -> ([f64; 2], [[f64; 3]; 2]) {
    let apex = DVec2::new(x[0], x[1]);
    let d = p - apex;
    let mut best: Option<(f64, [f64; 2], [[f64; 3]; 2])> = None;
    for side in [1.0, -1.0] {
        let (u, n) = face_axes(x[2], m.half_opening, side);
        let (t, s) = (d.dot(u), d.dot(n));
        // ∂t = (−u, s), ∂s = (−n, −t) with respect to (apex, θ).
        let dt = [-u.x, -u.y, s];
        let ds = [-n.x, -n.y, -t];
        let (over, dover) = if t > m.face_width {
            (t - m.face_width, dt)
        } else if t < 0.0 {
            (-t, dt.map(|v| -v))
        } else {
            (0.0, [0.0; 3])
        };
        let cost = s * s + over * over;
        if best.as_ref().is_none_or(|b| cost < b.0) {
            best = Some((cost, [s, over], [ds, dover]));
        }
    }
    let (_, r, g) = best.unwrap_or((0.0, [0.0; 2], [[0.0; 3]; 2]));
    (r, g)
}

/// Huber as a residual: `ρ(r) = ½ r'²`, returns `(r', dr'/dr)`.
fn huber(r: f64, k: f64) -> (f64, f64) {
    let a = r.abs();
    if a <= k {
        (r, 1.0)
    } else {
        let rp = (2.0 * k * a - k * k).sqrt();
        (r.signum() * rp, k / rp)
    }
}

impl VTemplateModel {
    /// Unrobust point-to-segment distance of `p` to the template at `x`.
    pub fn distance(&self, x: &DVector<f64>, p: DVec2) -> f64 {
        let (r, _) = raw(self, x, p);
        r[0].hypot(r[1])
    }
}

impl Model for VTemplateModel {
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut out = DVector::zeros(2 * self.points.len());
        for (i, p) in self.points.iter().enumerate() {
            let (r, _) = raw(self, x, *p);
            for c in 0..2 {
                out[2 * i + c] = huber(r[c], self.huber).0;
            }
        }
        out
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(2 * self.points.len(), 3);
        for (i, p) in self.points.iter().enumerate() {
            let (r, g) = raw(self, x, *p);
            for c in 0..2 {
                let w = huber(r[c], self.huber).1;
                for k in 0..3 {
                    j[(2 * i + c, k)] = w * g[c][k];
                }
            }
        }
        j
    }
}

/// Heading of the V from its two face lines and their apex: the faces run away from the apex towards their
/// returns' centroids, and the V opens the opposite way of their bisector.
pub(crate) fn heading_from_lines(first: &Line2, second: &Line2, apex: DVec2) -> Option<f64> {
    let away = |l: &Line2| {
        let s = (l.point - apex).dot(l.direction);
        if s >= 0.0 {
            l.direction
        } else {
            -l.direction
        }
    };
    let axis = -(away(first) + away(second));
    (axis.length() > 1e-9).then(|| axis.y.atan2(axis.x))
}

/// Fit the template to `points` (levelled frame, all layers) from `apex0` and `heading0`. `band` is the
/// preprocessing's inlier band (a few range-noise σ), `sigma` the Huber threshold.
pub(crate) fn fit_v_template(
    points: &[DVec2],
    dims: &VCornerTarget,
    apex0: DVec2,
    heading0: f64,
    band: f64,
    sigma: f64,
) -> Option<VTemplateFit> {
    let mut model = VTemplateModel {
        points: Vec::new(),
        half_opening: 0.5 * dims.opening_deg.to_radians(),
        face_width: dims.face_width_m,
        huber: sigma.max(TEMPLATE_MIN_HUBER_M),
    };
    let mut x = DVector::from_vec(vec![apex0.x, apex0.y, heading0]);
    let mut gate = TEMPLATE_GATE_BANDS * band;
    let mut converged = false;
    for _ in 0..TEMPLATE_ROUNDS {
        model.points = points
            .iter()
            .copied()
            .filter(|p| model.distance(&x, *p) <= gate)
            .collect();
        if model.points.len() < TEMPLATE_MIN_POINTS {
            return None;
        }
        let out = lm::solve(&model, x.clone());
        if !out.x.iter().all(|v| v.is_finite()) {
            return None;
        }
        converged = out.summary.converged;
        x = out.x;
        gate = TEMPLATE_REFIT_GATE_BANDS * band;
    }
    let ss: f64 = model
        .points
        .iter()
        .map(|p| model.distance(&x, *p).powi(2))
        .sum();
    let heading = (x[2].sin()).atan2(x[2].cos());
    Some(VTemplateFit {
        apex_levelled: [x[0], x[1]],
        heading_deg: heading.to_degrees(),
        rms_m: (ss / model.points.len() as f64).sqrt(),
        inliers: model.points.len(),
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn dims() -> VCornerTarget {
        VCornerTarget {
            face_width_m: 1.0,
            height_m: 1.0,
            opening_deg: 90.0,
            nir_reflectivity: 0.5,
            base_color: [0.5; 3],
        }
    }

    /// Returns on both faces of a V at `apex`, heading `theta`, with uniform noise of ±`noise` across the face.
    fn v_points(apex: DVec2, theta: f64, noise: f64, seed: u64) -> Vec<DVec2> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let half = 45f64.to_radians();
        let mut out = Vec::new();
        for side in [1.0, -1.0] {
            let (u, n) = face_axes(theta, half, side);
            for k in 0..40 {
                let t = 0.02 + 0.96 * k as f64 / 39.0;
                out.push(apex + u * t + n * rng.gen_range(-noise..=noise));
            }
        }
        out
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = VTemplateModel {
            // Points on, beside, beyond and behind the faces, some beyond the Huber threshold.
            points: vec![
                DVec2::new(-0.5, 0.6),
                DVec2::new(-0.3, -0.25),
                DVec2::new(-1.0, 0.9),
                DVec2::new(0.1, 0.05),
                DVec2::new(-0.2, 0.5),
                DVec2::new(-0.6, -0.9),
            ],
            half_opening: 45f64.to_radians(),
            face_width: 1.0,
            huber: 0.03,
        };
        let x = DVector::from_vec(vec![0.02, -0.01, 0.07]);
        let j = m.jacobian(&x);
        let h = 1e-7;
        for k in 0..3 {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[k] += h;
            xm[k] -= h;
            let fd = (m.residuals(&xp) - m.residuals(&xm)) / (2.0 * h);
            for r in 0..j.nrows() {
                assert!(
                    (fd[r] - j[(r, k)]).abs() < 1e-5,
                    "row {r} param {k}: fd {} vs analytic {}",
                    fd[r],
                    j[(r, k)]
                );
            }
        }
    }

    #[test]
    fn recovers_the_apex_from_a_displaced_start() {
        let apex = DVec2::new(10.0, 3.0);
        let theta = 3.0;
        let pts = v_points(apex, theta, 0.02, 7);
        let fit = fit_v_template(
            &pts,
            &dims(),
            apex + DVec2::new(0.05, -0.04),
            theta + 0.03,
            0.1,
            0.03,
        )
        .unwrap();
        assert!(fit.converged);
        assert!(
            DVec2::from_array(fit.apex_levelled).distance(apex) < 0.01,
            "{fit:?}"
        );
        assert!(
            (fit.heading_deg.to_radians() - theta).abs() < 0.01,
            "{fit:?}"
        );
        assert_eq!(fit.inliers, pts.len());
    }

    #[test]
    fn outliers_beside_one_face_do_not_tilt_it() {
        let apex = DVec2::new(8.0, -2.0);
        let theta = std::f64::consts::PI + 0.2;
        let mut pts = v_points(apex, theta, 0.01, 3);
        // A cluster of stray returns 6 cm off one face (inside the first gate), and far clutter.
        let (u, n) = face_axes(theta, 45f64.to_radians(), 1.0);
        for k in 0..10 {
            pts.push(apex + u * (0.6 + 0.03 * k as f64) + n * 0.06);
        }
        pts.push(apex + DVec2::new(2.0, 2.0));
        let fit = fit_v_template(&pts, &dims(), apex, theta, 0.1, 0.01).unwrap();
        assert!(
            DVec2::from_array(fit.apex_levelled).distance(apex) < 0.01,
            "{fit:?}"
        );
        assert!(fit.inliers < pts.len());
    }

    #[test]
    fn heading_points_away_from_the_faces() {
        let apex = DVec2::new(5.0, 0.0);
        // Faces running from the apex towards +x ± y: the V opens towards −x.
        let l = |d: DVec2| Line2 {
            point: apex + d * 0.5,
            direction: -d,
            rms: 0.0,
            count: 10,
        };
        let a = DVec2::new(1.0, 1.0).normalize();
        let b = DVec2::new(1.0, -1.0).normalize();
        let h = heading_from_lines(&l(a), &l(b), apex).unwrap();
        assert!((h.abs() - std::f64::consts::PI).abs() < 1e-9, "{h}");
    }
}
