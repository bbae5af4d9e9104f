//! `sensor_msgs/PointCloud2` ↔ rigcal's lidar points ([`PcdPoint`]).
//!
//! rigcal writes one cloud per scan with the LD-MRS/LUX drivers' field names and the PCD's types ([`FIELDS`]):
//! `x y z intensity` (float32), `layer echo` (uint8), `beam` (uint16), `azimuth_deg elevation_deg range_m`
//! (float32), packed in that order, 32 bytes a point.
//!
//! It reads any layout with `x`, `y` and `z`: fields in any order and of any numeric datatype, either byte
//! order, padding, extra fields and organised clouds (`height` > 1). What is missing is derived where it can be
//! and reported ([`Missing`]): `layer` (or `ring`, the Velodyne/Ouster name) from the elevation, as the nearest
//! of the datasheet's `layers_elevation_deg` (within half the smallest spacing, or 0.5° for one layer); `beam`
//! from the azimuth on the datasheet's grid; angles and range from `x y z`; `echo` is 0 and `intensity` NaN when
//! absent. A point with a NaN or infinite coordinate is "no return" and left out, counted, as the PCD reader
//! does.

use super::msgs::{datatype, Header, PointCloud2, PointField, Time};
use crate::dataset::pcd::PcdPoint;
use crate::geometry::azimuth_elevation;
use crate::rig::LidarDatasheet;
use glam::DVec3;

/// `(name, datatype, offset)` of each field rigcal writes.
pub const FIELDS: [(&str, u8, u32); 10] = [
    ("x", datatype::FLOAT32, 0),
    ("y", datatype::FLOAT32, 4),
    ("z", datatype::FLOAT32, 8),
    ("intensity", datatype::FLOAT32, 12),
    ("layer", datatype::UINT8, 16),
    ("echo", datatype::UINT8, 17),
    ("beam", datatype::UINT16, 18),
    ("azimuth_deg", datatype::FLOAT32, 20),
    ("elevation_deg", datatype::FLOAT32, 24),
    ("range_m", datatype::FLOAT32, 28),
];
pub const POINT_STEP: u32 = 32;

/// One scan's points as a `PointCloud2` in `frame_id` at `stamp` (an unorganised cloud, `height` 1).
pub fn encode(points: &[PcdPoint], frame_id: &str, stamp: Time) -> PointCloud2 {
    let mut data = Vec::with_capacity(points.len() * POINT_STEP as usize);
    for p in points {
        for v in [p.x, p.y, p.z, p.intensity] {
            data.extend_from_slice(&(v as f32).to_le_bytes());
        }
        data.push(p.layer);
        data.push(p.echo);
        data.extend_from_slice(&p.beam.to_le_bytes());
        for v in [p.azimuth_deg, p.elevation_deg, p.range_m] {
            data.extend_from_slice(&(v as f32).to_le_bytes());
        }
    }
    let width = points.len() as u32;
    PointCloud2 {
        header: Header {
            stamp,
            frame_id: frame_id.to_string(),
        },
        height: 1,
        width,
        fields: FIELDS
            .iter()
            .map(|&(name, datatype, offset)| PointField {
                name: name.into(),
                offset,
                datatype,
                count: 1,
            })
            .collect(),
        is_bigendian: false,
        point_step: POINT_STEP,
        row_step: POINT_STEP * width,
        data,
        // Every point is a return: rigcal's scans hold no NaN points.
        is_dense: true,
    }
}

/// Which of rigcal's per-point quantities a cloud's layout lacks (and were derived or defaulted).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Missing {
    /// `layer`/`ring`: derived from the elevation.
    pub layer: bool,
    /// `beam`: derived from the azimuth.
    pub beam: bool,
    /// `echo`: 0.
    pub echo: bool,
    /// `intensity`: NaN.
    pub intensity: bool,
    /// `azimuth_deg`, `elevation_deg`, `range_m`: derived from `x y z`.
    pub angles: bool,
}

impl Missing {
    pub fn merge(&mut self, o: Missing) {
        self.layer |= o.layer;
        self.beam |= o.beam;
        self.echo |= o.echo;
        self.intensity |= o.intensity;
        self.angles |= o.angles;
    }

