//! PCD v0.7 point clouds (<https://pointclouds.org/documentation/tutorials/pcd_file_format.html>).
//!
//! rigcal writes `DATA binary` little-endian with the fields of [`LIDAR_FIELDS`]; it reads `ascii` and
//! `binary` files with any field order and any extra fields, so recordings from other tools load too.
//! Only `x y z` and `layer` are required; `azimuth_deg`, `elevation_deg` and `range_m` are derived from
//! `x y z` when absent, `echo`/`beam`/`scan` default to 0, `intensity` to NaN and `target` to 0 (no ground truth).
//!
//! **No return.** A point whose `x`, `y` or `z` is NaN or infinite is PCL's mark for a beam that saw nothing (an
//! organised cloud keeps one point per beam). It is not a measurement: the reader leaves it out of the points and
//! counts it ([`PcdCloud::no_return`]).
//!
//! **Bounded.** The reader allocates nothing in proportion to a header value before the body is known to hold
//! it: sizes use checked arithmetic, `POINTS` is bounded by the body (binary: bytes; ascii: lines), `WIDTH ×
//! HEIGHT` must equal `POINTS` and every `COUNT` is at least 1. Each error names the file, the field and what
//! the field may be.

use std::io::{BufRead, Write};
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
    #[error("{path}: point {point}: field `{field}`: {message}")]
    Data {
        path: String,
        point: usize,
        field: String,
        message: String,
    },
}

/// What a PCD file holds: its returns, and how many of its points were PCL's mark for "no return".
///
/// PCL (and every driver that writes organised clouds) stores a beam that saw nothing as a point whose `x`, `y`
/// or `z` is NaN (or ±inf). Such a point is not a measurement: it is kept out of [`PcdCloud::points`] and only
/// counted in [`PcdCloud::no_return`], so a caller can report how many beams came back empty.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PcdCloud {
    /// The returns with finite coordinates, in file order.
    pub points: Vec<PcdPoint>,
    /// Points left out because a coordinate was NaN or infinite ("no return").
    pub no_return: usize,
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

/// Reads a PCD file (ascii or binary): its returns, without the "no return" points ([`read_cloud`] counts
/// them).
pub fn read(path: &Path) -> Result<Vec<PcdPoint>, PcdError> {
    read_cloud(path).map(|c| c.points)
}

/// Reads a PCD file (ascii or binary): its returns and the number of "no return" points left out.
pub fn read_cloud(path: &Path) -> Result<PcdCloud, PcdError> {
    let bytes = std::fs::read(path).map_err(|source| PcdError::Io {
        path: path.display().to_string(),
        source,
    })?;
    decode_cloud(&bytes, &path.display().to_string())
}

/// Decodes a PCD file's bytes, without the "no return" points; `origin` names it in errors.
pub fn decode(bytes: &[u8], origin: &str) -> Result<Vec<PcdPoint>, PcdError> {
    decode_cloud(bytes, origin).map(|c| c.points)
}

/// The header lines of a PCD file, as read before any point is.
#[derive(Default)]
struct Header {
    names: Vec<String>,
    sizes: Vec<usize>,
    types: Vec<char>,
    counts: Option<Vec<usize>>,
    width: Option<usize>,
    height: Option<usize>,
    points: Option<usize>,
    data: Option<String>,
}

/// A non-negative integer of the header, or an error naming `field` and what it must be.
fn count_value(
    s: &str,
    field: &str,
    what: &str,
    err: &dyn Fn(&str, String) -> PcdError,
) -> Result<usize, PcdError> {
    s.parse::<usize>().map_err(|_| {
        err(
            field,
            format!("{s:?} is not {what} (an integer 0 … {})", usize::MAX),
        )
    })
}

