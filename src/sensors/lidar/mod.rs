//! The multi-layer scanning lidar (IBEO LUX-like by default; every number comes from [`LidarModel`]).
//!
//! ## What one scan does
//! * Beams: for every layer `l` (elevation `layers_elevation_deg[l]`) and every beam `k` of the field
//!   (`azimuth_min_deg + k·azimuth_step_deg`, [`LidarModel::beams_per_layer`]), in the lidar frame
//!   (azimuth from +x, positive left; [`geometry::beam_direction`]).
//! * Footprint: a beam is a bundle of `sub_rays_horizontal × sub_rays_vertical` sub-rays over its rectangular
//!   footprint, `horizontal_divergence_deg` wide in azimuth and `vertical_divergence_deg` tall in elevation,
//!   each of weight `1 / (h·v)`. The footprint is split into `h × v` equal cells and each sub-ray passes
//!   through a point drawn uniformly inside its cell, afresh for every beam of every scan (stratified
//!   sampling, [`footprint_seed`]): the bundle's expected coverage of an edge is then the continuous
//!   footprint's, where fixed cell centres would quantise it to steps of `1/v` (at 3 × 7 that moved a
//!   lidar's fitted pitch by 0.01–0.02° and its height by 1–2 mm). An axis with a single sub-ray keeps the
//!   beam's axis (`--ideal` traces one central ray). Every sub-ray is traced from the lidar origin through
//!   the frame's [`Tracer`] (a [`FrameTracer`] in `generate`: the static scene's BVH, built once per run,
//!   and the frame's targets') for `min_range_m ≤ t ≤ max_range_m`.
//! * Echoes: the sub-ray hits are sorted by range and split wherever two consecutive ranges differ by more
//!   than `echo_separation_m`. An echo's power is `P = Σ wᵢ·ρᵢ·|cos θᵢ| / rᵢ²` (ρ the NIR reflectivity,
//!   θ the angle between the sub-ray and the triangle normal), its range the P-weighted mean of its sub-ray
//!   ranges (the plain mean when P = 0), its target the id that carries the most power.
//! * Detection: an echo with `P < detection_reflectivity / detection_range_m²` is not seen (a Lambertian
//!   target of reflectivity ρ filling the beam at normal incidence is seen out to
//!   `detection_range_m · √(ρ / detection_reflectivity)`); a seen echo is then lost with probability
//!   `dropout_probability`. The nearest `max_echoes` remaining echoes are reported, nearest first.
//! * Range: Gaussian noise of σ = `range_noise_sigma_m`, then rounding to a multiple of
//!   `range_quantization_m` (0 = off).
//! * Intensity: the apparent reflectivity `P · r²` (r the echo range before noise): 1.0 for a white
//!   Lambertian filling the beam at normal incidence, ρ·cos θ for a uniform surface filling it, less when the
//!   beam is only partly filled.
//! * Point: `range · beam_direction(nominal azimuth, nominal layer elevation)` in the **lidar** frame — what
//!   a LUX reports, whichever sub-ray produced the echo.
//!
//! With [`LidarModel::idealised`] (one central ray, no noise, no quantisation, no dropout, threshold 0)
//! every point is the exact hit of its beam's central ray.
//!
//! ## Determinism
//! Beams are traced in parallel (rayon). Each beam draws from its own ChaCha8 generator seeded with
//! [`beam_seed`]`(seed, layer, beam)`, and always draws the same numbers whatever is detected (one uniform
//! for dropout and one standard normal for noise per echo candidate); its footprint draws come from a second
//! generator seeded with [`footprint_seed`], two uniforms per sub-ray. The output, ordered by layer, then
//! beam, then echo, is identical for a given seed whatever the thread count. The caller passes one seed per
//! scan.

mod tracer;

