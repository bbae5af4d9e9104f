//! Step 2: a lidar's yaw from target 2 (the paper's §3.2, eq. 16).
//!
//! The V target's apex is placed on the line through the lidar parallel to the vehicle x axis (fig. 14; we take
//! the placements the capture log marks `aimed_at` this lidar as meeting that assumption). In the levelled frame
//! (eq. 8, after step 1) its two face lines intersect at `p_c* = (x_c*, y_c*)`, and eq. 16 gives the bearing
//! `ψ = atan2(y_c*, x_c*)` of a point straight ahead of the vehicle. Since `vehicle = Rz(yaw)·p* + t`, a point
//! `(t_x + D, t_y)` has levelled bearing `−yaw`: our yaw is `−ψ` (ERRATA, Table 3).

use serde::{Deserialize, Serialize};

use super::lidar_tilt;
use super::v_template::VTemplateFit;
use super::{
    above_ground, item_seed, preprocess, v_fit, Method, NominalSensor, SolveError, SolveInput,
    Warning, YawReport,
};
use crate::rig::TargetKind;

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
pub(crate) fn mean_psi_deg(rows: &[YawPlacement]) -> Option<f64> {
    if rows.is_empty() {
        return None;
    }
    Some(rows.iter().map(|r| r.psi_deg).sum::<f64>() / rows.len() as f64)
}

/// Sample standard deviation of ψ, degrees (0 for a single placement).
pub(crate) fn spread_psi_deg(rows: &[YawPlacement]) -> f64 {
    let Some(m) = mean_psi_deg(rows) else {
        return 0.0;
    };
    if rows.len() < 2 {
        return 0.0;
    }
    (rows.iter().map(|r| (r.psi_deg - m).powi(2)).sum::<f64>() / (rows.len() - 1) as f64).sqrt()
}

/// Step 2 for one lidar, given its step-1 roll and pitch.
pub(super) fn solve_yaw(
    input: &SolveInput,
    sensor: &NominalSensor,
    roll: f64,
    pitch: f64,
    method: Method,
    warnings: &mut Vec<Warning>,
) -> Result<Option<YawReport>, SolveError> {
    let model = super::lidar_datasheet(sensor)?;
    let vehicle_from_lidar = above_ground(sensor, input.ground_height_m);
    let levelled = lidar_tilt::levelled_from_lidar(roll, pitch);
    let fit = v_fit(method);
    let mut rows = Vec::new();
    for frame in &input.frames {
        let Some(scan) = frame.scans.get(&sensor.name) else {
            continue;
        };
        for t in frame.targets.iter().filter(|t| {
            t.kind == TargetKind::VCorner
                && !t.carries_chessboard
                && t.aimed_at.as_deref() == Some(&sensor.name)
        }) {
            let seed = item_seed(frame.index, &sensor.name, t.id);
            match preprocess::find_v(
                scan,
                model,
                &vehicle_from_lidar,
                &levelled,
                t.approx_position_m,
                &input.targets.v_corner,
                seed,
                fit,
            ) {
                Ok(v) => rows.push(YawPlacement {
                    frame: frame.index,
                    target_id: t.id,
                    apex_levelled_m: v.apex_levelled,
                    psi_deg: eq16_bearing_deg(v.apex_levelled[0], v.apex_levelled[1]),
                    two_line_psi_deg: eq16_bearing_deg(
                        v.two_line_apex_levelled[0],
                        v.two_line_apex_levelled[1],
                    ),
                    template: v.template,
                    face_rms_m: v.face_rms_m,
                    opening_deg: v.opening_deg,
                }),
                Err(e) => warnings.push(Warning::TargetNotFound {
                    frame: frame.index,
                    target_id: t.id,
                    kind: t.kind,
                    sensor: sensor.name.clone(),
                    reason: e.to_string(),
                }),
            }
        }
    }
    let Some(psi) = mean_psi_deg(&rows) else {
        warnings.push(Warning::StepSkipped {
            sensor: sensor.name.clone(),
            step: "lidar yaw (target 2)".into(),
            reason: "no target-2 placement aimed at this lidar was found".into(),
        });
        return Ok(None);
    };
    Ok(Some(YawReport {
        sensor: sensor.name.clone(),
        psi_mean_deg: psi,
        psi_std_deg: spread_psi_deg(&rows),
        yaw_deg: -psi,
        placements: rows,
        assumption: "each target-2 apex marked aimed_at this lidar stands on the line through the lidar parallel to \
                     the vehicle x axis (the paper's fig. 14)"
            .into(),
    }))
}