/// Decodes a PCD file's bytes; `origin` names it in errors.
///
/// Nothing is allocated in proportion to a number the header states before the body is known to hold that
/// much: every size is computed with checked arithmetic, `POINTS` must fit the body (binary: `POINTS ×
/// bytes per point ≤ bytes after the header`; ascii: one non-empty line per point), `WIDTH × HEIGHT` must equal
/// `POINTS`, and every `COUNT` is at least 1.
pub fn decode_cloud(bytes: &[u8], origin: &str) -> Result<PcdCloud, PcdError> {
    let header_err = |field: &str, message: String| PcdError::Header {
        path: origin.to_string(),
        field: field.to_string(),
        message,
    };
    let mut cursor = std::io::Cursor::new(bytes);
    let h = read_header(&mut cursor, origin, &header_err)?;
    let (data, n, fields) = checked_fields(h, &header_err)?;
    let (stride, columns, col) = row_layout(&fields, &header_err)?;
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
    let body = &bytes[usize::try_from(cursor.position())
        .unwrap_or(bytes.len())
        .min(bytes.len())..];
    let cols = Columns {
        origin,
        fields: &fields,
        col: &col,
        x: ix,
        y: iy,
        z: iz,
        layer: ilayer,
        intensity: index("intensity"),
        echo: index("echo"),
        beam: index("beam"),
        scan: index("scan"),
        azimuth: index("azimuth_deg"),
        elevation: index("elevation_deg"),
        range: index("range_m"),
        target: index("target"),
    };
    let mut cloud = PcdCloud::default();
    match data.as_str() {
        "ascii" => decode_ascii(body, n, columns, &cols, &mut cloud, &header_err)?,
        "binary" => decode_binary(body, n, stride, &cols, &mut cloud, &header_err)?,
        other => {
            return Err(header_err(
                "DATA",
                format!("{other:?} is not supported (ascii or binary)"),
            ))
        }
    }
    Ok(cloud)
}

type HeaderErr<'a> = dyn Fn(&str, String) -> PcdError + 'a;

/// The header's lines up to and including `DATA`, each value parsed; the cursor left at the body.
fn read_header(
    cursor: &mut std::io::Cursor<&[u8]>,
    origin: &str,
    header_err: &HeaderErr<'_>,
) -> Result<Header, PcdError> {
    let mut h = Header::default();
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
        let single = |what: &str| -> Result<usize, PcdError> {
            match rest.as_slice() {
                [v] => count_value(v, key, what, &header_err),
                _ => Err(header_err(
                    key,
                    format!("takes one value ({what}), found {}", rest.len()),
                )),
            }
        };
        match key {
            "VERSION" | "VIEWPOINT" => {}
            "WIDTH" => h.width = Some(single("a width")?),
            "HEIGHT" => h.height = Some(single("a height")?),
            "POINTS" => h.points = Some(single("a point count")?),
            "FIELDS" => h.names = rest.iter().map(|s| s.to_string()).collect(),
            "SIZE" => {
                h.sizes = rest
                    .iter()
                    .map(|s| count_value(s, "SIZE", "a size in bytes", &header_err))
                    .collect::<Result<_, _>>()?
            }
            "TYPE" => {
                h.types = rest
                    .iter()
                    .map(|s| match *s {
                        "F" | "U" | "I" => Ok(s.chars().next().unwrap_or('?')),
                        other => Err(header_err(
                            "TYPE",
                            format!("{other:?} is not a PCD type (F, U or I)"),
                        )),
                    })
                    .collect::<Result<_, _>>()?
            }
            "COUNT" => {
                h.counts = Some(
                    rest.iter()
                        .map(|s| count_value(s, "COUNT", "an element count", &header_err))
                        .collect::<Result<_, _>>()?,
                )
            }
            "DATA" => {
                h.data = Some(rest.first().unwrap_or(&"").to_string());
                break;
            }
            other => return Err(header_err(other, "is not a PCD v0.7 header line".into())),
        }
    }
    Ok(h)
}