use glam::{DMat3, DVec3, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use thiserror::Error;

use crate::geometry::{beam_direction, rot_z, RigidTransform};
use crate::scenario::LidarModel;

pub use tracer::{FrameTracer, RayHit, SceneTracer, Tracer, TriangleInfo};

/// Upper bound on the beams of one scan (layers × beams per layer), against runaway models.
pub(crate) const MAX_BEAMS_PER_SCAN: usize = 1 << 22;
/// Upper bound on the sub-rays of one beam.
pub(crate) const MAX_SUB_RAYS_PER_BEAM: u32 = 1024;

#[derive(Debug, Error, PartialEq)]
pub enum LidarError {
    #[error("invalid lidar model: {0}")]
    InvalidModel(String),
}

/// One reported echo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarReturn {
    /// `range_m · beam_direction(azimuth, elevation)`, lidar frame, metres.
    pub point_in_lidar: DVec3,
    /// Apparent reflectivity `P · r²` (1.0 = white Lambertian filling the beam at normal incidence).
    pub intensity: f32,
    /// Index into `layers_elevation_deg` (0 = bottom layer).
    pub layer: u8,
    /// 0 = nearest reported echo of the beam.
    pub echo: u8,
    /// Beam index within the layer (0 at `azimuth_min_deg`).
    pub beam: u32,
    /// Nominal beam azimuth, degrees (from +x, positive left).
    pub azimuth_deg: f64,
    /// Nominal layer elevation, degrees.
    pub elevation_deg: f64,
    /// Reported range (noise and quantisation applied), metres.
    pub range_m: f64,
    /// Ground-truth id of the target that returned most of the echo's power (0 = background).
    pub target: u32,
}

/// Checks that `model` describes a scan this simulator can run.
pub(crate) fn validate_model(model: &LidarModel) -> Result<(), LidarError> {
    let bad = |what: String| Err(LidarError::InvalidModel(what));
    let finite_non_negative = [
        ("vertical_divergence_deg", model.vertical_divergence_deg),
        ("horizontal_divergence_deg", model.horizontal_divergence_deg),
        ("echo_separation_m", model.echo_separation_m),
        ("min_range_m", model.min_range_m),
        ("range_noise_sigma_m", model.range_noise_sigma_m),
        ("range_quantization_m", model.range_quantization_m),
        ("detection_reflectivity", model.detection_reflectivity),
    ];
    for (name, v) in finite_non_negative {
        if !(v.is_finite() && v >= 0.0) {
            return bad(format!("{name} = {v} must be finite and ≥ 0"));
        }
    }
    if model.layers_elevation_deg.is_empty()
        || model.layers_elevation_deg.len() > usize::from(u8::MAX) + 1
    {
        return bad(format!(
            "{} layers (need 1–256)",
            model.layers_elevation_deg.len()
        ));
    }
    if let Some(e) = model
        .layers_elevation_deg
        .iter()
        .find(|e| !(e.is_finite() && e.abs() < 90.0))
    {
        return bad(format!(
            "layer elevation {e}° must be finite and within ±90°"
        ));
    }
    if !(model.azimuth_min_deg.is_finite() && model.azimuth_max_deg.is_finite())
        || model.azimuth_max_deg < model.azimuth_min_deg
    {
        return bad(format!(
            "azimuth field {}…{}° must be finite and ordered",
            model.azimuth_min_deg, model.azimuth_max_deg
        ));
    }
    if !(model.azimuth_step_deg.is_finite() && model.azimuth_step_deg > 0.0) {
        return bad(format!(
            "azimuth_step_deg = {} must be > 0",
            model.azimuth_step_deg
        ));
    }
    let beams =
        ((model.azimuth_max_deg - model.azimuth_min_deg) / model.azimuth_step_deg).floor() + 1.0;
    if beams * model.layers_elevation_deg.len() as f64 > MAX_BEAMS_PER_SCAN as f64 {
        return bad(format!(
            "{beams} beams per layer is more than this simulator traces"
        ));
    }
    let subs = u64::from(model.sub_rays_horizontal) * u64::from(model.sub_rays_vertical);
    if subs == 0 || subs > u64::from(MAX_SUB_RAYS_PER_BEAM) {
        return bad(format!(
            "{} × {} sub-rays per beam (need 1–{MAX_SUB_RAYS_PER_BEAM})",
            model.sub_rays_horizontal, model.sub_rays_vertical
        ));
    }
    if model.max_echoes == 0 || model.max_echoes > u32::from(u8::MAX) + 1 {
        return bad(format!("max_echoes = {} (need 1–256)", model.max_echoes));
    }
    if !(model.max_range_m.is_finite() && model.max_range_m > model.min_range_m) {
        return bad(format!(
            "range {}…{} m must be finite and non-empty",
            model.min_range_m, model.max_range_m
        ));
    }
    if model.detection_reflectivity > 0.0
        && !(model.detection_range_m.is_finite() && model.detection_range_m > 0.0)
    {
        return bad(format!(
            "detection_range_m = {} must be > 0",
            model.detection_range_m
        ));
    }
    if !(0.0..=1.0).contains(&model.dropout_probability) {
        return bad(format!(
            "dropout_probability = {} must be in [0, 1]",
            model.dropout_probability
        ));
    }
    Ok(())
}

