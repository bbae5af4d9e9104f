//! Robust line fits: total least squares, RANSAC with deterministic sampling, 2-D intersections and the
//! closest point of a 3-D line to a ray. Used by the lidar preprocessing (target 1's scan chords, target 2's
//! two faces, eq. 16's "two regression lines").

use glam::{DVec2, DVec3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A 2-D line `{p : n·p = c}` with `|n| = 1`, fitted through `count` points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Line2 {
    pub point: DVec2,
    pub direction: DVec2,
    pub rms: f64,
    pub count: usize,
}

impl Line2 {
    pub fn normal(&self) -> DVec2 {
        self.direction.perp()
    }
    pub fn distance(&self, p: DVec2) -> f64 {
        (p - self.point).dot(self.normal())
    }
}

/// Total-least-squares line (principal axis) of ≥ 2 points.
pub(crate) fn fit_line2(points: &[DVec2]) -> Option<Line2> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mean = points.iter().copied().sum::<DVec2>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = *p - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    // Principal direction of [[sxx, sxy], [sxy, syy]].
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let direction = DVec2::new(angle.cos(), angle.sin());
    if !direction.is_finite() || (sxx + syy) <= 0.0 {
        return None;
    }
    let normal = direction.perp();
    let ss: f64 = points.iter().map(|p| (*p - mean).dot(normal).powi(2)).sum();
    Some(Line2 {
        point: mean,
        direction,
        rms: (ss / n).sqrt(),
        count: points.len(),
    })
}

/// Grouped RANSAC draws this many times more pairs (same-group pairs are skipped).
const GROUPED_OVERSAMPLING: usize = 2;

/// RANSAC settings.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ransac {
    pub iterations: usize,
    pub inlier_distance: f64,
    pub min_inliers: usize,
    pub seed: u64,
}

/// RANSAC line followed by a least-squares refit on the inliers (twice, re-selecting inliers). Returns the
/// line and the inlier indices. With `groups`, hypotheses come only from pairs in different groups (e.g. two
/// scan layers: a vertical face puts every layer on one line, the ground does not).
pub(crate) fn ransac_line2(
    points: &[DVec2],
    groups: Option<&[u32]>,
    cfg: &Ransac,
) -> Option<(Line2, Vec<usize>)> {
    let n = points.len();
    if n < cfg.min_inliers.max(2) {
        return None;
    }
    // Grouping only constrains a set that has two groups or more.
    let groups = groups.filter(|g| g.iter().any(|x| *x != g[0]));
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut best: Option<(usize, f64, Vec<usize>)> = None;
    let exhaustive = n * (n - 1) / 2 <= cfg.iterations * GROUPED_OVERSAMPLING;
    let mut pairs = Vec::new();
    if exhaustive {
        for i in 0..n {
            for j in i + 1..n {
                pairs.push((i, j));
            }
        }
    } else {
        for _ in 0..cfg.iterations
            * if groups.is_some() {
                GROUPED_OVERSAMPLING
            } else {
                1
            }
        {
            let i = rng.gen_range(0..n);
            let mut j = rng.gen_range(0..n - 1);
            if j >= i {
                j += 1;
            }
            pairs.push((i, j));
        }
    }
    for (i, j) in pairs {
        if groups.is_some_and(|g| g[i] == g[j]) {
            continue;
        }
        let d = points[j] - points[i];
        let len = d.length();
        if len <= 1e-9 {
            continue;
        }
        let normal = (d / len).perp();
        let mut inliers = Vec::new();
        let mut score = 0.0;
        for (k, p) in points.iter().enumerate() {
            let e = (*p - points[i]).dot(normal).abs();
            if e <= cfg.inlier_distance {
                inliers.push(k);
                score += e * e;
            }
        }
        let better = match &best {
            None => true,
            Some((c, s, _)) => inliers.len() > *c || (inliers.len() == *c && score < *s),
        };
        if better {
            best = Some((inliers.len(), score, inliers));
        }
    }
    let (_, _, mut inliers) = best?;
    let mut line = None;
    for _ in 0..2 {
        if inliers.len() < cfg.min_inliers.max(2) {
            return None;
        }
        let sel: Vec<DVec2> = inliers.iter().map(|&k| points[k]).collect();
        let l = fit_line2(&sel)?;
        inliers = (0..n)
            .filter(|&k| l.distance(points[k]).abs() <= cfg.inlier_distance)
            .collect();
        line = Some(l);
    }
    let sel: Vec<DVec2> = inliers.iter().map(|&k| points[k]).collect();
    let l = fit_line2(&sel).or(line)?;
    Some((l, inliers))
}