/// The header checked whole: `DATA` and `POINTS` present, one SIZE/TYPE/COUNT per field, `WIDTH × HEIGHT =
/// POINTS`, every field of a supported type, counted at least once and named once.
fn checked_fields(
    h: Header,
    header_err: &HeaderErr<'_>,
) -> Result<(String, usize, Vec<Field>), PcdError> {
    let data = h
        .data
        .ok_or_else(|| header_err("DATA", "is missing (ascii or binary)".into()))?;
    let n = h
        .points
        .ok_or_else(|| header_err("POINTS", "is missing".into()))?;
    let names = h.names;
    let counts = h.counts.unwrap_or_else(|| vec![1; names.len()]);
    if names.is_empty()
        || h.sizes.len() != names.len()
        || h.types.len() != names.len()
        || counts.len() != names.len()
    {
        return Err(header_err(
            "FIELDS",
            format!(
                "FIELDS/SIZE/TYPE/COUNT disagree ({} / {} / {} / {} values; each needs one per field, at least one field)",
                names.len(),
                h.sizes.len(),
                h.types.len(),
                counts.len()
            ),
        ));
    }
    // PCD v0.7 requires both; an organised cloud (HEIGHT > 1) must still hold WIDTH × HEIGHT = POINTS points.
    match (h.width, h.height) {
        (Some(w), Some(hh)) => match w.checked_mul(hh) {
            Some(wh) if wh == n => {}
            wh => {
                return Err(header_err(
                    "WIDTH",
                    format!(
                        "WIDTH × HEIGHT = {w} × {hh} = {}, but POINTS is {n} (they must be equal)",
                        wh.map_or_else(|| "more than 2^64".to_string(), |v| v.to_string())
                    ),
                ))
            }
        },
        (None, _) => {
            return Err(header_err(
                "WIDTH",
                "is missing (PCD v0.7 requires WIDTH and HEIGHT, WIDTH × HEIGHT = POINTS)".into(),
            ))
        }
        (_, None) => {
            return Err(header_err(
                "HEIGHT",
                "is missing (PCD v0.7 requires WIDTH and HEIGHT, WIDTH × HEIGHT = POINTS; 1 for an unorganised cloud)".into(),
            ))
        }
    }
    let mut fields: Vec<Field> = Vec::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        let f = Field {
            name: name.clone(),
            size: h.sizes[i],
            kind: h.types[i],
            count: counts[i],
        };
        let ok = matches!(
            (f.kind, f.size),
            ('F', 4) | ('F', 8) | ('U' | 'I', 1 | 2 | 4 | 8)
        );
        if !ok {
            return Err(header_err(
                "TYPE",
                format!(
                    "field `{}` has unsupported type {}{} (F4, F8, U1/2/4/8 or I1/2/4/8)",
                    f.name, f.kind, f.size
                ),
            ));
        }
        if f.count == 0 {
            return Err(header_err(
                "COUNT",
                format!(
                    "field `{}` has COUNT 0 (every COUNT must be at least 1)",
                    f.name
                ),
            ));
        }
        if fields.iter().any(|g| g.name == f.name) {
            return Err(header_err(
                "FIELDS",
                format!("`{}` is listed twice (field names must be unique)", f.name),
            ));
        }
        fields.push(f);
    }
    Ok((data, n, fields))
}

/// Bytes per point, values per point (COUNT > 1 fields take several of each) and each field's first
/// value column, with checked arithmetic.
fn row_layout(
    fields: &[Field],
    header_err: &HeaderErr<'_>,
) -> Result<(usize, usize, Vec<usize>), PcdError> {
    let too_wide = || {
        header_err(
            "COUNT",
            format!("the fields take more than {} bytes per point", usize::MAX),
        )
    };
    let mut stride = 0usize;
    let mut columns = 0usize;
    let mut col = Vec::with_capacity(fields.len());
    for f in fields {
        col.push(columns);
        stride = f
            .size
            .checked_mul(f.count)
            .and_then(|b| stride.checked_add(b))
            .ok_or_else(too_wide)?;
        columns = columns.checked_add(f.count).ok_or_else(too_wide)?;
    }
    Ok((stride, columns, col))
}