/// Sub-rays traced by one scan of `model` (layers × beams × sub-rays per beam).
pub fn rays_per_scan(model: &LidarModel) -> usize {
    model.layers_elevation_deg.len()
        * model.beams_per_layer()
        * model.sub_rays_horizontal as usize
        * model.sub_rays_vertical as usize
}

/// SplitMix64's finaliser (the crate's one mixing function, [`crate::seeds::mix64`]).
pub use crate::seeds::mix64 as splitmix64;

/// The seed of beam `(layer, beam)`'s generator: `splitmix64(splitmix64(seed) ^ (layer << 32 | beam))`.
pub(crate) fn beam_seed(seed: u64, layer: u8, beam: u32) -> u64 {
    splitmix64(splitmix64(seed) ^ ((u64::from(layer) << 32) | u64::from(beam)))
}

/// The seed of beam `(layer, beam)`'s footprint generator (the sub-rays' positions in their cells), a stream
/// apart from [`beam_seed`]'s: `splitmix64(beam_seed(seed, layer, beam) ^ FOOTPRINT_STREAM)`.
pub(crate) fn footprint_seed(seed: u64, layer: u8, beam: u32) -> u64 {
    /// "footprnt" in ASCII.
    const FOOTPRINT_STREAM: u64 = 0x666f_6f74_7072_6e74;
    splitmix64(beam_seed(seed, layer, beam) ^ FOOTPRINT_STREAM)
}

/// One sub-ray of a scan, in scan order (layer, beam, then sub-ray: vertical-major, bottom row first).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanRay {
    pub layer: u8,
    pub beam: u32,
    /// Origin (the lidar's position) and unit direction in the vehicle frame, as traced.
    pub origin_in_vehicle: Vec3,
    pub direction_in_vehicle: Vec3,
}

/// Precomputed beam-independent geometry of a scan.
struct ScanGeometry {
    /// Sub-rays per beam along the scan (azimuth) and across it (elevation).
    nh: u32,
    nv: u32,
    horizontal_divergence_deg: f64,
    vertical_divergence_deg: f64,
    weight: f64,
    origin: Vec3,
    vehicle_from_lidar_rotation: DMat3,
    beams_per_layer: usize,
}

impl ScanGeometry {
    fn new(model: &LidarModel, vehicle_from_lidar: &RigidTransform) -> Self {
        let nh = model.sub_rays_horizontal;
        let nv = model.sub_rays_vertical;
        Self {
            nh,
            nv,
            horizontal_divergence_deg: model.horizontal_divergence_deg,
            vertical_divergence_deg: model.vertical_divergence_deg,
            weight: 1.0 / f64::from(nh * nv),
            origin: vehicle_from_lidar.translation.as_vec3(),
            vehicle_from_lidar_rotation: vehicle_from_lidar.rotation,
            beams_per_layer: model.beams_per_layer(),
        }
    }

    /// `vehicle_from_lidar.rotation · Rz(azimuth)`.
    fn beam_rotation(&self, model: &LidarModel, beam: usize) -> DMat3 {
        self.vehicle_from_lidar_rotation * rot_z(model.beam_azimuth_deg(beam).to_radians())
    }

