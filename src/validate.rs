//! The one validation layer every reader goes through: a [`Collector`] gathers *every* problem of a file
//! before the read fails, each naming the field by its path (`nominal.sensors[1].lidar.azimuth_step_deg`) and
//! what it allows (`must lie in (0, 10] (got 0)`), in the manner of rerun's `rrd verify`; [`Problems`] is the
//! list, printed one line per problem, each line naming the file.
//!
//! Names (sensors, and everything a file name is derived from) have one character set, checked by
//! [`name_problem`] wherever a name is read — scenario, manifest (nominal and ground truth), capture log,
//! calibration, shard: 1 to [`MAX_NAME_LEN`] ASCII letters, digits, `_` or `-` (docs/dataset.md, "Names").
//! A sensor named `../000001/lidar_left` would otherwise make a frame read another frame's scan, and a camera
//! named `../../x` make `export` write outside its output directory.

use std::fmt;

/// The longest name accepted (sensor names become file names: `<name>.pcd`, `<name>_link`).
pub const MAX_NAME_LEN: usize = 64;

/// The most frames a scenario, a manifest or a capture log may hold. Generation itself runs in flat memory
/// (a frame is simulated, written and dropped), but the manifest carries the whole scenario and the capture
/// log every frame, each held in memory and written as one JSON file; frame directories are six-digit numbers.
pub const MAX_FRAMES: usize = 100_000;

/// Largest |translation| accepted anywhere a sensor or target pose is read, metres.
pub const MAX_TRANSLATION_M: f64 = 1000.0;
/// Largest |angle| accepted for a pose's roll, pitch or yaw, degrees.
pub const MAX_ROTATION_DEG: f64 = 360.0;

/// What is wrong with `name` as a name (`None` when it is one): 1 to [`MAX_NAME_LEN`] ASCII letters,
/// digits, `_` or `-`.
pub fn name_problem(name: &str) -> Option<String> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    (!ok).then(|| {
        format!(
            "must be 1–{MAX_NAME_LEN} ASCII letters, digits, `_` or `-` (got {:?})",
            // A hostile name may be huge: quote the start only.
            name.chars().take(2 * MAX_NAME_LEN).collect::<String>()
        )
    })
}

/// One problem: the field's path and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("field `{field}` {message}")]
pub struct Problem {
    pub field: String,
    pub message: String,
}

/// Every problem of one file. Printed one line per problem, each `FILE: field `PATH` MESSAGE`, after a
/// count when there are several.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct Problems {
    /// The file as the message names it (`manifest.json`'s path, `scenario x.toml`).
    pub file: String,
    pub problems: Vec<Problem>,
}

impl fmt::Display for Problems {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.problems.len() > 1 {
            writeln!(f, "{} problems in {}:", self.problems.len(), self.file)?;
        }
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{}: {p}", self.file)?;
        }
        Ok(())
    }
}

impl Problems {
    /// Whether some problem names `field` exactly.
    pub fn names_field(&self, field: &str) -> bool {
        self.problems.iter().any(|p| p.field == field)
    }
}

fn fmt_interval(lo: f64, hi: f64, open_low: bool) -> String {
    format!(
        "{}{}, {}]",
        if open_low { "(" } else { "[" },
        num(lo),
        num(hi)
    )
}