/// An ascii body: one non-empty line per point, `columns` numbers each.
fn decode_ascii(
    body: &[u8],
    n: usize,
    columns: usize,
    cols: &Columns<'_>,
    cloud: &mut PcdCloud,
    header_err: &HeaderErr<'_>,
) -> Result<(), PcdError> {
    let (origin, fields, col) = (cols.origin, cols.fields, cols.col);
    let mut row: Vec<f64> = Vec::new();
    let text = std::str::from_utf8(body)
        .map_err(|e| header_err("DATA", format!("ascii: the body is not UTF-8 text ({e})")))?;
    let lines = || text.lines().filter(|l| !l.trim().is_empty());
    let present = lines().count();
    if present != n {
        return Err(header_err(
            "POINTS",
            format!(
                "says {n} points but the ascii body has {present} lines (POINTS must equal the number of data lines)"
            ),
        ));
    }
    cloud.points.reserve(n);
    for (i, l) in lines().enumerate() {
        row.clear();
        for s in l.split_whitespace() {
            if row.len() == columns {
                // More values than declared: counted for the message, not stored.
                let extra = l.split_whitespace().count();
                return Err(cols.row_len_err(i, extra, columns));
            }
            let v = s.parse::<f64>().map_err(|_| {
                let k = col.partition_point(|&c| c <= row.len()) - 1;
                PcdError::Data {
                    path: origin.to_string(),
                    point: i,
                    field: fields[k].name.clone(),
                    message: format!("{s:?} is not a number"),
                }
            })?;
            row.push(v);
        }
        if row.len() != columns {
            return Err(cols.row_len_err(i, row.len(), columns));
        }
        cols.push(i, &row, cloud)?;
    }
    Ok(())
}

/// A binary body: `n` packed points of `stride` bytes.
fn decode_binary(
    body: &[u8],
    n: usize,
    stride: usize,
    cols: &Columns<'_>,
    cloud: &mut PcdCloud,
    header_err: &HeaderErr<'_>,
) -> Result<(), PcdError> {
    let mut row: Vec<f64> = Vec::new();
    let needed = stride.checked_mul(n);
    if needed.is_none_or(|b| b > body.len()) {
        return Err(header_err(
            "POINTS",
            format!(
                "says {n} points of {stride} bytes ({} bytes) but the binary body holds {} bytes (at most {} points)",
                needed.map_or_else(|| "more than 2^64".to_string(), |b| b.to_string()),
                body.len(),
                body.len() / stride.max(1)
            ),
        ));
    }
    cloud.points.reserve(n);
    for (i, chunk) in body.chunks_exact(stride.max(1)).take(n).enumerate() {
        row.clear();
        let mut off = 0;
        for f in cols.fields {
            for _ in 0..f.count {
                row.push(scalar(&chunk[off..off + f.size], f.kind));
                off += f.size;
            }
        }
        cols.push(i, &row, cloud)?;
    }
    Ok(())
}

/// Where each of rigcal's fields sits in a decoded row of values.
struct Columns<'a> {
    origin: &'a str,
    fields: &'a [Field],
    /// First value of each field in a row.
    col: &'a [usize],
    x: usize,
    y: usize,
    z: usize,
    layer: usize,
    intensity: Option<usize>,
    echo: Option<usize>,
    beam: Option<usize>,
    scan: Option<usize>,
    azimuth: Option<usize>,
    elevation: Option<usize>,
    range: Option<usize>,
    target: Option<usize>,
}