    /// Appends beam `(layer, beam)`'s sub-ray directions in the vehicle frame to `dirs`, in sub-ray order
    /// (vertical-major, bottom row first), each at a point drawn uniformly in its footprint cell (module docs).
    fn beam_directions(
        &self,
        model: &LidarModel,
        layer: usize,
        beam: usize,
        seed: u64,
        dirs: &mut Vec<Vec3>,
    ) {
        let m = self.beam_rotation(model, beam);
        let elevation_deg = model.layers_elevation_deg[layer];
        let mut rng = ChaCha8Rng::seed_from_u64(footprint_seed(seed, layer as u8, beam as u32));
        // Offset of a point at `frac` ∈ [0, 1) of cell `i` of an n-cell split of [-div/2, div/2]; a single
        // cell is the axis itself.
        let offset = |i: u32, n: u32, div_deg: f64, frac: f64| {
            if n == 1 {
                0.0
            } else {
                ((f64::from(i) + frac) / f64::from(n) - 0.5) * div_deg
            }
        };
        for iv in 0..self.nv {
            for ih in 0..self.nh {
                // Both draws always, so the stream does not depend on the split.
                let (fh, fv): (f64, f64) = (rng.gen(), rng.gen());
                let daz = offset(ih, self.nh, self.horizontal_divergence_deg, fh);
                let del = offset(iv, self.nv, self.vertical_divergence_deg, fv);
                // beam_direction(az + Δaz, e) = Rz(az)·beam_direction(Δaz, e).
                let u = beam_direction(daz.to_radians(), (elevation_deg + del).to_radians());
                dirs.push((m * u).as_vec3());
            }
        }
    }
}

/// Every sub-ray `scan(…, seed)` traces, in scan order (for benchmarks and external re-tracing).
pub fn scan_rays(
    model: &LidarModel,
    vehicle_from_lidar: &RigidTransform,
    seed: u64,
) -> Result<Vec<ScanRay>, LidarError> {
    validate_model(model)?;
    let geo = ScanGeometry::new(model, vehicle_from_lidar);
    let mut rays = Vec::with_capacity(rays_per_scan(model));
    let mut dirs = Vec::new();
    for layer in 0..model.layers_elevation_deg.len() {
        for beam in 0..geo.beams_per_layer {
            dirs.clear();
            geo.beam_directions(model, layer, beam, seed, &mut dirs);
            rays.extend(dirs.iter().map(|&d| ScanRay {
                layer: layer as u8,
                beam: beam as u32,
                origin_in_vehicle: geo.origin,
                direction_in_vehicle: d,
            }));
        }
    }
    Ok(rays)
}

/// A sub-ray hit on its way to becoming an echo.
#[derive(Debug, Clone, Copy)]
struct SubHit {
    range: f64,
    power: f64,
    target: u32,
}

/// Per-thread buffers reused across beams.
#[derive(Default)]
struct Scratch {
    dirs: Vec<Vec3>,
    ray_hits: Vec<Option<RayHit>>,
    hits: Vec<SubHit>,
    target_power: Vec<(u32, f64)>,
}

/// One scan of `model` mounted at `vehicle_from_lidar` over the frame traced by `tracer` (a [`SceneTracer`]
/// of the whole scene, or a [`FrameTracer`]: the static scene and the frame's targets).
/// `seed` should be distinct per (frame, sensor). Output is ordered by layer, then beam, then echo.
pub fn scan<T: Tracer + ?Sized>(
    tracer: &T,
    model: &LidarModel,
    vehicle_from_lidar: &RigidTransform,
    seed: u64,
) -> Result<Vec<LidarReturn>, LidarError> {
    validate_model(model)?;
    let geo = ScanGeometry::new(model, vehicle_from_lidar);
    let total_beams = geo.beams_per_layer * model.layers_elevation_deg.len();
    let returns = (0..total_beams)
        .into_par_iter()
        .with_min_len(8)
        .fold(
            || (Vec::new(), Scratch::default()),
            |(mut out, mut scratch), flat| {
                let layer = flat / geo.beams_per_layer;
                let beam = flat % geo.beams_per_layer;
                trace_beam(
                    tracer,
                    model,
                    &geo,
                    layer,
                    beam,
                    seed,
                    &mut scratch,
                    &mut out,
                );
                (out, scratch)
            },
        )
        .map(|(out, _)| out)
        .reduce(Vec::new, |mut a, mut b| {
            a.append(&mut b);
            a
        });
    Ok(returns)
}