    /// The missing fields and what was done, for a note (`None` when nothing is missing).
    pub fn describe(&self) -> Option<String> {
        let mut v = Vec::new();
        if self.layer {
            v.push("layer (derived from the elevation against layers_elevation_deg)");
        }
        if self.beam {
            v.push("beam (derived from the azimuth)");
        }
        if self.echo {
            v.push("echo (taken as 0, the nearest)");
        }
        if self.intensity {
            v.push("intensity (NaN: not measured)");
        }
        if self.angles {
            v.push("azimuth_deg/elevation_deg/range_m (derived from x y z)");
        }
        (!v.is_empty()).then(|| v.join(", "))
    }
}

/// The decoded returns of one cloud.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Decoded {
    pub points: Vec<PcdPoint>,
    pub no_return: usize,
    pub missing: Missing,
}

#[derive(Debug, Clone, Copy)]
struct Field {
    offset: usize,
    datatype: u8,
}

fn find(fields: &[PointField], names: &[&str], point_step: usize) -> Result<Option<Field>, String> {
    let Some(f) = fields.iter().find(|f| names.contains(&f.name.as_str())) else {
        return Ok(None);
    };
    let Some(size) = datatype::size(f.datatype) else {
        return Err(format!(
            "field `{}` has datatype {}, which is no PointField datatype (1 … 8)",
            f.name, f.datatype
        ));
    };
    if f.count == 0 {
        return Err(format!("field `{}` has count 0", f.name));
    }
    let end = (f.offset as usize).checked_add(size);
    if end.is_none_or(|e| e > point_step) {
        return Err(format!(
            "field `{}` (offset {}, {size} bytes) runs past point_step {point_step}",
            f.name, f.offset
        ));
    }
    Ok(Some(Field {
        offset: f.offset as usize,
        datatype: f.datatype,
    }))
}

fn read(bytes: &[u8], f: Field, big: bool) -> f64 {
    let b = &bytes[f.offset..];
    macro_rules! get {
        ($t:ty, $n:expr) => {{
            let mut a = [0u8; $n];
            a.copy_from_slice(&b[..$n]);
            if big {
                <$t>::from_be_bytes(a)
            } else {
                <$t>::from_le_bytes(a)
            }
        }};
    }
    match f.datatype {
        datatype::INT8 => f64::from(b[0] as i8),
        datatype::UINT8 => f64::from(b[0]),
        datatype::INT16 => f64::from(get!(i16, 2)),
        datatype::UINT16 => f64::from(get!(u16, 2)),
        datatype::INT32 => f64::from(get!(i32, 4)),
        datatype::UINT32 => f64::from(get!(u32, 4)),
        datatype::FLOAT32 => f64::from(get!(f32, 4)),
        _ => get!(f64, 8),
    }
}