impl Columns<'_> {
    fn row_len_err(&self, point: usize, found: usize, columns: usize) -> PcdError {
        PcdError::Data {
            path: self.origin.to_string(),
            point,
            field: "FIELDS".into(),
            message: format!(
                "has {found} values, the header declares {columns} (one per FIELDS entry × its COUNT)"
            ),
        }
    }

    /// An integer field's value, checked to be a whole number in `0..=max`.
    fn integer(&self, point: usize, row: &[f64], k: usize, max: u32) -> Result<u32, PcdError> {
        let v = row[self.col[k]];
        if v.fract() != 0.0 || !(0.0..=f64::from(max)).contains(&v) {
            return Err(PcdError::Data {
                path: self.origin.to_string(),
                point,
                field: self.fields[k].name.clone(),
                message: format!("{v} is not an integer in 0 … {max}"),
            });
        }
        Ok(v as u32)
    }

    /// Appends the point of `row`, or counts it as "no return" when a coordinate is not finite.
    fn push(&self, point: usize, row: &[f64], cloud: &mut PcdCloud) -> Result<(), PcdError> {
        let at = |k: usize| row[self.col[k]];
        let (x, y, z) = (at(self.x), at(self.y), at(self.z));
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            cloud.no_return += 1;
            return Ok(());
        }
        let get = |k: Option<usize>| k.map(at);
        let int = |k: Option<usize>, max: u32| -> Result<u32, PcdError> {
            k.map_or(Ok(0), |k| self.integer(point, row, k, max))
        };
        let layer = self.integer(point, row, self.layer, u8::MAX.into())?;
        cloud.points.push(PcdPoint {
            x,
            y,
            z,
            intensity: get(self.intensity).unwrap_or(f64::NAN),
            layer: layer as u8,
            echo: int(self.echo, u8::MAX.into())? as u8,
            beam: int(self.beam, u16::MAX.into())? as u16,
            scan: int(self.scan, u16::MAX.into())? as u16,
            azimuth_deg: get(self.azimuth).unwrap_or_else(|| y.atan2(x).to_degrees()),
            elevation_deg: get(self.elevation)
                .unwrap_or_else(|| z.atan2((x * x + y * y).sqrt()).to_degrees()),
            range_m: get(self.range).unwrap_or_else(|| (x * x + y * y + z * z).sqrt()),
            target: int(self.target, u32::MAX)?,
        });
        Ok(())
    }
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
        let src = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
        let e = decode(src.as_bytes(), "scan.pcd").unwrap_err().to_string();
        assert!(e.contains("scan.pcd") && e.contains("layer"), "{e}");
        let mut bin = encode(&sample());
        bin.truncate(bin.len() - 10);
        let e = decode(&bin, "cut.pcd").unwrap_err().to_string();
        assert!(e.contains("cut.pcd") && e.contains("POINTS"), "{e}");
    }

    /// An ascii header of the fields `x y z layer` with `tail` after `FIELDS…COUNT` (WIDTH, HEIGHT, POINTS,
    /// DATA and the body).
    fn ascii(counts: &str, tail: &str) -> String {
        format!(
            "VERSION 0.7\nFIELDS x y z layer\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT {counts}\n{tail}"
        )
    }

    fn err(bytes: &[u8]) -> String {
        decode_cloud(bytes, "bad.pcd").unwrap_err().to_string()
    }

    /// Asserts the error names the file and contains every `needle`.
    fn assert_err(bytes: &[u8], needles: &[&str]) {
        let e = err(bytes);
        assert!(e.starts_with("bad.pcd: "), "{e}");
        for n in needles {
            assert!(e.contains(n), "expected {n:?} in: {e}");
        }
    }

    #[test]
    fn a_huge_ascii_point_count_is_refused_before_anything_is_allocated() {
        // Was: `Vec::with_capacity(2e9)` of rows, a 48 GB allocation that aborted the process.
        let src = ascii(
            "1 1 1 1",
            "WIDTH 2000000000\nHEIGHT 1\nPOINTS 2000000000\nDATA ascii\n1 2 3 0\n",
        );
        assert_err(
            src.as_bytes(),
            &["`POINTS`", "2000000000", "has 1 lines", "must equal"],
        );
    }

    #[test]
    fn a_huge_binary_point_count_does_not_overflow() {
        // Was: `stride * n` overflowed (a panic in debug builds, a wrapped bound in release).
        let n = usize::MAX / 4;
        let mut bin = format!(
            "VERSION 0.7\nFIELDS x y z layer\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA binary\n"
        )
        .into_bytes();
        bin.extend_from_slice(&[0; 13]);
        assert_err(
            &bin,
            &[
                "`POINTS`",
                "more than 2^64",
                "holds 13 bytes",
                "at most 1 points",
            ],
        );
        // And a count that does not overflow but is larger than the body.
        let mut bin = b"VERSION 0.7\nFIELDS x y z layer\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 1000\nHEIGHT 1\nPOINTS 1000\nDATA binary\n".to_vec();
        bin.extend_from_slice(&[0; 26]);
        assert_err(
            &bin,
            &[
                "`POINTS`",
                "13000 bytes",
                "holds 26 bytes",
                "at most 2 points",
            ],
        );
    }

    #[test]
    fn count_zero_is_an_error_not_a_panic() {
        let src = ascii(
            "1 0 1 1",
            "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 3 0\n",
        );
        assert_err(
            src.as_bytes(),
            &["`COUNT`", "field `y` has COUNT 0", "at least 1"],
        );
        let src = ascii(
            "1 1 1 -1",
            "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 0\n",
        );
        assert_err(src.as_bytes(), &["`COUNT`", "\"-1\"", "integer 0 …"]);
    }

    #[test]
    fn a_count_wider_than_memory_overflows_into_an_error() {
        let c = usize::MAX / 2;
        let src = ascii(
            &format!("1 1 {c} 1"),
            "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n",
        );
        assert_err(src.as_bytes(), &["`COUNT`", "bytes per point"]);
        // A large COUNT that fits is bounded by the body like any other stride.
        let src = ascii(
            "1 1 1 100000000",
            "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 0\n",
        );
        assert_err(
            src.as_bytes(),
            &["point 0", "has 4 values", "declares 100000003"],
        );
    }

    #[test]
    fn width_times_height_must_equal_points() {
        let src = ascii(
            "1 1 1 1",
            "WIDTH 3\nHEIGHT 2\nPOINTS 5\nDATA ascii\n1 2 3 0\n",
        );
        assert_err(
            src.as_bytes(),
            &["`WIDTH`", "3 × 2 = 6", "POINTS is 5", "must be equal"],
        );
        let src = ascii(
            "1 1 1 1",
            &format!(
                "WIDTH {}\nHEIGHT 3\nPOINTS 1\nDATA ascii\n1 2 3 0\n",
                usize::MAX
            ),
        );
        assert_err(src.as_bytes(), &["`WIDTH`", "more than 2^64"]);
        let src = ascii("1 1 1 1", "WIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3 0\n");
        assert_err(src.as_bytes(), &["`HEIGHT`", "is missing"]);
        let src = ascii("1 1 1 1", "HEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 0\n");
        assert_err(src.as_bytes(), &["`WIDTH`", "is missing"]);
        // An organised 2 × 2 cloud reads.
        let src = ascii(
            "1 1 1 1",
            "WIDTH 2\nHEIGHT 2\nPOINTS 4\nDATA ascii\n1 2 3 0\n1 2 3 1\n1 2 3 2\n1 2 3 3\n",
        );
        assert_eq!(
            decode_cloud(src.as_bytes(), "ok.pcd").unwrap().points.len(),
            4
        );
    }

    #[test]
    fn nan_and_inf_coordinates_are_no_returns_left_out_and_counted() {
        // PCL marks a beam that saw nothing with NaN coordinates; they are not points at the origin, nor
        // anywhere else (every 10th point at NaN moved a lidar's roll by 0.2°).
        let src = ascii(
            "1 1 1 1",
            "WIDTH 5\nHEIGHT 1\nPOINTS 5\nDATA ascii\n1 2 3 0\nnan nan nan 1\n4 5 6 2\n1 inf 3 3\n1 2 -inf 0\n",
        );
        let c = decode_cloud(src.as_bytes(), "organised.pcd").unwrap();
        assert_eq!(c.no_return, 3);
        assert_eq!(c.points.len(), 2);
        assert!(c
            .points
            .iter()
            .all(|p| p.x.is_finite() && p.range_m.is_finite()));
        assert_eq!((c.points[0].layer, c.points[1].layer), (0, 2));
        // The same in binary.
        let mut pts = sample();
        pts[1].x = f64::NAN;
        pts[3].z = f64::INFINITY;
        let c = decode_cloud(&encode(&pts), "organised.pcd").unwrap();
        assert_eq!((c.points.len(), c.no_return), (3, 2));
        assert_eq!(decode(&encode(&pts), "o.pcd").unwrap().len(), 3);
    }

    #[test]
    fn integer_fields_must_be_whole_numbers_in_their_range() {
        let src = "VERSION 0.7\nFIELDS x y z layer beam\nSIZE 4 4 4 4 4\nTYPE F F F F F\nCOUNT 1 1 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n";
        for (row, needles) in [
            (
                "1 2 3 300 0",
                &["point 0", "field `layer`", "300", "0 … 255"][..],
            ),
            (
                "1 2 3 1.5 0",
                &["field `layer`", "1.5", "not an integer"][..],
            ),
            ("1 2 3 nan 0", &["field `layer`", "NaN"][..]),
            ("1 2 3 1 70000", &["field `beam`", "70000", "0 … 65535"][..]),
            (
                "1 2 x 1 0",
                &["point 0", "field `z`", "\"x\" is not a number"][..],
            ),
            (
                "1 2 3 1 0 9",
                &["point 0", "has 6 values", "declares 5"][..],
            ),
        ] {
            assert_err(format!("{src}{row}\n").as_bytes(), needles);
        }
    }

    #[test]
    fn header_values_are_checked() {
        let tail = "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3 0\n";
        let with = |fields: &str, size: &str, ty: &str| {
            format!("VERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {ty}\n{tail}")
        };
        assert_err(
            with("x y z layer", "4 4 4 3", "F F F U").as_bytes(),
            &["`TYPE`", "`layer`", "U3", "U1/2/4/8"],
        );
        assert_err(
            with("x y z layer", "4 4 4 1", "F F F Q").as_bytes(),
            &["`TYPE`", "\"Q\"", "F, U or I"],
        );
        assert_err(
            with("x y z layer", "4 4 4 z", "F F F U").as_bytes(),
            &["`SIZE`", "\"z\""],
        );
        assert_err(
            with("x x z layer", "4 4 4 1", "F F F U").as_bytes(),
            &["`FIELDS`", "`x` is listed twice"],
        );
        assert_err(
            with("x y z layer", "4 4 4", "F F F U").as_bytes(),
            &["`FIELDS`", "disagree"],
        );
        let src = ascii(
            "1 1 1 1",
            "WIDTH 1\nHEIGHT 1\nPOINTS 1 2\nDATA ascii\n1 2 3 0\n",
        );
        assert_err(src.as_bytes(), &["`POINTS`", "takes one value"]);
        let src = ascii(
            "1 1 1 1",
            "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary_compressed\n",
        );
        assert_err(
            src.as_bytes(),
            &["`DATA`", "binary_compressed", "ascii or binary"],
        );
        let src = ascii("1 1 1 1", "WIDTH 1\nHEIGHT 1\nPOINTS 1\n");
        assert_err(src.as_bytes(), &["`DATA`", "is missing"]);
    }
}