/// Traces beam `(layer, beam)` and appends its reported echoes to `out`.
#[allow(clippy::too_many_arguments)]
fn trace_beam<T: Tracer + ?Sized>(
    tracer: &T,
    model: &LidarModel,
    geo: &ScanGeometry,
    layer: usize,
    beam: usize,
    seed: u64,
    scratch: &mut Scratch,
    out: &mut Vec<LidarReturn>,
) {
    let t_min = model.min_range_m as f32;
    let t_max = model.max_range_m as f32;
    scratch.dirs.clear();
    geo.beam_directions(model, layer, beam, seed, &mut scratch.dirs);
    scratch.ray_hits.resize(scratch.dirs.len(), None);
    tracer.trace_bundle(
        geo.origin,
        &scratch.dirs,
        t_min,
        t_max,
        &mut scratch.ray_hits,
    );
    scratch.hits.clear();
    for (&dir, hit) in scratch.dirs.iter().zip(&scratch.ray_hits) {
        let Some(hit) = hit else {
            continue;
        };
        let Some(info) = tracer.triangle(hit.triangle) else {
            continue;
        };
        let range = f64::from(hit.t);
        let cos = f64::from(info.normal.dot(dir).abs().min(1.0));
        scratch.hits.push(SubHit {
            range,
            power: geo.weight * f64::from(info.nir_reflectivity) * cos / (range * range),
            target: info.target_id,
        });
    }
    if scratch.hits.is_empty() {
        return;
    }
    scratch.hits.sort_by(|a, b| a.range.total_cmp(&b.range));

    let mut rng = ChaCha8Rng::seed_from_u64(beam_seed(seed, layer as u8, beam as u32));
    let threshold = if model.detection_reflectivity > 0.0 {
        model.detection_reflectivity / (model.detection_range_m * model.detection_range_m)
    } else {
        0.0
    };
    let azimuth_deg = model.beam_azimuth_deg(beam);
    let elevation_deg = model.layers_elevation_deg[layer];
    let nominal_dir = beam_direction(azimuth_deg.to_radians(), elevation_deg.to_radians());

    let mut reported = 0u32;
    let mut start = 0;
    while start < scratch.hits.len() && reported < model.max_echoes {
        let mut end = start + 1;
        while end < scratch.hits.len()
            && scratch.hits[end].range - scratch.hits[end - 1].range <= model.echo_separation_m
        {
            end += 1;
        }
        let group = &scratch.hits[start..end];
        start = end;

        let power: f64 = group.iter().map(|h| h.power).sum();
        let range = if power > 0.0 {
            group.iter().map(|h| h.power * h.range).sum::<f64>() / power
        } else {
            group.iter().map(|h| h.range).sum::<f64>() / group.len() as f64
        };
        scratch.target_power.clear();
        for h in group {
            match scratch
                .target_power
                .iter_mut()
                .find(|(id, _)| *id == h.target)
            {
                Some((_, p)) => *p += h.power,
                None => scratch.target_power.push((h.target, h.power)),
            }
        }
        // Most power wins; ties go to the first (nearest) target.
        let target = scratch
            .target_power
            .iter()
            .fold((0u32, f64::NEG_INFINITY), |best, &(id, p)| {
                if p > best.1 {
                    (id, p)
                } else {
                    best
                }
            })
            .0;

        // Always draw both numbers, so the stream does not depend on what was detected.
        let dropout_draw: f64 = rng.gen();
        let noise: f64 = rng.sample(StandardNormal);
        if power < threshold || dropout_draw < model.dropout_probability {
            continue;
        }
        let mut reported_range = range + model.range_noise_sigma_m * noise;
        if model.range_quantization_m > 0.0 {
            reported_range =
                (reported_range / model.range_quantization_m).round() * model.range_quantization_m;
        }
        out.push(LidarReturn {
            point_in_lidar: nominal_dir * reported_range,
            intensity: (power * range * range) as f32,
            layer: layer as u8,
            echo: reported as u8,
            beam: beam as u32,
            azimuth_deg,
            elevation_deg,
            range_m: reported_range,
            target,
        });
        reported += 1;
    }
}

#[cfg(test)]
mod tests;