/// A value as a message shows it: `1e308` rather than 309 digits.
pub fn num(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-6..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Gathers the problems of one file; [`Collector::finish`] fails with all of them.
#[derive(Debug, Default)]
pub struct Collector {
    problems: Vec<Problem>,
}

impl Collector {
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a problem of `field`.
    pub fn fail(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem {
            field: field.into(),
            message: message.into(),
        });
    }

    /// Takes over the problems another check gathered, each field under `prefix` (`nominal` → `nominal.x`).
    pub fn extend(&mut self, prefix: &str, problems: impl IntoIterator<Item = Problem>) {
        for p in problems {
            let field = if prefix.is_empty() {
                p.field
            } else {
                format!("{prefix}.{}", p.field)
            };
            self.fail(field, p.message);
        }
    }

    pub fn is_empty(&self) -> bool {
        self.problems.is_empty()
    }

    pub fn into_problems(self) -> Vec<Problem> {
        self.problems
    }

    /// `Ok` when nothing was found, else every problem, naming `file`.
    pub fn finish(self, file: impl Into<String>) -> Result<(), Problems> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            Err(Problems {
                file: file.into(),
                problems: self.problems,
            })
        }
    }

    /// The field of element `i` of an array of `len` (the bare field for a scalar).
    fn element(field: &str, i: usize, len: usize) -> String {
        if len == 1 {
            field.to_string()
        } else {
            format!("{field}[{i}]")
        }
    }

    /// Every value finite.
    pub fn finite(&mut self, field: &str, values: &[f64]) {
        for (i, v) in values.iter().enumerate() {
            if !v.is_finite() {
                self.fail(
                    Self::element(field, i, values.len()),
                    format!("must be a finite number (got {v})"),
                );
            }
        }
    }

    /// `lo ≤ v ≤ hi`, finite.
    pub fn range(&mut self, field: &str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v >= lo && v <= hi) {
            self.out_of(field, v, &fmt_interval(lo, hi, false));
        }
    }

    /// `lo < v ≤ hi`, finite (a step, a focal length: zero is no value).
    pub fn range_above(&mut self, field: &str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v > lo && v <= hi) {
            self.out_of(field, v, &fmt_interval(lo, hi, true));
        }
    }

    fn out_of(&mut self, field: &str, v: f64, interval: &str) {
        let message = if v.is_finite() {
            format!("must lie in {interval} (got {})", num(v))
        } else {
            format!("must be a finite number in {interval} (got {v})")
        };
        self.fail(field, message);
    }

    /// Every value in `[-limit, limit]`, finite.
    pub fn bounded(&mut self, field: &str, values: &[f64], limit: f64) {
        for (i, v) in values.iter().enumerate() {
            self.range(&Self::element(field, i, values.len()), *v, -limit, limit);
        }
    }

    /// A pose as files state it: `{field}.translation_m` within ±[`MAX_TRANSLATION_M`] and
    /// `{field}.rotation_deg` within ±[`MAX_ROTATION_DEG`].
    pub fn pose(&mut self, field: &str, translation_m: &[f64; 3], rotation_deg: &[f64; 3]) {
        self.bounded(
            &format!("{field}.translation_m"),
            translation_m,
            MAX_TRANSLATION_M,
        );
        self.bounded(
            &format!("{field}.rotation_deg"),
            rotation_deg,
            MAX_ROTATION_DEG,
        );
    }

    /// A principal point inside a `size_px` image (pixel centres from 0, so `[-0.5, size - 0.5]`); only
    /// finite when the size itself is out of `valid_sizes` (reported on its own).
    pub fn principal_point(
        &mut self,
        field: &str,
        principal_point_px: &[f64; 2],
        size_px: [u32; 2],
        valid_sizes: [u32; 2],
    ) {
        let sizes_valid = size_px
            .iter()
            .all(|n| (valid_sizes[0]..=valid_sizes[1]).contains(n));
        for (i, p) in principal_point_px.iter().enumerate() {
            let f = format!("{field}[{i}]");
            if sizes_valid {
                self.range(&f, *p, -0.5, f64::from(size_px[i]) - 0.5);
            } else {
                self.finite(&f, &[*p]);
            }
        }
    }

    /// Every value in `[lo, hi]` (an array of ranges of the same kind).
    pub fn ranges(&mut self, field: &str, values: &[f64], lo: f64, hi: f64) {
        for (i, v) in values.iter().enumerate() {
            self.range(&Self::element(field, i, values.len()), *v, lo, hi);
        }
    }

    /// `v > 0`, finite.
    pub fn positive(&mut self, field: &str, v: f64) {
        if !(v.is_finite() && v > 0.0) {
            self.fail(
                field,
                format!("must be a finite number > 0 (got {})", num(v)),
            );
        }
    }

    /// Every value finite and ≥ 0 (a 1σ).
    pub fn non_negative(&mut self, field: &str, values: &[f64]) {
        for (i, v) in values.iter().enumerate() {
            if !(v.is_finite() && *v >= 0.0) {
                self.fail(
                    Self::element(field, i, values.len()),
                    format!("must be a finite number ≥ 0 (got {})", num(*v)),
                );
            }
        }
    }

    /// An integer in `[lo, hi]`.
    pub fn count(&mut self, field: &str, v: u64, lo: u64, hi: u64) {
        if v < lo || v > hi {
            self.fail(
                field,
                format!("must be an integer in [{lo}, {hi}] (got {v})"),
            );
        }
    }

    /// A name in the documented character set ([`name_problem`]).
    pub fn name(&mut self, field: &str, name: &str) {
        if let Some(m) = name_problem(name) {
            self.fail(field, m);
        }
    }

    /// Each name valid and none twice (`what`: "sensor name"); fields `{field_of(i)}`.
    pub fn unique_names<'a>(
        &mut self,
        names: impl IntoIterator<Item = &'a str>,
        field_of: impl Fn(usize) -> String,
        what: &str,
    ) {
        let mut seen = std::collections::BTreeMap::new();
        for (i, n) in names.into_iter().enumerate() {
            let field = field_of(i);
            self.name(&field, n);
            if let Some(first) = seen.insert(n, i) {
                seen.insert(n, first);
                self.fail(
                    field,
                    format!("duplicates {what} {n:?} (first at index {first})"),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_ascii_letters_digits_underscore_and_dash() {
        for ok in [
            "lidar_left",
            "camera",
            "L-2",
            "a",
            &"x".repeat(MAX_NAME_LEN),
        ] {
            assert_eq!(name_problem(ok), None, "{ok}");
        }
        for bad in [
            "",
            "../000001/lidar_left",
            "../../x",
            "a/b",
            "a b",
            "lidar.left",
            "käse",
            "x\0",
            &"x".repeat(MAX_NAME_LEN + 1),
        ] {
            let m = name_problem(bad).unwrap_or_default();
            assert!(m.contains("ASCII letters, digits"), "{bad:?}: {m}");
        }
    }

    #[test]
    fn every_problem_is_kept_and_printed_on_its_own_line_naming_the_file() {
        let mut c = Collector::new();
        c.range_above("lidar.azimuth_step_deg", 0.0, 0.0, 10.0);
        c.bounded("translation_m", &[0.0, 1e308, f64::NAN], 1000.0);
        c.unique_names(
            ["a", "b", "a"],
            |i| format!("sensors[{i}].name"),
            "sensor name",
        );
        let e = c.finish("m.json").unwrap_err();
        assert_eq!(e.problems.len(), 4, "{e}");
        let text = e.to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "4 problems in m.json:");
        assert_eq!(
            lines[1],
            "m.json: field `lidar.azimuth_step_deg` must lie in (0, 10] (got 0)"
        );
        assert_eq!(
            lines[2],
            "m.json: field `translation_m[1]` must lie in [-1000, 1000] (got 1e308)"
        );
        assert!(lines[3].contains("translation_m[2]") && lines[3].contains("finite"));
        assert!(lines[4].contains("sensors[2].name") && lines[4].contains("duplicates"));
        assert!(Collector::new().finish("x").is_ok());
    }
}
