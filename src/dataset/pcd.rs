//! PCD v0.7 point clouds (<https://pointclouds.org/documentation/tutorials/pcd_file_format.html>).
//!
//! rigcal writes `DATA binary` little-endian with the fields of [`LIDAR_FIELDS`]; it reads `ascii` and
//! `binary` files with any field order and any extra fields, so recordings from other tools load too.
//! Only `x y z` and `layer` are required; `azimuth_deg`, `elevation_deg` and `range_m` are derived from
//! `x y z` when absent, `echo`/`beam`/`scan` default to 0, `intensity` to NaN and `target` to 0 (no ground truth).

use std::io::{BufRead, Read, Write};
use std::path::Path;

use thiserror::Error;

/// One lidar return as stored in a PCD file. Coordinates in the sensor frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcdPoint {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    /// Apparent reflectivity (see docs/dataset.md).
    pub intensity: f64,
    pub layer: u8,
    /// 0 = nearest echo of the beam.
    pub echo: u8,
    /// Beam index along the scan (azimuth_min + beam · step).
    pub beam: u16,
    /// Which of the frame's consecutive scans (0-based; `lidar.scans_per_frame` of them).
    pub scan: u16,
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub range_m: f64,
    /// Ground-truth id of what the beam hit (0 = background). Simulator only; the solver ignores it.
    pub target: u32,
}

/// `(name, size, type)` of every field rigcal writes, in order.
pub const LIDAR_FIELDS: [(&str, usize, char); 12] = [
    ("x", 4, 'F'),
    ("y", 4, 'F'),
    ("z", 4, 'F'),
    ("intensity", 4, 'F'),
    ("layer", 1, 'U'),
    ("echo", 1, 'U'),
    ("beam", 2, 'U'),
    ("scan", 2, 'U'),
    ("azimuth_deg", 4, 'F'),
    ("elevation_deg", 4, 'F'),
    ("range_m", 4, 'F'),
    ("target", 4, 'U'),
];

#[derive(Debug, Error)]
pub enum PcdError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: PCD header field `{field}`: {message}")]
    Header {
        path: String,
        field: String,
        message: String,
    },
    #[error("{path}: point {point}: {message}")]
    Data {
        path: String,
        point: usize,
        message: String,
    },
}

/// Encodes points as a binary PCD v0.7 file.
pub fn encode(points: &[PcdPoint]) -> Vec<u8> {
    encode_fields(points, true)
}

/// Encodes points as a binary PCD v0.7 file without the simulator's ground-truth `target` field: what a real
/// lidar driver records (`rigcal dataset strip-truth`).
pub fn encode_recorded(points: &[PcdPoint]) -> Vec<u8> {
    encode_fields(points, false)
}

fn encode_fields(points: &[PcdPoint], with_target: bool) -> Vec<u8> {
    let fields = if with_target {
        &LIDAR_FIELDS[..]
    } else {
        &LIDAR_FIELDS[..LIDAR_FIELDS.len() - 1]
    };
    let names: Vec<&str> = fields.iter().map(|f| f.0).collect();
    let sizes: Vec<String> = fields.iter().map(|f| f.1.to_string()).collect();
    let types: Vec<String> = fields.iter().map(|f| f.2.to_string()).collect();
    let mut out = Vec::with_capacity(256 + points.len() * 36);
    let header = format!(
        "# .PCD v0.7 - Point Cloud Data file format (rigcal {})\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {}\nDATA binary\n",
        env!("CARGO_PKG_VERSION"),
        names.join(" "),
        sizes.join(" "),
        types.join(" "),
        vec!["1"; fields.len()].join(" "),
        points.len(),
        points.len()
    );
    out.extend_from_slice(header.as_bytes());
    for p in points {
        for v in [p.x, p.y, p.z, p.intensity] {
            out.extend_from_slice(&(v as f32).to_le_bytes());
        }
        out.push(p.layer);
        out.push(p.echo);
        out.extend_from_slice(&p.beam.to_le_bytes());
        out.extend_from_slice(&p.scan.to_le_bytes());
        for v in [p.azimuth_deg, p.elevation_deg, p.range_m] {
            out.extend_from_slice(&(v as f32).to_le_bytes());
        }
        if with_target {
            out.extend_from_slice(&p.target.to_le_bytes());
        }
    }
    out
}

/// Writes `points` to `path` (not atomically; see `dataset::write_atomic`).
pub fn write(path: &Path, points: &[PcdPoint]) -> Result<(), PcdError> {
    let mut f = std::fs::File::create(path).map_err(|source| PcdError::Io {
        path: path.display().to_string(),
        source,
    })?;
    f.write_all(&encode(points)).map_err(|source| PcdError::Io {
        path: path.display().to_string(),
        source,
    })
}

struct Field {
    name: String,
    size: usize,
    kind: char,
    count: usize,
}

/// Reads a PCD file (ascii or binary).
pub fn read(path: &Path) -> Result<Vec<PcdPoint>, PcdError> {
    let bytes = std::fs::read(path).map_err(|source| PcdError::Io {
        path: path.display().to_string(),
        source,
    })?;
    decode(&bytes, &path.display().to_string())
}