/// Intersection of two 2-D lines (`None` when nearly parallel).
pub(crate) fn intersect(a: &Line2, b: &Line2) -> Option<DVec2> {
    let denom = a.direction.perp_dot(b.direction);
    if denom.abs() < 1e-9 {
        return None;
    }
    let t = (b.point - a.point).perp_dot(b.direction) / denom;
    Some(a.point + a.direction * t)
}

/// A 3-D line through `point` along unit `direction`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Line3 {
    pub point: DVec3,
    pub direction: DVec3,
}

/// Principal-axis line of ≥ 2 points.
pub(crate) fn fit_line3(points: &[DVec3]) -> Option<Line3> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mean = points.iter().copied().sum::<DVec3>() / n;
    let mut c = nalgebra::Matrix3::<f64>::zeros();
    for p in points {
        let d = *p - mean;
        let v = nalgebra::Vector3::new(d.x, d.y, d.z);
        c += v * v.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(c);
    let imax = eig.eigenvalues.imax();
    let v = eig.eigenvectors.column(imax);
    let direction = DVec3::new(v[0], v[1], v[2]).normalize_or_zero();
    (direction.length() > 0.5).then_some(Line3 {
        point: mean,
        direction,
    })
}

/// The point of `line` closest to the ray `origin + t·dir` (`dir` unit), or `None` when parallel.
pub(crate) fn closest_on_line_to_ray(line: &Line3, origin: DVec3, dir: DVec3) -> Option<DVec3> {
    let w0 = line.point - origin;
    let a = line.direction.dot(line.direction);
    let b = line.direction.dot(dir);
    let c = dir.dot(dir);
    let d = line.direction.dot(w0);
    let e = dir.dot(w0);
    let denom = a * c - b * b;
    if denom.abs() < 1e-12 {
        return None;
    }
    let s = (b * e - c * d) / denom;
    Some(line.point + line.direction * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ransac_ignores_outliers() {
        let mut pts: Vec<DVec2> = (0..40)
            .map(|i| DVec2::new(i as f64 * 0.05, 1.0 + 0.5 * i as f64 * 0.05))
            .collect();
        pts.push(DVec2::new(0.5, 3.0));
        pts.push(DVec2::new(1.0, -2.0));
        pts.push(DVec2::new(1.5, 5.0));
        let cfg = Ransac {
            iterations: 300,
            inlier_distance: 0.01,
            min_inliers: 5,
            seed: 7,
        };
        let (l, inl) = ransac_line2(&pts, None, &cfg).unwrap();
        assert_eq!(inl.len(), 40);
        let slope = l.direction.y / l.direction.x;
        assert!((slope - 0.5).abs() < 1e-9, "{slope}");
        assert!(l.distance(DVec2::new(0.0, 1.0)).abs() < 1e-9);
    }

    #[test]
    fn intersection_of_two_lines() {
        let a = fit_line2(&[DVec2::new(0.0, 0.0), DVec2::new(1.0, 1.0)]).unwrap();
        let b = fit_line2(&[DVec2::new(0.0, 2.0), DVec2::new(2.0, 0.0)]).unwrap();
        let p = intersect(&a, &b).unwrap();
        assert!(p.abs_diff_eq(DVec2::new(1.0, 1.0), 1e-12));
    }

    #[test]
    fn closest_point_of_line_to_ray() {
        let line = Line3 {
            point: DVec3::new(5.0, -1.0, 0.2),
            direction: DVec3::Y,
        };
        let p = closest_on_line_to_ray(&line, DVec3::ZERO, DVec3::new(1.0, 0.1, 0.04).normalize())
            .unwrap();
        assert!((p.y - 0.5).abs() < 1e-9 && (p.x - 5.0).abs() < 1e-12, "{p}");
        let fitted = fit_line3(&[
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(2.0, 2.0, 3.0),
            DVec3::new(4.0, 2.0, 3.0),
        ])
        .unwrap();
        assert!(fitted.direction.x.abs() > 0.999999);
    }
}
