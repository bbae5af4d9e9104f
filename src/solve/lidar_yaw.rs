//! Step 2: a lidar's yaw from target 2 (the paper's §3.2, eq. 16).
//!
//! The V target's apex is placed on the line through the lidar parallel to the vehicle x axis (fig. 14; we take
//! the placements the capture log marks `aimed_at` this lidar as meeting that assumption). In the levelled frame
//! (eq. 8, after step 1) its two face lines intersect at `p_c* = (x_c*, y_c*)`, and eq. 16 gives the bearing
//! `ψ = atan2(y_c*, x_c*)` of a point straight ahead of the vehicle. Since `vehicle = Rz(yaw)·p* + t`, a point
//! `(t_x + D, t_y)` has levelled bearing `−yaw`: our yaw is `−ψ` (ERRATA, Table 3).

use serde::{Deserialize, Serialize};

use super::v_template::VTemplateFit;

/// Eq. 16 in degrees: the bearing of the apex in the levelled frame.
pub fn eq16_bearing_deg(x_c: f64, y_c: f64) -> f64 {
    y_c.atan2(x_c).to_degrees()
}

/// One placement's row (the paper's Table 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct YawPlacement {
    pub frame: usize,
    pub target_id: u32,
    /// `p_c*` in the levelled frame, metres.
    pub apex_levelled_m: [f64; 2],
    /// ψ of eq. 16, degrees (the paper's sign).
    pub psi_deg: f64,
    /// ψ of the two face lines' intersection (equals `psi_deg` unless the template was fitted), degrees.
    pub two_line_psi_deg: f64,
    /// The V template fit (exact method).
    pub template: Option<VTemplateFit>,
    pub face_rms_m: [f64; 2],
    pub opening_deg: f64,
}

/// Mean ψ over placements (the paper's average), degrees. `None` without placements.
pub fn mean_psi_deg(rows: &[YawPlacement]) -> Option<f64> {
    if rows.is_empty() {
        return None;
    }
    Some(rows.iter().map(|r| r.psi_deg).sum::<f64>() / rows.len() as f64)
}

/// Sample standard deviation of ψ, degrees (0 for a single placement).
pub fn spread_psi_deg(rows: &[YawPlacement]) -> f64 {
    let Some(m) = mean_psi_deg(rows) else {
        return 0.0;
    };
    if rows.len() < 2 {
        return 0.0;
    }
    (rows.iter().map(|r| (r.psi_deg - m).powi(2)).sum::<f64>() / (rows.len() - 1) as f64).sqrt()
}