/// Decodes a PCD file's bytes; `origin` names it in errors.
pub fn decode(bytes: &[u8], origin: &str) -> Result<Vec<PcdPoint>, PcdError> {
    let header_err = |field: &str, message: String| PcdError::Header {
        path: origin.to_string(),
        field: field.to_string(),
        message,
    };
    let mut cursor = std::io::Cursor::new(bytes);
    let mut names = Vec::new();
    let mut sizes = Vec::new();
    let mut types = Vec::new();
    let mut counts = Vec::new();
    let mut points: Option<usize> = None;
    let mut data = None;
    let mut line = String::new();
    loop {
        line.clear();
        let n = cursor.read_line(&mut line).map_err(|source| PcdError::Io {
            path: origin.to_string(),
            source,
        })?;
        if n == 0 {
            break;
        }
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let mut it = l.split_whitespace();
        let key = it.next().unwrap_or("");
        let rest: Vec<&str> = it.collect();
        match key {
            "VERSION" | "VIEWPOINT" | "WIDTH" | "HEIGHT" => {}
            "FIELDS" => names = rest.iter().map(|s| s.to_string()).collect(),
            "SIZE" => {
                sizes = rest
                    .iter()
                    .map(|s| s.parse::<usize>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| header_err("SIZE", e.to_string()))?
            }
            "TYPE" => {
                types = rest
                    .iter()
                    .map(|s| s.chars().next().unwrap_or('?'))
                    .collect()
            }
            "COUNT" => {
                counts = rest
                    .iter()
                    .map(|s| s.parse::<usize>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| header_err("COUNT", e.to_string()))?
            }
            "POINTS" => {
                points = Some(
                    rest.first()
                        .unwrap_or(&"")
                        .parse()
                        .map_err(|_| header_err("POINTS", format!("is not a count: {rest:?}")))?,
                )
            }
            "DATA" => {
                data = Some(rest.first().unwrap_or(&"").to_string());
                break;
            }
            other => return Err(header_err(other, "is not a PCD v0.7 header line".into())),
        }
    }
    let data = data.ok_or_else(|| header_err("DATA", "is missing".into()))?;
    let n = points.ok_or_else(|| header_err("POINTS", "is missing".into()))?;
    if counts.is_empty() {
        counts = vec![1; names.len()];
    }
    if names.is_empty()
        || sizes.len() != names.len()
        || types.len() != names.len()
        || counts.len() != names.len()
    {
        return Err(header_err(
            "FIELDS",
            format!(
                "FIELDS/SIZE/TYPE/COUNT disagree ({} / {} / {} / {})",
                names.len(),
                sizes.len(),
                types.len(),
                counts.len()
            ),
        ));
    }
    let fields: Vec<Field> = (0..names.len())
        .map(|i| Field {
            name: names[i].clone(),
            size: sizes[i],
            kind: types[i],
            count: counts[i],
        })
        .collect();
    for f in &fields {
        let ok = matches!(
            (f.kind, f.size),
            ('F', 4) | ('F', 8) | ('U' | 'I', 1 | 2 | 4 | 8)
        );
        if !ok {
            return Err(header_err(
                "TYPE",
                format!("field {} has unsupported type {}{}", f.name, f.kind, f.size),
            ));
        }
    }
    let index = |name: &str| fields.iter().position(|f| f.name == name);
    let (Some(ix), Some(iy), Some(iz)) = (index("x"), index("y"), index("z")) else {
        return Err(header_err("FIELDS", "must contain x, y and z".into()));
    };
    let ilayer = index("layer").ok_or_else(|| {
        header_err(
            "FIELDS",
            "must contain `layer` (the scan layer of each point)".into(),
        )
    })?;
    let opt = |n: &str| index(n);
    let (iint, iecho, ibeam, iscan, iaz, iel, irange, itarget) = (
        opt("intensity"),
        opt("echo"),
        opt("beam"),
        opt("scan"),
        opt("azimuth_deg"),
        opt("elevation_deg"),
        opt("range_m"),
        opt("target"),
    );
    let rows: Vec<Vec<f64>> = match data.as_str() {
        "ascii" => {
            let mut rest = String::new();
            cursor
                .read_to_string(&mut rest)
                .map_err(|source| PcdError::Io {
                    path: origin.to_string(),
                    source,
                })?;
            let mut rows = Vec::with_capacity(n);
            for (i, l) in rest.lines().filter(|l| !l.trim().is_empty()).enumerate() {
                let vals: Vec<f64> = l
                    .split_whitespace()
                    .map(|s| s.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| PcdError::Data {
                        path: origin.to_string(),
                        point: i,
                        message: e.to_string(),
                    })?;
                rows.push(vals);
            }
            rows
        }
        "binary" => {
            let stride: usize = fields.iter().map(|f| f.size * f.count).sum();
            let start = cursor.position() as usize;
            let body = &bytes[start..];
            if body.len() < stride * n {
                return Err(header_err(
                    "POINTS",
                    format!(
                        "says {n} points but the data holds {}",
                        body.len() / stride.max(1)
                    ),
                ));
            }
            (0..n)
                .map(|i| {
                    let mut off = i * stride;
                    let mut row = Vec::with_capacity(fields.len());
                    for f in &fields {
                        for _ in 0..f.count {
                            let b = &body[off..off + f.size];
                            row.push(scalar(b, f.kind));
                            off += f.size;
                        }
                    }
                    row
                })
                .collect()
        }
        other => {
            return Err(header_err(
                "DATA",
                format!("{other:?} is not supported (ascii or binary)"),
            ))
        }
    };
    if rows.len() != n {
        return Err(header_err(
            "POINTS",
            format!("says {n} points but the data holds {}", rows.len()),
        ));
    }
    // Column offsets (COUNT > 1 fields take several columns).
    let mut col = Vec::with_capacity(fields.len());
    let mut c = 0;
    for f in &fields {
        col.push(c);
        c += f.count;
    }
    let mut out = Vec::with_capacity(n);
    for (i, r) in rows.iter().enumerate() {
        if r.len() != c {
            return Err(PcdError::Data {
                path: origin.to_string(),
                point: i,
                message: format!("has {} values, the header declares {c}", r.len()),
            });
        }
        let get = |idx: Option<usize>| idx.map(|k| r[col[k]]);
        let (x, y, z) = (r[col[ix]], r[col[iy]], r[col[iz]]);
        let range = get(irange).unwrap_or_else(|| (x * x + y * y + z * z).sqrt());
        let layer = r[col[ilayer]];
        if !(0.0..=255.0).contains(&layer) {
            return Err(PcdError::Data {
                path: origin.to_string(),
                point: i,
                message: format!("layer {layer} is out of range"),
            });
        }
        out.push(PcdPoint {
            x,
            y,
            z,
            intensity: get(iint).unwrap_or(f64::NAN),
            layer: layer as u8,
            echo: get(iecho).unwrap_or(0.0) as u8,
            beam: get(ibeam).unwrap_or(0.0) as u16,
            scan: get(iscan).unwrap_or(0.0) as u16,
            azimuth_deg: get(iaz).unwrap_or_else(|| y.atan2(x).to_degrees()),
            elevation_deg: get(iel).unwrap_or_else(|| z.atan2((x * x + y * y).sqrt()).to_degrees()),
            range_m: range,
            target: get(itarget).unwrap_or(0.0) as u32,
        });
    }
    Ok(out)
}

