//! The paper's own numbers (Tables 1–3), re-computed: pins ERRATA.md's findings.

use glam::{DMat3, DVec3};
use rigcal::geometry::{rot_x, rot_y};
use rigcal::scenario::TriangleTarget;
use rigcal::solve::lidar_tilt::{self, eq9_alpha, PaperTiltModel};
use rigcal::solve::lidar_yaw::eq16_bearing_deg;
use rigcal::solve::lm::{self, Model};

/// Table 2: (p_a, p_b) per row, printed (φ, θ) in degrees.
const TABLE2: [([f64; 3], [f64; 3], [f64; 2]); 6] = [
    (
        [5.5088, -0.8987, 0.0800],
        [7.2065, -1.0801, 0.1000],
        [0.1261, 2.3434],
    ),
    (
        [7.4346, 2.6696, 0.1100],
        [9.0465, 3.2663, 0.1315],
        [-2.6700, 1.1746],
    ),
    (
        [6.0647, 1.1950, 0.0900],
        [7.7317, 1.3931, 0.1100],
        [-3.5924, 1.3293],
    ),
    (
        [4.8339, -0.0335, 0.1357],
        [6.4090, -0.0562, 0.1800],
        [0.2005, 2.0111],
    ),
    (
        [5.2720, -2.3306, 0.1600],
        [6.6729, -2.9900, 0.2015],
        [1.3579, 1.2376],
    ),
    (
        [6.2494, -5.5282, 0.2302],
        [7.3386, -6.5287, 0.2741],
        [0.7735, 0.9397],
    ),
];

/// Table 1: |f3| and |f6| (the z rows of p_a and p_b) per column.
const TABLE1_F3: [f64; 6] = [0.0023, 0.0015, 0.0014, 1.9967e-5, 6.8219e-4, 0.0015];
const TABLE1_F6: [f64; 6] = [0.0018, 0.0012, 0.0011, 1.5798e-5, 5.3770e-4, 0.0013];

/// ERRATA: only k = h_c/w_c ≈ 1.03 and m = h_c − t_z ≈ 1.58 m are identifiable; take w_c = 2 m.
fn paper_target() -> (TriangleTarget, f64) {
    let w = 2.0;
    let h = 1.03 * w;
    let t_z = h - 1.58;
    (
        TriangleTarget {
            base_m: w,
            height_m: h,
            nir_reflectivity: 0.8,
            base_color: [0.8; 3],
        },
        t_z,
    )
}

fn v(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

fn z_star(pa: DVec3, pb: DVec3) -> (f64, f64) {
    let (d, t_z) = paper_target();
    let alpha = eq9_alpha(pa.length(), pb.length(), d.base_m, d.height_m, t_z).expect("eq. 9 root");
    (-pa.length() * alpha.sin(), -pb.length() * alpha.sin())
}

#[test]
fn table3_bearings_and_averages() {
    let rows = [
        (11.2411, -10.3180, -42.5483),
        (9.1948, -8.4531, -42.5935),
        (6.7975, -6.2578, -42.6326),
        (7.4481, 3.8977, 27.6236),
        (10.1156, 5.3042, 27.6708),
        (6.6720, 3.4849, 27.5787),
    ];
    let psi: Vec<f64> = rows
        .iter()
        .map(|(x, y, _)| eq16_bearing_deg(*x, *y))
        .collect();
    for (p, (_, _, printed)) in psi.iter().zip(&rows) {
        assert!((p - printed).abs() < 3e-4, "{p} vs {printed}");
    }
    let left = psi[..3].iter().sum::<f64>() / 3.0;
    let right = psi[3..].iter().sum::<f64>() / 3.0;
    assert!((left + 42.5915).abs() < 2e-4, "{left}");
    assert!((right - 27.6244).abs() < 2e-4, "{right}");
}

fn pair_jacobian(pa: DVec3, pb: DVec3, angles: [f64; 2]) -> nalgebra::DMatrix<f64> {
    let (za, zb) = z_star(pa, pb);
    let model = PaperTiltModel {
        points: vec![pa, pb],
        z_star: vec![za, zb],
    };
    let x = model.initial(angles[0], angles[1]);
    model.jacobian(&x)
}

#[test]
fn table2_pairs_are_ill_conditioned_but_pa_at_several_bearings_is_not() {
    for (pa, pb, printed) in TABLE2 {
        let (pa, pb) = (v(pa), v(pb));
        let j = pair_jacobian(pa, pb, printed.map(f64::to_radians));
        let k = lm::condition_number(&j);
        println!("pair cond {k:.1}");
        assert!(k > 100.0, "a Table 2 pair should be ill-conditioned: {k}");
    }
    for group in [&TABLE2[..3], &TABLE2[3..]] {
        let points: Vec<DVec3> = group.iter().map(|r| v(r.0)).collect();
        let z: Vec<f64> = group.iter().map(|r| z_star(v(r.0), v(r.1)).0).collect();
        let model = PaperTiltModel { points, z_star: z };
        let out = lm::solve(&model, model.initial(0.0, 0.0));
        let k = out.summary.condition_number;
        println!(
            "group cond {k:.2} -> {:.4} {:.4}",
            out.x[0].to_degrees(),
            out.x[1].to_degrees()
        );
        assert!(out.summary.converged);
        assert!(
            (5.0..20.0).contains(&k),
            "p_a at several bearings should be well conditioned: {k}"
        );
        let obs = lidar_tilt::tilt_observability(&out.jacobian);
        assert!(obs.ratio < lidar_tilt::TILT_OBSERVABILITY_RATIO, "{obs:?}");
    }
}

/// The printed eq. 14 matrix `M(θ, φ) = Rx(φ)·Ry(θ)`.
fn printed_matrix(phi: f64, theta: f64) -> DMat3 {
    rot_x(phi) * rot_y(theta)
}

/// |z residual| of a point at given angles, x*, y* optimal: printed `M·p* = p` vs ERRATA's `p* = M·p`.
fn z_residual(p: DVec3, z_star: f64, m: DMat3, corrected: bool) -> f64 {
    let level = if corrected { m * p } else { m.transpose() * p };
    (z_star - level.z).abs()
}

#[test]
fn corrected_eq14_direction_reproduces_table1_better() {
    let mut err_printed = 0.0;
    let mut err_corrected = 0.0;
    for (i, (pa, pb, printed)) in TABLE2.iter().enumerate() {
        let (pa, pb) = (v(*pa), v(*pb));
        let (za, zb) = z_star(pa, pb);
        let [phi, theta] = printed.map(f64::to_radians);
        let m = printed_matrix(phi, theta);
        for (corrected, acc) in [(false, &mut err_printed), (true, &mut err_corrected)] {
            let f3 = z_residual(pa, za, m, corrected);
            let f6 = z_residual(pb, zb, m, corrected);
            println!(
                "col {i} corrected={corrected}: f3 {f3:.5} (table {:.5}) f6 {f6:.5} (table {:.5})",
                TABLE1_F3[i], TABLE1_F6[i]
            );
            *acc += (f3 - TABLE1_F3[i]).abs() + (f6 - TABLE1_F6[i]).abs();
        }
    }
    println!("total |Δ| printed {err_printed:.5} corrected {err_corrected:.5}");
    assert!(
        err_corrected < 0.5 * err_printed,
        "{err_corrected} vs {err_printed}"
    );
}