/// Reads every point of `cloud` as scan `scan` of a lidar with datasheet `lidar`. The error says what is wrong
/// with the layout or which point cannot be read (the caller names the bag, topic and message).
pub fn decode(cloud: &PointCloud2, lidar: &LidarDatasheet, scan: u16) -> Result<Decoded, String> {
    let step = cloud.point_step as usize;
    let f = |names: &[&str]| find(&cloud.fields, names, step);
    let (Some(x), Some(y), Some(z)) = (f(&["x"])?, f(&["y"])?, f(&["z"])?) else {
        let names: Vec<&str> = cloud.fields.iter().map(|f| f.name.as_str()).collect();
        return Err(format!(
            "has no x, y and z fields (fields: {})",
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        ));
    };
    let layer = f(&["layer", "ring"])?;
    let echo = f(&["echo"])?;
    let beam = f(&["beam"])?;
    let intensity = f(&["intensity"])?;
    let (azimuth, elevation, range) = (
        f(&["azimuth_deg"])?,
        f(&["elevation_deg"])?,
        f(&["range_m"])?,
    );
    let (w, h) = (cloud.width as usize, cloud.height as usize);
    let row = cloud.row_step as usize;
    let need_row = w.checked_mul(step).ok_or("width × point_step overflows")?;
    if need_row > row {
        return Err(format!(
            "row_step {row} is less than width {w} × point_step {step}"
        ));
    }
    let need = row.checked_mul(h).ok_or("row_step × height overflows")?;
    if w > 0 && h > 0 && step == 0 {
        return Err("point_step is 0".into());
    }
    if cloud.data.len() < need {
        return Err(format!(
            "data holds {} bytes, less than row_step {row} × height {h} = {need}",
            cloud.data.len()
        ));
    }
    let big = cloud.is_bigendian;
    let mut out = Decoded {
        points: Vec::with_capacity(w * h),
        no_return: 0,
        missing: Missing {
            layer: layer.is_none(),
            beam: beam.is_none(),
            echo: echo.is_none(),
            intensity: intensity.is_none(),
            angles: azimuth.is_none() || elevation.is_none() || range.is_none(),
        },
    };
    let layers = &lidar.layers_elevation_deg;
    let tolerance = layers
        .windows(2)
        .map(|w| (w[1] - w[0]).abs() / 2.0)
        .fold(0.5f64, f64::min);
    let whole = |v: f64, max: f64, what: &str, i: usize| -> Result<f64, String> {
        if v.fract() != 0.0 || !(0.0..=max).contains(&v) {
            Err(format!(
                "point {i}: field `{what}` is {v}, not a whole number in 0 … {max}"
            ))
        } else {
            Ok(v)
        }
    };
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            let bytes = &cloud.data[r * row + c * step..][..step];
            let p = DVec3::new(
                read(bytes, x, big),
                read(bytes, y, big),
                read(bytes, z, big),
            );
            if !p.is_finite() {
                out.no_return += 1;
                continue;
            }
            let (az, el) = azimuth_elevation(p);
            let azimuth_deg = azimuth.map_or(az.to_degrees(), |f| read(bytes, f, big));
            let elevation_deg = elevation.map_or(el.to_degrees(), |f| read(bytes, f, big));
            let range_m = range.map_or(p.length(), |f| read(bytes, f, big));
            let layer = match layer {
                Some(f) => {
                    let max = layers.len().saturating_sub(1) as f64;
                    whole(read(bytes, f, big), max, "layer", i)?
                }
                None => {
                    let (k, d) = layers
                        .iter()
                        .enumerate()
                        .map(|(k, l)| (k, (l - elevation_deg).abs()))
                        .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
                    if d > tolerance {
                        return Err(format!(
                            "point {i}: elevation {elevation_deg:.3}° is no layer of the datasheet \
                             (layers_elevation_deg {layers:?}, within {tolerance}°): the cloud has no `layer` \
                             field to say which"
                        ));
                    }
                    k as f64
                }
            };
            let beam = match beam {
                Some(f) => whole(read(bytes, f, big), f64::from(u16::MAX), "beam", i)?,
                None => {
                    let k = lidar.beam_index(azimuth_deg);
                    if !(0..=i64::from(u16::MAX)).contains(&k) {
                        return Err(format!(
                            "point {i}: azimuth {azimuth_deg:.3}° lies outside the datasheet's scan field \
                             ({} … {}°), and the cloud has no `beam` field",
                            lidar.azimuth_min_deg, lidar.azimuth_max_deg
                        ));
                    }
                    k as f64
                }
            };
            let echo = match echo {
                Some(f) => whole(read(bytes, f, big), 255.0, "echo", i)?,
                None => 0.0,
            };
            out.points.push(PcdPoint {
                x: p.x,
                y: p.y,
                z: p.z,
                intensity: intensity.map_or(f64::NAN, |f| read(bytes, f, big)),
                layer: layer as u8,
                echo: echo as u8,
                beam: beam as u16,
                scan,
                azimuth_deg,
                elevation_deg,
                range_m,
                target: 0,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(x: f64, layer: u8, beam: u16) -> PcdPoint {
        PcdPoint {
            x,
            y: 0.5,
            z: 0.25,
            intensity: 0.75,
            layer,
            echo: 1,
            beam,
            scan: 0,
            azimuth_deg: 10.5,
            elevation_deg: -0.375,
            range_m: 2.5,
            target: 0,
        }
    }

    #[test]
    fn rigcal_clouds_read_back_exactly() {
        let pts = vec![point(1.5, 2, 17), point(-3.25, 0, 400)];
        let pc = encode(&pts, "lidar_left_link", Time::from_ns(5));
        assert_eq!((pc.width, pc.row_step, pc.data.len()), (2, 64, 64));
        let back = decode(&pc, &LidarDatasheet::default(), 3).unwrap();
        assert_eq!(back.missing, Missing::default());
        let want: Vec<PcdPoint> = pts.iter().map(|p| PcdPoint { scan: 3, ..*p }).collect();
        assert_eq!(back.points, want);
    }

    /// A Velodyne-like big-endian, padded layout in another order with float64 x and a `ring`; no angles,
    /// beam or echo: they are derived.
    #[test]
    fn a_foreign_layout_is_read_and_what_it_lacks_is_derived() {
        let lidar = LidarDatasheet::default();
        let el = 0.4f64.to_radians();
        let az = 20.0f64.to_radians();
        let r = 10.0;
        let xyz = [
            r * el.cos() * az.cos(),
            r * el.cos() * az.sin(),
            r * el.sin(),
        ];
        let mut data = Vec::new();
        data.extend_from_slice(&7u16.to_be_bytes()); // ring @0 (wrong on purpose: the field wins)
        data.extend_from_slice(&[0, 0]);
        data.extend_from_slice(&(xyz[2] as f32).to_be_bytes()); // z @4
        data.extend_from_slice(&xyz[0].to_be_bytes()); // x @8 (f64)
        data.extend_from_slice(&(xyz[1] as f32).to_be_bytes()); // y @16
        data.extend_from_slice(&[0; 4]);
        let fields = vec![
            PointField {
                name: "ring".into(),
                offset: 0,
                datatype: datatype::UINT16,
                count: 1,
            },
            PointField {
                name: "z".into(),
                offset: 4,
                datatype: datatype::FLOAT32,
                count: 1,
            },
            PointField {
                name: "x".into(),
                offset: 8,
                datatype: datatype::FLOAT64,
                count: 1,
            },
            PointField {
                name: "y".into(),
                offset: 16,
                datatype: datatype::FLOAT32,
                count: 1,
            },
        ];
        let mut pc = PointCloud2 {
            header: Header::default(),
            height: 1,
            width: 1,
            fields,
            is_bigendian: true,
            point_step: 24,
            row_step: 24,
            data,
            is_dense: true,
        };
        // ring 7 is no layer of a 4-layer lidar.
        let e = decode(&pc, &lidar, 0).unwrap_err();
        assert!(e.contains("point 0") && e.contains("layer"), "{e}");
        pc.fields.remove(0);
        let d = decode(&pc, &lidar, 0).unwrap();
        assert!(d.missing.layer && d.missing.beam && d.missing.echo && d.missing.intensity);
        let p = d.points[0];
        assert_eq!(p.layer, 2, "0.4° is the third layer");
        assert_eq!(p.beam, 280, "(20 − (−50)) / 0.25");
        assert!((p.range_m - r).abs() < 1e-5 && p.intensity.is_nan());
        // An elevation beyond the layers (≈ 2.9° at 10 m; the top layer is 1.2°, half a spacing 0.4°) cannot be
        // assigned.
        let mut far = pc.clone();
        let z = 0.5f32;
        far.data[4..8].copy_from_slice(&z.to_be_bytes());
        let e = decode(&far, &lidar, 0).unwrap_err();
        assert!(e.contains("no layer"), "{e}");
    }

    #[test]
    fn bad_layouts_are_named() {
        let mut pc = encode(&[point(1.0, 0, 0)], "l", Time::default());
        pc.data.truncate(10);
        assert!(decode(&pc, &LidarDatasheet::default(), 0)
            .unwrap_err()
            .contains("data holds 10 bytes"));
        let mut pc = encode(&[point(1.0, 0, 0)], "l", Time::default());
        pc.fields.retain(|f| f.name != "y");
        let e = decode(&pc, &LidarDatasheet::default(), 0).unwrap_err();
        assert!(
            e.contains("no x, y and z") && e.contains("intensity"),
            "{e}"
        );
        let mut pc = encode(&[point(1.0, 0, 0)], "l", Time::default());
        pc.fields[9].offset = 30;
        assert!(decode(&pc, &LidarDatasheet::default(), 0)
            .unwrap_err()
            .contains("runs past"));
        let mut pc = encode(
            &[point(f64::NAN, 0, 0), point(1.0, 0, 0)],
            "l",
            Time::default(),
        );
        pc.is_dense = false;
        let d = decode(&pc, &LidarDatasheet::default(), 0).unwrap();
        assert_eq!((d.points.len(), d.no_return), (1, 1));
    }
}