fn scalar(b: &[u8], kind: char) -> f64 {
    match (kind, b.len()) {
        ('F', 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        ('F', 8) => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        ('U', 1) => b[0] as f64,
        ('I', 1) => b[0] as i8 as f64,
        ('U', 2) => u16::from_le_bytes([b[0], b[1]]) as f64,
        ('I', 2) => i16::from_le_bytes([b[0], b[1]]) as f64,
        ('U', 4) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        ('I', 4) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        ('U', 8) => u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f64,
        ('I', 8) => i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f64,
        // Types are checked against the header before any data is read.
        _ => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<PcdPoint> {
        (0..5)
            .map(|i| PcdPoint {
                x: 5.0 + i as f64 * 0.25,
                y: -1.0 + i as f64 * 0.5,
                z: 0.125,
                intensity: 0.5,
                layer: (i % 4) as u8,
                echo: (i % 2) as u8,
                beam: 100 + i as u16,
                scan: (i / 2) as u16,
                azimuth_deg: -10.0 + i as f64,
                elevation_deg: 0.4,
                range_m: 5.25 + i as f64,
                target: i as u32,
            })
            .collect()
    }

    #[test]
    fn binary_round_trip() {
        let pts = sample();
        let back = decode(&encode(&pts), "mem").unwrap();
        assert_eq!(back.len(), pts.len());
        for (a, b) in pts.iter().zip(&back) {
            assert_eq!(
                (a.layer, a.echo, a.beam, a.target),
                (b.layer, b.echo, b.beam, b.target)
            );
            assert!((a.x - b.x).abs() < 1e-6 && (a.range_m - b.range_m).abs() < 1e-6);
        }
    }

    #[test]
    fn ascii_with_only_xyz_and_layer_derives_the_rest() {
        let src = "VERSION 0.7\nFIELDS x y z layer\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n3 4 0 2\n";
        let p = decode(src.as_bytes(), "a.pcd").unwrap();
        assert_eq!(p[0].layer, 2);
        assert!((p[0].range_m - 5.0).abs() < 1e-12);
        assert!((p[0].azimuth_deg - 53.13010235415598).abs() < 1e-9);
        assert_eq!(p[0].target, 0);
        assert_eq!(p[0].scan, 0);
    }

    #[test]
    fn errors_name_the_file_and_field() {
        let src =
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\n1 2 3\n";
        let e = decode(src.as_bytes(), "scan.pcd").unwrap_err().to_string();
        assert!(e.contains("scan.pcd") && e.contains("layer"), "{e}");
        let mut bin = encode(&sample());
        bin.truncate(bin.len() - 10);
        let e = decode(&bin, "cut.pcd").unwrap_err().to_string();
        assert!(e.contains("cut.pcd") && e.contains("POINTS"), "{e}");
    }
}
